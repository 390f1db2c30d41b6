"""``ncdtruss render RUN_DIR``: pictures of the bond network from a run's time series.

Reads the series the run wrote (``network.pvd`` or else ``network.xdmf``, see
:mod:`ncdtruss.series`) with VTK's readers and renders off-screen with pyvista:

* the bonds coloured by ``--color`` (axial force, strain, or age = state − born) with a
  colour bar; a symmetric range for force and strain, shared by all frames;
* bonds attached since the previous written state with a green halo, bonds detached
  since then (in the previous written state's set, not in this one) as dashed magenta
  lines between the particles' current positions;
* the particles as dark dots, their periodic images (ghost points) as light dots, the
  seam as dashed lines at x = 0 and x = L with the image regions outside shaded;
* a 2D camera (view xy, parallel projection) fixed over all frames.

pyvista and imageio are imported inside the functions (the CLI imports this module at
start-up).
"""
from __future__ import annotations

import os

import numpy as np

from ..bonds import pair_keys
from ..errors import InputError

COLORS = {
    # --color: (cell field, scalar-bar title, colour map, symmetric range)
    "force": ("axial_force", "axial force f [c0] (tension > 0)", "coolwarm", True),
    "strain": ("strain", "bond strain (d - d0)/d0", "coolwarm", True),
    "age": ("born", "bond age [states since it was born]", "viridis_r", False),
}
ATTACHED_COLOR = "#1fbf3f"
DETACHED_COLOR = "#d100d1"
PARTICLE_COLOR = "#202020"
GHOST_COLOR = "#9a9a9a"
SEAM_COLOR = "#555555"
IMAGE_SHADE = "#ececec"

def parse_size(text) -> tuple:
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise InputError(f"--size {text!r}: expected WIDTHxHEIGHT in pixels, e.g. 1200x900") from None
    if not (64 <= w <= 8192 and 64 <= h <= 8192):
        raise InputError(f"--size {text!r}: width and height must be between 64 and 8192 pixels")
    return w, h


def select_states(spec, available) -> list:
    """The written states named by ``spec`` ('last', 'first', 'all', '0,10-20,last', 'all:5')."""
    available = list(available)
    if not available:
        raise InputError("the series holds no state yet")
    usage = (f"--states {spec!r}: expected 'last', 'first', 'all', state indices or ranges like 10-20, "
             "separated by commas, optionally with ':K' for every K-th")

    def index(text, default):
        text = text.strip()
        if text in ("", "last", "first"):
            return {"": default, "last": available[-1], "first": available[0]}[text]
        try:
            return int(text)
        except ValueError:
            raise InputError(usage) from None

    out = []
    for part in str(spec).split(","):
        part = part.strip()
        step = 1
        if ":" in part:
            part, k = part.split(":", 1)
            step = index(k, 0)
            if step < 1:
                raise InputError(f"--states {spec!r}: the step after ':' must be an integer >= 1")
        if part == "all":
            chosen = available
        elif "-" in part.lstrip("-"):
            a, b = part.split("-", 1)
            a, b = index(a, available[0]), index(b, available[-1])
            chosen = [s for s in available if a <= s <= b]
            if not chosen:
                raise InputError(f"--states {spec!r}: no written state in {a}-{b}; written states: "
                                 f"{_ranges(available)}")
        else:
            s = index(part, None)
            if s is None or s not in available:
                raise InputError(f"--states {spec!r}: state {part} is not in the series; written states: "
                                 f"{_ranges(available)}")
            chosen = [s]
        out.extend(chosen[::step])
    seen = set()
    return [s for s in out if not (s in seen or seen.add(s))]


def _ranges(states):
    from .series import _ranges as r

    return r(states)


# -- drawing ------------------------------------------------------------------------------------

def _dashes(a, b, n_dash=6, duty=0.55):
    """Dashed segments a → b (both (m, 3)): returns points (m·n·2, 3) and VTK line cells."""
    m = len(a)
    t0 = np.arange(n_dash) / n_dash
    t = np.stack([t0, t0 + duty / n_dash], axis=1).reshape(-1)          # (2 n,)
    pts = a[:, None, :] + (b - a)[:, None, :] * t[None, :, None]         # (m, 2n, 3)
    pts = pts.reshape(-1, 3)
    k = m * n_dash
    lines = np.column_stack([np.full(k, 2), 2 * np.arange(k), 2 * np.arange(k) + 1]).reshape(-1)
    return pts, lines


def _bond_keys(mesh, n):
    cd = mesh.cell_data
    return pair_keys(np.asarray(cd["bond_i"]), np.asarray(cd["bond_j"]), np.asarray(cd["bond_shift"]), n)


def detached_segments(mesh, prev):
    """Segments (a, b) at ``mesh``'s positions of the bonds in ``prev`` missing from ``mesh``.

    A seam bond gives its two image segments, as in the series."""
    ghost = np.asarray(mesh.point_data["ghost"])
    n = int((ghost == 0).sum())
    prev_keys = _bond_keys(prev, n)
    gone, first = np.unique(prev_keys, return_index=True)
    keep = ~np.isin(gone, _bond_keys(mesh, n))
    first = first[keep]
    cd = prev.cell_data
    i = np.asarray(cd["bond_i"])[first]
    j = np.asarray(cd["bond_j"])[first]
    s = np.asarray(cd["bond_shift"])[first]
    period = float(mesh.field_data["L"][0])
    x = np.asarray(mesh.points)[:n]
    a = x[i]
    b = x[j].copy()
    b[:, 0] += s * period
    seam = s != 0
    a2 = x[j[seam]]
    b2 = x[i[seam]].copy()
    b2[:, 0] -= s[seam] * period
    return np.concatenate([a, a2]), np.concatenate([b, b2])


def _scalars(mesh, color):
    name = COLORS[color][0]
    if name not in mesh.cell_data:
        raise InputError(f"the series has no cell field '{name}' needed by --color {color}; write it "
                         f"(output.fields, empty = all) or choose another --color")
    v = np.asarray(mesh.cell_data[name], dtype=float)
    if color == "age":
        v = float(mesh.field_data["state"][0]) - v
    return v


def _view(bounds, size):
    """Camera (focal point, parallel scale) that fits ``bounds`` = (x0, x1, y0, y1) in the
    middle of the image, leaving room for the title above and the colour bar below."""
    w, h = size
    aspect = w / h
    x0, x1, y0, y1 = bounds
    top, bottom, side = 0.10, 0.15, 0.03
    frac_h = 1.0 - top - bottom
    scale = max((y1 - y0) / (2 * frac_h), (x1 - x0) / (2 * (1 - 2 * side) * aspect))
    cy = y0 - bottom * 2 * scale + scale + 0.5 * (2 * scale * frac_h - (y1 - y0))
    return (0.5 * (x0 + x1), cy), scale


def _pyvista():
    """pyvista, with VTK's warning about a missing X display silenced when there is none
    (VTK then falls back to EGL/OSMesa off-screen rendering, which is what we use)."""
    import pyvista as pv

    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        try:
            from vtkmodules.vtkCommonCore import vtkLogger

            vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_ERROR)
        except ImportError:  # pragma: no cover - older VTK
            pass
    return pv


def draw_frame(mesh, prev, color, clim, bounds, size, title, filename=None):
    """Render one state; returns the image (h, w, 3) uint8 and writes ``filename`` if given."""
    pv = _pyvista()

    field_name, bar_title, cmap, _ = COLORS[color]
    w, h = size
    (cx, cy), scale = _view(bounds, size)
    px_per_ax = h / (2 * scale)
    lw = float(np.clip(0.07 * px_per_ax, 1.5, 10))
    dot = float(np.clip(0.22 * px_per_ax, 4, 40))
    period = float(mesh.field_data["L"][0])
    ghost = np.asarray(mesh.point_data["ghost"])
    pts = np.asarray(mesh.points)
    x0, x1, y0, y1 = bounds
    pad = 0.5 * (y1 - y0) + 10 * scale

    pl = pv.Plotter(off_screen=True, window_size=[w, h])
    pl.set_background("white")
    # the image regions beyond the seam, shaded, behind everything
    for xa, xb in ((x0 - pad, 0.0), (period, x1 + pad)):
        if xb > xa:
            pl.add_mesh(pv.Rectangle([[xa, y0 - pad, -0.01], [xb, y0 - pad, -0.01], [xb, y1 + pad, -0.01]]),
                        color=IMAGE_SHADE, lighting=False)
    seam_pts, seam_lines = _dashes(np.array([[0.0, y0 - 0.3, 0.005], [period, y0 - 0.3, 0.005]]),
                                   np.array([[0.0, y1 + 0.3, 0.005], [period, y1 + 0.3, 0.005]]), n_dash=24)
    pl.add_mesh(pv.PolyData(seam_pts, lines=seam_lines), color=SEAM_COLOR, line_width=max(1.0, 0.5 * lw),
                lighting=False)

    bonds = pv.UnstructuredGrid(mesh) if not isinstance(mesh, pv.UnstructuredGrid) else mesh.copy()
    bonds.cell_data["_color"] = _scalars(mesh, color)
    legend = []
    if "attached" in mesh.cell_data and np.any(np.asarray(mesh.cell_data["attached"]) > 0):
        halo = bonds.extract_cells(np.flatnonzero(np.asarray(mesh.cell_data["attached"]) > 0))
        halo = halo.translate((0, 0, -0.002), inplace=False)
        pl.add_mesh(halo, color=ATTACHED_COLOR, line_width=3.2 * lw, lighting=False)
    since = f"since state {int(prev.field_data['state'][0])}" if prev is not None else ""
    if "attached" in mesh.cell_data and prev is not None:
        legend.append([f"green halo: attached {since}", ATTACHED_COLOR])
    pl.add_mesh(bonds, scalars="_color", cmap=cmap, clim=clim, line_width=lw, lighting=False,
                show_scalar_bar=True,
                scalar_bar_args=dict(title=bar_title, color="black", vertical=False, position_x=0.08,
                                     position_y=0.025, width=0.5, height=0.075, n_labels=5, fmt="%.3g",
                                     title_font_size=max(10, h // 50), label_font_size=max(9, h // 60)))
    if prev is not None:
        a, b = detached_segments(mesh, prev)
        if len(a):
            dp, dl = _dashes(a + [0, 0, 0.003], b + [0, 0, 0.003])
            pl.add_mesh(pv.PolyData(dp, lines=dl), color=DETACHED_COLOR, line_width=1.6 * lw, lighting=False)
        legend.append([f"dashed: detached {since}", DETACHED_COLOR])
    real = pts[ghost == 0] + [0, 0, 0.004]
    images = pts[ghost != 0] + [0, 0, 0.004]
    if len(images):
        pl.add_points(images, color=GHOST_COLOR, point_size=0.75 * dot, render_points_as_spheres=True)
    pl.add_points(real, color=PARTICLE_COLOR, point_size=dot, render_points_as_spheres=True)
    fs = max(6, h // 90)
    for k, (text, col) in enumerate(legend):
        pl.add_text(text, position=(int(0.64 * w), int(0.035 * h + k * 2.2 * fs)), font_size=fs, color=col)
    pl.add_text("\n".join(title), position="upper_edge", font_size=max(7, h // 80), color="black")
    pl.camera.parallel_projection = True
    pl.camera.focal_point = (cx, cy, 0.0)
    pl.camera.position = (cx, cy, 10.0 * scale + 1.0)
    pl.camera.up = (0.0, 1.0, 0.0)
    pl.camera.parallel_scale = scale
    pl.camera.clipping_range = (0.01, 100.0 * scale + 10.0)
    img = pl.screenshot(filename, return_img=True)
    pl.close()
    return np.asarray(img)[..., :3]


def _title(mesh):
    fd = mesh.field_data

    def g(k):
        return float(fd[k][0]) if k in fd else float("nan")

    return (f"state {int(g('state'))}    load {g('load'):.4g}    sigma22 = {g('sigma22'):.4g} c0/ax",
            f"eps11 = {g('eps11'):.4g}    eps22 = {g('eps22'):.4g}    L = {g('L'):.4g} ax")


def render(run_dir, states="last", color="force", size=(1200, 900), outdir=None, gif=False, fps=8.0) -> list:
    """Render the chosen written states of ``run_dir``'s series; returns the written paths.

    states : see :func:`select_states`; color : 'force' | 'strain' | 'age';
    size   : (width, height) in pixels; outdir : default ``run_dir/render``.
    """
    from .series import open_series

    if color not in COLORS:
        raise InputError(f"--color {color!r}: choose from {tuple(COLORS)}")
    if fps <= 0:
        raise InputError(f"--fps {fps}: must be positive")
    series = open_series(run_dir)
    chosen = select_states(states, series.states)
    outdir = outdir or os.path.join(run_dir, "render")
    os.makedirs(outdir, exist_ok=True)
    meshes = {s: series.read(s) for s in chosen}
    prev_of = {}
    for s in chosen:
        k = series.states.index(s)
        if k > 0:
            p = series.states[k - 1]
            prev_of[s] = meshes[p] if p in meshes else series.read(p)
    # one colour range and one view for all frames
    values = np.concatenate([_scalars(m, color) for m in meshes.values()])
    if COLORS[color][3]:
        vmax = float(np.abs(values).max()) if len(values) else 1.0
        vmax = vmax if vmax > 1e-14 else 1.0          # an unstressed state (state 0)
        clim = (-vmax, vmax)
    else:
        clim = (0.0, max(1.0, float(values.max()) if len(values) else 1.0))
    b = np.array([m.bounds for m in meshes.values()])
    bounds = (b[:, 0].min(), b[:, 1].max(), b[:, 2].min(), b[:, 3].max())
    paths, frames = [], []
    for s in chosen:
        m = meshes[s]
        path = os.path.join(outdir, f"state_{s:06d}_{color}.png")
        img = draw_frame(m, prev_of.get(s), color, clim, bounds, size, _title(m), path)
        paths.append(path)
        if gif:
            frames.append(img)
    if gif:
        import imageio.v3 as iio

        path = os.path.join(outdir, f"network_{color}.gif")
        iio.imwrite(path, np.stack(frames), duration=int(round(1000.0 / fps)), loop=0)
        paths.append(path)
    return paths
