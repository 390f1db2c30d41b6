"""``ncdtruss render RUN_DIR``: pictures of the bond network from a run's time series.

Reads the series the run wrote (``network.pvd`` or else ``network.xdmf``, see
:mod:`ncdtruss.series`) with VTK's readers and renders off-screen with pyvista:

* the bonds coloured by ``--color`` (axial force, strain, or age = state − born) with a
  colour bar (labels under the bar, its title above it); a symmetric range for force and
  strain, shared by all frames;
* the changes since the previous *rendered* frame (:func:`bond_changes`: the set
  differences of the two frames' bond keys, however many written states apart; the first
  frame compares with the written state before it): attached bonds with a green halo,
  detached ones as dashed magenta lines between the particles' current positions; the
  legend names the frame compared with and counts both;
* the particles as dark dots, their periodic images (ghost points) as light dots, the
  seam as dashed lines at x = 0 and x = L with the image regions outside shaded;
* arrows over the loaded top row (down under compression), hatching under the bottom
  row (u_y = 0), both from the point field ``boundary``; a length scale bar in ax;
* ``magnify`` K: every point drawn at x0 + K (x − x0) (:func:`drawn_points`), said in the
  title when K ≠ 1;
* a 2D camera (view xy, parallel projection) fixed over all frames; line widths, dot,
  halo, dash, arrow and text sizes follow the pixels per ax and the image size
  (:func:`layout`), so 10 × 10 and 30 × 30 specimens both read well.

pyvista and imageio are imported inside the functions (the CLI imports this module at
start-up).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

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
BOUNDARY_COLOR = "#3a3a3a"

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


# -- what is drawn ------------------------------------------------------------------------------

def _dashes(a, b, n_dash=6, duty=0.55):
    """Dashed segments a → b (both (m, 3)), ``n_dash`` dashes each covering the fraction
    ``duty`` of their period: returns points (m·n_dash·2, 3) and VTK line cells."""
    t0 = np.arange(n_dash) / n_dash                                      # where each dash starts
    starts = a[:, None, :] + (b - a)[:, None, :] * t0[None, :, None]     # (m, n_dash, 3)
    ends = a[:, None, :] + (b - a)[:, None, :] * (t0 + duty / n_dash)[None, :, None]
    return _segments(starts.reshape(-1, 3), ends.reshape(-1, 3))


def _segments(a, b):
    """Separate segments a → b (both (m, 3)) as points and VTK line cells."""
    m = len(a)
    pts = np.stack([a, b], axis=1).reshape(-1, 3)
    lines = np.column_stack([np.full(m, 2), 2 * np.arange(m), 2 * np.arange(m) + 1]).reshape(-1)
    return pts, lines


def _particles(mesh) -> int:
    return int((np.asarray(mesh.point_data["ghost"]) == 0).sum())


def _bond_keys(mesh, n):
    cd = mesh.cell_data
    return pair_keys(np.asarray(cd["bond_i"]), np.asarray(cd["bond_j"]), np.asarray(cd["bond_shift"]), n)


def bond_ids(mesh, n=None, span=None):
    """One int64 per cell naming the *bond* it draws: its pair (``bond_i``, ``bond_j``,
    ``bond_shift``, see :func:`ncdtruss.bonds.pair_keys`) and, when the series has it, its
    ``born``. A pair that detached and attached again between two frames is a different
    bond (new rest length, later ``born``), so it counts as detached and as attached."""
    n = _particles(mesh) if n is None else n
    pair = _bond_keys(mesh, n)
    if "born" not in mesh.cell_data:
        return pair
    born = np.asarray(mesh.cell_data["born"], np.int64)
    span = int(born.max()) + 1 if span is None else span
    return pair * span + born


@dataclass
class BondChanges:
    """The bonds of a frame compared with an earlier one (see :func:`bond_changes`)."""

    attached_keys: np.ndarray    # sorted bond ids present now, absent then
    detached_keys: np.ndarray    # sorted bond ids present then, absent now
    attached_cells: np.ndarray   # bool per cell of the frame: the cell draws an attached bond
    detached: tuple              # (i, j, shift) of the detached bonds, in detached_keys order
    born: np.ndarray             # per attached bond, the state after whose update it was born (-1: unknown)
    reattached: int              # attached bonds whose pair was bonded then too (detached and attached again)


def bond_changes(mesh, prev) -> BondChanges:
    """The bonds attached and detached between ``prev`` and ``mesh`` (two written states,
    any number of states apart): the set differences of their bond ids
    (:func:`bond_ids`; attached = ids of ``mesh`` not in ``prev``, detached = ids of
    ``prev`` not in ``mesh``). An attached bond's ``born`` tells after which update it
    came (≥ ``prev``'s state). A seam bond's two cells share its id, so both are flagged."""
    n = _particles(mesh)
    both = "born" in mesh.cell_data and "born" in prev.cell_data
    span = (max(int(np.max(mesh.cell_data["born"], initial=0)), int(np.max(prev.cell_data["born"], initial=0))) + 1
            if both else None)
    if both:
        now, then = bond_ids(mesh, n, span), bond_ids(prev, n, span)
    else:
        now, then = _bond_keys(mesh, n), _bond_keys(prev, n)
    attached = np.setdiff1d(now, then)
    detached = np.setdiff1d(then, now)
    cells = np.isin(now, attached)
    u, first = np.unique(then, return_index=True)
    first = first[np.isin(u, detached)]
    cd = prev.cell_data
    ijs = tuple(np.asarray(cd[k])[first] for k in ("bond_i", "bond_j", "bond_shift"))
    born = attached % span if both else np.full(len(attached), -1, np.int64)
    reattached = int(np.isin(attached // span, then // span).sum()) if both else 0
    return BondChanges(attached, detached, cells, ijs, born, reattached)


def check_magnify(magnify) -> float:
    try:
        k = float(magnify)
    except (TypeError, ValueError):
        raise InputError(f"--magnify {magnify!r}: expected a number > 0") from None
    if not (np.isfinite(k) and k > 0):
        raise InputError(f"--magnify {k:g}: must be a finite number > 0 (1 draws the true "
                         "displacements, e.g. 20 makes a 1% strain visible)")
    return k


def drawn_points(mesh, magnify=1.0):
    """The points to draw and the period they repeat with, (points (p, 3), L_drawn).

    With ``magnify`` K ≠ 1 every point is drawn at x0 + K (x − x0): a particle at
    x − displacement + K·displacement, a periodic image (``ghost`` = k) at its particle's
    drawn position + k L_drawn, where L_drawn = L0 + K (L − L0), L0 = L exp(−ε11)."""
    k = check_magnify(magnify)
    pts = np.array(mesh.points, dtype=float)
    period = _value(mesh, "L")
    if k == 1.0:
        return pts, period
    if "displacement" not in mesh.point_data:
        raise InputError("--magnify needs the point field 'displacement' in the series; write it "
                         "(output.fields, empty = all) or leave --magnify at 1")
    u = np.array(mesh.point_data["displacement"], dtype=float)
    period0 = period * float(np.exp(-_value(mesh, "eps11")))
    u[:, 0] += np.asarray(mesh.point_data["ghost"], float) * (period - period0)   # an image's x0 is x0_J + k L0
    return pts + (k - 1.0) * u, period0 + k * (period - period0)


def detached_segments(mesh, prev, points=None, period=None, changes=None):
    """Segments (a, b) at ``mesh``'s positions (or ``points``, ``period``: the drawn ones)
    of the bonds in ``prev`` missing from ``mesh``. A seam bond gives its two image
    segments, as in the series."""
    changes = changes if changes is not None else bond_changes(mesh, prev)
    i, j, s = changes.detached
    n = _particles(mesh)
    x = np.asarray(mesh.points if points is None else points)[:n]
    period = _value(mesh, "L") if period is None else period
    a = x[i]
    b = x[j].copy()
    b[:, 0] += s * period
    seam = s != 0
    a2 = x[j[seam]]
    b2 = x[i[seam]].copy()
    b2[:, 0] -= s[seam] * period
    return np.concatenate([a, a2]), np.concatenate([b, b2])


def _value(mesh, key, default=None):
    """The frame's field data ``key`` (a one-value array) as a float; ``default`` when the
    frame has none (no default: a KeyError)."""
    fd = mesh.field_data
    return float(fd[key][0]) if key in fd or default is None else default


def _scalars(mesh, color):
    """(c,) float, the value each cell of the frame is coloured by (``COLORS[color]``)."""
    name = COLORS[color][0]
    if name not in mesh.cell_data:
        raise InputError(f"the series has no cell field '{name}' needed by --color {color}; write it "
                         f"(output.fields, empty = all) or choose another --color")
    v = np.asarray(mesh.cell_data[name], dtype=float)
    if color == "age":
        v = _value(mesh, "state") - v
    return v


def scale_bar_length(period) -> float:
    """A round length (1, 2 or 5 × 10^k ax) of at most a quarter of the period."""
    target = 0.25 * period
    e = np.floor(np.log10(target))
    return float(max(m * 10 ** e for m in (1, 2, 5) if m * 10 ** e <= target * (1 + 1e-12)))


@dataclass
class Layout:
    """Where things go in one picture: the camera, the pixel scale and the sizes, in pixels,
    of the lines, dots and marks, all derived from the image size and the specimen size."""

    size: tuple
    center: tuple        # camera focal point (x, y), ax
    scale: float         # parallel scale: half the visible height, ax
    px: float            # pixels per ax
    lw: float            # bond line width
    dot: float           # particle diameter
    halo: float          # width of the attached-bond halo
    dash_lw: float       # width of the detached-bond dashes
    font: int            # legend and labels
    title_font: int

    def to_px(self, x, y):
        """World (ax) → display pixels from the lower-left corner."""
        w, h = self.size
        return w / 2 + (x - self.center[0]) * self.px, h / 2 + (y - self.center[1]) * self.px


# vertical bands, as fractions of the image height
TITLE_LINE, TITLE_PAD = 0.03, 0.015
ARROW_BAND = 0.05          # above the top row: the load arrows
SUPPORT_BAND = 0.065       # below the bottom row: the support hatching and the length scale bar
BAR_BAND = 0.15            # at the bottom: colour bar (left) and legend (right)
SIDE = 0.03
LEGEND_X, LEGEND_Y = 0.62, 0.02   # the legend's lower-left corner (at most), fractions of the image
LEGEND_CHARS, LEGEND_LINES, TITLE_CHARS = 40, 6, 60   # the longest legend and title lines a frame has


def layout(bounds, size, title_lines=2, legend_chars=None, title_chars=None, legend_lines=None) -> Layout:
    """The picture's layout for a specimen spanning ``bounds`` = (x0, x1, y0, y1) (ax).

    The specimen is centred in the band left between the title and arrows above and the
    supports, scale bar, colour bar and legend below. Line widths and dot sizes grow
    with the pixels per ax, sub-linearly, so that a 30 × 30 specimen keeps readable
    lines and a 10 × 10 one does not get blobs; text sizes follow the image height and
    are capped so that the legend and title fit the width; the title and legend bands
    grow when small images make the text relatively taller."""
    w, h = size
    x0, x1, y0, y1 = bounds
    legend_chars = LEGEND_CHARS if legend_chars is None else legend_chars
    title_chars = TITLE_CHARS if title_chars is None else title_chars
    legend_lines = LEGEND_LINES if legend_lines is None else legend_lines
    font = int(max(4, min(h / 90, 0.36 * w / (1.05 * max(legend_chars, 1)))))
    title_font = int(max(5, min(h / 80, 0.96 * w / (1.05 * max(title_chars, 1)))))
    top = max(TITLE_PAD + TITLE_LINE * title_lines, (2.3 * title_font * title_lines + 4) / h) + ARROW_BAND
    bottom = max(BAR_BAND, (LEGEND_Y * h + 2 * font * legend_lines + 2) / h) + SUPPORT_BAND
    frac_h = 1.0 - top - bottom
    scale = max((y1 - y0) / (2 * frac_h), (x1 - x0) / (2 * (1 - 2 * SIDE) * w / h), 1e-9)
    # screen height fraction of the specimen's centre: the middle of the free band
    cy = 0.5 * (y0 + y1) + scale - 2 * scale * (bottom + 0.5 * frac_h)
    px = h / (2 * scale)
    lw = float(np.clip(0.6 * np.sqrt(px), 1.0, 9.0))
    dot = float(np.clip(0.85 * px ** 0.7, 2.5, 40.0))
    halo = max(3.2 * lw, lw + 5.0, 0.011 * h)
    dash_lw = max(1.6 * lw, 0.004 * h)
    return Layout(tuple(size), (0.5 * (x0 + x1), cy), scale, px, lw, dot, halo, dash_lw, font, title_font)


def _row_gap(lay):
    """The distance (ax) from a boundary row's particles to its marks: half a dot and 2 pixels."""
    return (0.5 * lay.dot + 2.0) / lay.px


def load_arrows(points, top, load_sign, lay, spacing):
    """Arrows over the top-row particles ``top`` (indices into ``points``), pointing down
    for compression (``load_sign`` < 0), up for tension: (shaft points, shaft lines,
    head points, head faces)."""
    h = lay.size[1]
    m = len(top)
    gap = _row_gap(lay)
    length = 0.035 * h / lay.px
    head = 0.4 * length
    hw = min(0.3 * spacing * lay.px, 0.008 * h, 0.45 * length * lay.px) / lay.px
    base = points[top] + [0.0, gap, 0.006]
    down = load_sign < 0
    tip = base if down else base + [0.0, length, 0.0]
    tail = base + [0.0, length, 0.0] if down else base
    sign = -1.0 if down else 1.0                  # the arrow's direction in y
    neck = tip - [0.0, sign * head, 0.0]
    shaft_pts, shaft_lines = _segments(tail, neck)
    head_pts = np.stack([tip, neck - [hw, 0, 0], neck + [hw, 0, 0]], axis=1).reshape(-1, 3)
    faces = np.column_stack([np.full(m, 3), 3 * np.arange(m), 3 * np.arange(m) + 1,
                             3 * np.arange(m) + 2]).reshape(-1)
    return shaft_pts, shaft_lines, head_pts, faces


def support_hatching(points, bottom, lay, spacing, strokes=4):
    """A ground line with hatching under each bottom-row particle: (points, lines)."""
    h = lay.size[1]
    gap = _row_gap(lay)
    r = min(0.36 * spacing * lay.px, 0.014 * h) / lay.px
    depth = 0.6 * r
    base = points[bottom] - [0.0, gap, -0.006]
    ground_a = base - [r, 0, 0]
    ground_b = base + [r, 0, 0]
    t = np.linspace(-r + depth, r, strokes)                                   # stroke tops, along x
    sa = (base[:, None, :] + np.stack([t, np.zeros(strokes), np.zeros(strokes)], axis=1)[None]).reshape(-1, 3)
    sb = sa - [depth, depth, 0.0]
    return _segments(np.concatenate([ground_a, sa]), np.concatenate([ground_b, sb]))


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


def draw_frame(mesh, prev, color, clim, bounds, size, title, filename=None, magnify=1.0, since=None,
               load_sign=-1.0):
    """Render one state; returns the image (h, w, 3) uint8 and writes ``filename`` if given.

    prev  : the earlier frame the highlights compare with (None: no highlights);
    since : how the legend names it, e.g. 'the previous frame, state 230';
    magnify, load_sign : see :func:`drawn_points`; the load arrows' direction (< 0 down)."""
    pv = _pyvista()

    w, h = size
    pts, period = drawn_points(mesh, magnify)
    changes = bond_changes(mesh, prev) if prev is not None else None
    top_row, bottom_row = _boundary_rows(mesh)
    legend = _legend(changes, prev, since, top_row, bottom_row)
    # the same layout for every frame of a call (a fixed camera, no jitter in a GIF): sized
    # for the longest legend and title a frame can have, not this frame's
    lay = layout(bounds, size, title_lines=len(title))
    # the legend at the lower right, moved left (and the colour bar shortened) on a narrow image
    legend_x = max(0.42 * w, min(LEGEND_X * w, w - 1.05 * lay.font * LEGEND_CHARS - 4))

    pl = pv.Plotter(off_screen=True, window_size=[w, h])
    pl.set_background("white")
    # back to front: the image regions and the seam, the bonds, the detached bonds' dashes,
    # the boundary marks, the scale bar, the points, the texts
    _add_seam(pl, bounds, period, lay)
    _add_bonds(pl, mesh, pts, color, clim, changes, lay)
    _add_color_bar(pl, COLORS[color][1], legend_x, lay)
    if changes is not None and len(changes.detached_keys):
        _add_detached(pl, mesh, prev, pts, period, changes, lay)
    _add_boundary_marks(pl, pts, top_row, bottom_row, load_sign, period, lay)
    _add_scale_bar(pl, period, bounds[2], lay)
    _add_points(pl, pts, _particles(mesh), lay)
    _add_texts(pl, legend, legend_x, title, lay)
    _set_camera(pl.camera, lay)
    img = pl.screenshot(filename, return_img=True)
    pl.close()
    return np.asarray(img)[..., :3]


def _boundary_rows(mesh):
    """(top, bottom): the particles (point indices) of the loaded top row and of the bottom
    row fixed in y, from the point field ``boundary`` (2 and 1); none without it."""
    if "boundary" not in mesh.point_data:
        return np.zeros(0, int), np.zeros(0, int)
    boundary = np.asarray(mesh.point_data["boundary"])
    particle = np.asarray(mesh.point_data["ghost"]) == 0
    return np.flatnonzero((boundary == 2) & particle), np.flatnonzero((boundary == 1) & particle)


def _legend(changes, prev, since, top_row, bottom_row):
    """The legend's lines from the top, (text, colour) each: the bond changes since ``prev``
    (named ``since``, default its state) and the marks of the boundary rows drawn."""
    legend = []
    if changes is not None:
        since = since or f"state {int(_value(prev, 'state'))}"
        legend += [(f"since {since}:", "black"),
                   (f"  green halo: {len(changes.attached_keys)} attached", ATTACHED_COLOR),
                   (f"  dashed: {len(changes.detached_keys)} detached", DETACHED_COLOR)]
        if changes.reattached:
            legend.append((f"  both: {changes.reattached} re-attached (new d0)", "black"))
    if len(top_row):
        legend.append(("arrows: loaded top row", BOUNDARY_COLOR))
    if len(bottom_row):
        legend.append(("hatching: bottom row, u_y = 0", BOUNDARY_COLOR))
    return legend


def _add_seam(pl, bounds, period, lay):
    """The periodic images' regions (x < 0 and x > L, out to the view's edge) shaded behind
    everything, and the seam as dashed lines at x = 0 and x = L."""
    import pyvista as pv

    x0, x1, y0, y1 = bounds
    pad = 0.5 * (y1 - y0) + 10 * lay.scale
    for xa, xb in ((x0 - pad, 0.0), (period, x1 + pad)):
        if xb > xa:
            pl.add_mesh(pv.Rectangle([[xa, y0 - pad, -0.01], [xb, y0 - pad, -0.01], [xb, y1 + pad, -0.01]]),
                        color=IMAGE_SHADE, lighting=False)
    seam_pts, seam_lines = _dashes(np.array([[0.0, y0 - 0.3, 0.005], [period, y0 - 0.3, 0.005]]),
                                   np.array([[0.0, y1 + 0.3, 0.005], [period, y1 + 0.3, 0.005]]), n_dash=24)
    pl.add_mesh(pv.PolyData(seam_pts, lines=seam_lines), color=SEAM_COLOR, line_width=max(1.0, 0.4 * lay.lw),
                lighting=False)


def _add_bonds(pl, mesh, pts, color, clim, changes, lay):
    """The bonds at the drawn points ``pts`` (p, 3), coloured by ``color`` over ``clim``;
    the bonds attached since the earlier frame (``changes``) over a green halo."""
    import pyvista as pv

    bonds = pv.UnstructuredGrid(mesh) if not isinstance(mesh, pv.UnstructuredGrid) else mesh.copy()
    bonds.points = pts
    bonds.cell_data["_color"] = _scalars(mesh, color)
    if changes is not None and changes.attached_cells.any():
        halo = bonds.extract_cells(np.flatnonzero(changes.attached_cells))
        halo = halo.translate((0, 0, -0.002), inplace=False)
        pl.add_mesh(halo, color=ATTACHED_COLOR, line_width=lay.halo, lighting=False)
    pl.add_mesh(bonds, scalars="_color", cmap=COLORS[color][2], clim=clim, line_width=lay.lw, lighting=False,
                show_scalar_bar=False)


def _add_color_bar(pl, bar_title, legend_x, lay):
    """The colour bar at the lower left, up to the legend at ``legend_x`` (pixels): labels
    below it, its title above it (drawn as text: VTK puts a horizontal bar's title and
    labels on the same side, where they overlap)."""
    w, h = lay.size
    bar = dict(x=0.08, y=0.025, width=min(0.5, legend_x / w - 0.12), height=0.07)
    sb = pl.add_scalar_bar(title="", color="black", vertical=False, position_x=bar["x"],
                           position_y=bar["y"], width=bar["width"], height=bar["height"], n_labels=5,
                           fmt="%.3g", title_font_size=lay.font, label_font_size=int(1.45 * lay.font),
                           unconstrained_font_size=True)
    sb.SetTextPositionToPrecedeScalarBar()
    pl.add_text(bar_title, position=(int(bar["x"] * w), int((bar["y"] + bar["height"]) * h + 0.25 * lay.font)),
                font_size=lay.font, color="black")


def _add_detached(pl, mesh, prev, pts, period, changes, lay):
    """The bonds of ``prev`` detached since, as dashed lines between the particles' drawn
    positions ``pts``; 2 to 6 dashes, fewer on short segments."""
    import pyvista as pv

    a, b = detached_segments(mesh, prev, pts, period, changes)
    seg_px = float(np.median(np.linalg.norm(b - a, axis=1))) * lay.px
    n_dash = int(np.clip(round(seg_px / (2.5 * lay.dash_lw)), 2, 6))
    dp, dl = _dashes(a + [0, 0, 0.003], b + [0, 0, 0.003], n_dash=n_dash)
    pl.add_mesh(pv.PolyData(dp, lines=dl), color=DETACHED_COLOR, line_width=lay.dash_lw, lighting=False)


def _add_boundary_marks(pl, pts, top_row, bottom_row, load_sign, period, lay):
    """Load arrows over the top row (:func:`load_arrows`) and support hatching under the
    bottom row (:func:`support_hatching`), sized by the rows' particle spacing."""
    import pyvista as pv

    spacing = period / max(len(top_row), len(bottom_row), 1)
    if len(top_row):
        sp, sl, hp, hf = load_arrows(pts, top_row, load_sign, lay, spacing)
        pl.add_mesh(pv.PolyData(sp, lines=sl), color=BOUNDARY_COLOR, line_width=max(1.0, 0.45 * lay.lw),
                    lighting=False)
        pl.add_mesh(pv.PolyData(hp, faces=hf), color=BOUNDARY_COLOR, lighting=False)
    if len(bottom_row):
        hp, hl = support_hatching(pts, bottom_row, lay, spacing)
        pl.add_mesh(pv.PolyData(hp, lines=hl), color=BOUNDARY_COLOR, line_width=max(1.0, 0.4 * lay.lw),
                    lighting=False)


def _add_scale_bar(pl, period, y0, lay):
    """The length scale bar (:func:`scale_bar_length`, with end ticks and its length in ax)
    under the supports (the specimen's lowest y is ``y0``), from the left seam."""
    import pyvista as pv

    h = lay.size[1]
    ell = scale_bar_length(period)
    ysb = y0 - 0.042 * h / lay.px
    tick = 0.006 * h / lay.px
    sa = np.array([[0.0, ysb, 0.006], [0.0, ysb - tick, 0.006], [ell, ysb - tick, 0.006]])
    sbp = np.array([[ell, ysb, 0.006], [0.0, ysb + tick, 0.006], [ell, ysb + tick, 0.006]])
    pp, ll = _segments(sa, sbp)
    pl.add_mesh(pv.PolyData(pp, lines=ll), color="black", line_width=max(1.5, 0.5 * lay.lw), lighting=False)
    tx, ty = lay.to_px(ell, ysb)
    pl.add_text(f"{ell:g} ax", position=(int(tx + 0.6 * lay.font), int(ty - 0.6 * lay.font)),
                font_size=lay.font, color="black")


def _add_points(pl, pts, n, lay):
    """The periodic images (points n and on) as light dots, the particles (the first n) as dark ones."""
    if len(pts) > n:
        pl.add_points(pts[n:] + [0, 0, 0.004], color=GHOST_COLOR, point_size=0.75 * lay.dot,
                      render_points_as_spheres=True)
    pl.add_points(pts[:n] + [0, 0, 0.004], color=PARTICLE_COLOR, point_size=lay.dot,
                  render_points_as_spheres=True)


def _add_texts(pl, legend, legend_x, title, lay):
    """The legend's lines (:func:`_legend`) from ``legend_x`` (pixels) up, and the title's lines at the top."""
    h = lay.size[1]
    step = int(round(2.0 * lay.font))
    for k, (text, col) in enumerate(reversed(legend)):
        pl.add_text(text, position=(int(legend_x), int(LEGEND_Y * h) + k * step), font_size=lay.font, color=col)
    pl.add_text("\n".join(title), position="upper_edge", font_size=lay.title_font, color="black")


def _set_camera(camera, lay):
    """A 2D view of the xy plane, parallel projection, as the layout says."""
    (cx, cy), scale = lay.center, lay.scale
    camera.parallel_projection = True
    camera.focal_point = (cx, cy, 0.0)
    camera.position = (cx, cy, 10.0 * scale + 1.0)
    camera.up = (0.0, 1.0, 0.0)
    camera.parallel_scale = scale
    camera.clipping_range = (0.01, 100.0 * scale + 10.0)


def _title(mesh, magnify=1.0):
    """The frame's title lines: its state, load, stresses, strains and period (nan for what
    the series has not), and the magnification when it is not 1."""
    def g(k):
        return _value(mesh, k, float("nan"))

    lines = [f"state {int(g('state'))}    load {g('load'):.4g}    sigma22 = {g('sigma22'):.4g} c0/ax",
             f"eps11 = {g('eps11'):.4g}    eps22 = {g('eps22'):.4g}    L = {g('L'):.4g} ax"]
    if magnify != 1.0:
        lines.append(f"displacements magnified K = {magnify:g}: drawn at x0 + K (x - x0)")
    return tuple(lines)


def render(run_dir, states="last", color="force", size=(1200, 900), outdir=None, gif=False, fps=8.0,
           magnify=1.0) -> list:
    """Render the chosen written states of ``run_dir``'s series; returns the written paths.

    states : see :func:`select_states`; color : 'force' | 'strain' | 'age';
    size   : (width, height) in pixels; outdir : default ``run_dir/render``;
    magnify: K > 0, displacements drawn K times larger (see :func:`drawn_points`).

    The highlights of a frame compare it with the previous rendered frame (the latest
    rendered state before it); the first frame with the written state before it.
    """
    from .series import open_series

    if color not in COLORS:
        raise InputError(f"--color {color!r}: choose from {tuple(COLORS)}")
    if fps <= 0:
        raise InputError(f"--fps {fps}: must be positive")
    magnify = check_magnify(magnify)
    series = open_series(run_dir)
    chosen = select_states(states, series.states)
    outdir = outdir or os.path.join(run_dir, "render")
    os.makedirs(outdir, exist_ok=True)
    meshes = {s: series.read(s) for s in chosen}
    earlier = _earlier_frames(series, meshes)
    # one colour range, one view and one load direction for all frames
    clim = _color_range(meshes.values(), color)
    bounds = _view_bounds(meshes.values(), magnify)
    peak = _peak_load(meshes.values())
    paths, frames = [], []
    for s in chosen:
        m = meshes[s]
        path = os.path.join(outdir, f"state_{s:06d}_{color}.png")
        sign = np.sign(_value(m, "load", 0.0)) or np.sign(peak) or -1.0
        prev, since = earlier.get(s, (None, None))
        img = draw_frame(m, prev, color, clim, bounds, size, _title(m, magnify), path,
                         magnify=magnify, since=since, load_sign=sign)
        paths.append(path)
        if gif:
            frames.append(img)
    if gif:
        import imageio.v3 as iio

        path = os.path.join(outdir, f"network_{color}.gif")
        iio.imwrite(path, np.stack(frames), duration=int(round(1000.0 / fps)), loop=0)
        paths.append(path)
    return paths


def _earlier_frames(series, meshes):
    """{state: (earlier frame, how the legend names it)}, what each rendered frame of
    ``meshes`` ({state: frame}) compares with: the previous rendered frame, for the first
    one the written state before it (none when it is the series' first)."""
    out = {}
    ordered = sorted(meshes)
    for k, s in enumerate(ordered):
        if k > 0:
            p = ordered[k - 1]
            out[s] = (meshes[p], f"the previous frame, state {p}")
        else:
            i = series.states.index(s)
            if i > 0:
                p = series.states[i - 1]
                out[s] = (series.read(p), f"the previous written state, {p}")
    return out


def _color_range(meshes, color):
    """(vmin, vmax) of the colour map over all ``meshes``: symmetric about 0 for force and
    strain, from 0 for age; (−1, 1) or (0, 1) at the least when every value is 0."""
    values = np.concatenate([_scalars(m, color) for m in meshes])
    if COLORS[color][3]:
        vmax = float(np.abs(values).max()) if len(values) else 1.0
        vmax = vmax if vmax > 1e-14 else 1.0          # an unstressed state (state 0)
        return (-vmax, vmax)
    return (0.0, max(1.0, float(values.max()) if len(values) else 1.0))


def _view_bounds(meshes, magnify):
    """(x0, x1, y0, y1) (ax), the box of every drawn point (:func:`drawn_points`) of all ``meshes``."""
    p = np.concatenate([drawn_points(m, magnify)[0] for m in meshes])
    return (p[:, 0].min(), p[:, 0].max(), p[:, 1].min(), p[:, 1].max())


def _peak_load(meshes):
    """The load of largest magnitude among ``meshes`` (0 without any): the arrows' direction
    in a frame at load 0."""
    loads = np.array([_value(m, "load", 0.0) for m in meshes])
    return loads[np.argmax(np.abs(loads))] if len(loads) else 0.0
