"""Bond networks from and to mesh files of any format meshio knows (VTU, XDMF, Gmsh ``.msh``, VTK, ...).

Reading: :func:`read_network`
-----------------------------
A mesh file is a network when its points are the particles and its line cells the bonds:

* **bonds** are the ``line`` cells; a ``line3`` cell (quadratic edge) is the bond between
  its two *end* nodes (meshio's first two), and a point used only as the middle node of
  ``line3`` cells is dropped, not made a particle. Every other cell type (triangles,
  vertices, ...) is ignored with one :class:`UserWarning` that names the types and counts;
  a file with no line cells at all is an error.
* **periodic image**: a bond (i, j, s), i < j, joins i to the image of j at x_j + s L.
  Its ``s`` comes, in this order, from its ghost end (below), from cell data ``bond_shift``
  (ncdtruss's name) or ``shift`` (both meant for the pair with i < j, whatever the order of
  the cell's nodes), or by the minimum-image convention: ``s = −round((x_j − x_i) / L)``,
  i.e. a line longer than L/2 in x wraps across the seam.
* **ghost points** (ncdtruss's series, and what :func:`write_network` writes): a point with
  point data ``ghost`` = k ≠ 0 is the image at x + k L of a particle, named by point data
  ``particle_id`` if present, else found at (x − k L, y). A cell with a ghost end is the
  bond from the particle at its other end to that image; the two image segments of one
  seam bond collapse to one bond. If cell data ``bond_i``/``bond_j``/``bond_shift`` is
  present it must agree with the geometry.
* **period** L: the ``period`` argument, else field data ``L`` (or ``period``), else cell
  data ``period`` (constant, written by :func:`write_network` because meshio's VTU, XDMF and
  Gmsh writers drop field data), else an error.
* **rest lengths** ``d0``: cell data ``d0`` if present, else the current length (stress free).
* **boundary rows**: point data ``boundary`` (1 bottom = fixed in y, 2 top = loaded) if
  present, else the particles within ``row_tol`` of the lowest / highest y (default
  ``row_tol`` = 1e-6 of the height): right for meshes with straight bottom and top edges,
  not for a disordered specimen, which needs ``boundary`` data or a ``row_tol`` of its own.
  ``bottom`` and ``top`` are sorted by x, so ``bottom[0]`` is the leftmost particle.
* **particle numbering**: the kept points in file order (for ncdtruss's files, point k is
  particle k); bonds in the order of their first cell.

Each bad file gets one :class:`~ncdtruss.errors.InputError` naming the file, the cell or
point index (meshio's order, over all cell types: for VTU the cell id ParaView shows) and
what is allowed. A point in no bond is an error, except in ncdtruss's own files (point data
``ghost`` and cell data ``bond_i``/``bond_j``), where an isolated particle is a state of the
model; ``isolated="keep"`` or ``"error"`` overrides.

Writing: :func:`write_network`, :func:`export_state`
----------------------------------------------------
A network is written in io/series.py's layout: particles are points 0 … n−1, each seam
bond is drawn as two image segments to ghost points appended after them (so every segment
has the bond's true length and direction and the picture is right in ParaView or Gmsh, no
line spans the specimen). Always written: point data ``ghost``, ``particle_id`` (and
``boundary`` when the rows are given), cell data ``bond_i``, ``bond_j``, ``bond_shift``,
``d0`` and ``period``. Vectors of 2 components are padded to 3 (Gmsh and VTK need 3). Field
data (``L`` = the period, and any given) goes into ``.vtu`` files only (added to meshio's
output, which has none); the other formats drop it. ``.msh`` is written as Gmsh 2.2 (all
bonds in the physical group "bonds"; meshio's own default for ``.msh`` would be ANSYS), pass
``file_format="gmsh"`` for 4.1; ``.vtk`` as legacy VTK 4.2 (ParaView does not read the
integer arrays of meshio's VTK 5.1). Every file written here is read back before
:func:`write_network` returns (``verify``): a format that does not give back the same
network (STL, OFF, Medit, Abaqus, ... keep no line cells or not the ghost / bond fields) is
an InputError and its file is removed. Formats that pass: .vtu, .vtk, .xdmf, .msh (2.2 and
4.1), and with meshio 5.3 also .med, .dat (Tecplot), .hmf.

For a run's time series, :func:`read_state` reads one written state (``network.pvd`` and
its VTU files through meshio; a state written in pieces under MPI, a ``.pvtu``, put back
together by :func:`ncdtruss.io.series.pvtu_arrays`; a run that wrote only
``network.xdmf`` read here with h5py, since meshio's XDMF reader takes neither per-state
meshes nor grid-centred attributes) and :func:`export_state` writes it in another format
(``ncdtruss export``).
"""
from __future__ import annotations

import contextlib
import io as _io
import os
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..bonds import Bonds, bond_vectors, pair_keys
from ..errors import InputError

# data that read_network interprets itself (not passed on as fields)
_POINT_STRUCTURE = ("ghost", "particle_id", "boundary", "gmsh:dim_tags")
_CELL_STRUCTURE = ("bond_i", "bond_j", "bond_shift", "shift", "d0", "period",
                   "gmsh:physical", "gmsh:geometrical", "cell_tags")
_WRITTEN_POINT = ("ghost", "particle_id", "boundary")
_WRITTEN_CELL = ("bond_i", "bond_j", "bond_shift", "d0", "period")


@dataclass
class Network:
    """A bond network read from a mesh file.

    positions     : (n, 2) float, particle positions
    i, j, shift   : (b,) int64, bonds (i < j; j's image at x_j + shift·L)
    d0            : (b,) float, rest lengths
    bottom, top   : int64 indices of the fixed (u_y = 0) and loaded rows, sorted by x
    period        : L, the period in x
    point_data    : other per-particle fields of the file, (n, ...) arrays
    cell_data     : other per-bond fields (from each bond's first cell), (b, ...) arrays
    field_data    : the file's size-one numeric field data, as Python scalars
    rows          : "boundary" (from point data) or "tolerance" (lowest / highest y)
    point_ids     : (n,) int64, each particle's point index in the file
    path          : the file read (None for a mesh in memory)
    """

    positions: np.ndarray
    i: np.ndarray
    j: np.ndarray
    shift: np.ndarray
    d0: np.ndarray
    bottom: np.ndarray
    top: np.ndarray
    period: float
    point_data: dict = field(default_factory=dict)
    cell_data: dict = field(default_factory=dict)
    field_data: dict = field(default_factory=dict)
    rows: str = "boundary"
    point_ids: np.ndarray = None
    path: str = None

    @property
    def n(self) -> int:
        return len(self.positions)

    def __len__(self) -> int:
        return len(self.i)

    def keys(self) -> np.ndarray:
        """The int64 pair key of each bond (:func:`ncdtruss.bonds.pair_keys`)."""
        return pair_keys(self.i, self.j, self.shift, self.n)

    def bonds(self) -> Bonds:
        """The bond set as :class:`~ncdtruss.bonds.Bonds` (``born`` from cell data, else 0)."""
        born = self.cell_data.get("born")
        return Bonds(self.i, self.j, self.shift, self.d0,
                     None if born is None else np.rint(np.asarray(born, float)).astype(np.int64))

    def write(self, path, file_format=None) -> str:
        """Write with :func:`write_network`, rows, fields and all."""
        return write_network(path, self.positions, self.period, self.i, self.j, self.shift, self.d0,
                             self.point_data, self.cell_data, self.field_data,
                             bottom=self.bottom, top=self.top, file_format=file_format)


# -- formats ---------------------------------------------------------------------------------------

def _extension_formats(path):
    """meshio's formats for the extension of ``path`` (longest suffix last, as meshio)."""
    import meshio

    table = meshio.extension_to_filetypes
    ext, out = "", []
    for suffix in reversed(Path(path).suffixes):
        ext = (suffix + ext).lower()
        out += [f for f in table.get(ext, []) if f not in out]
    return out


def _extensions():
    import meshio

    return ", ".join(sorted(meshio.extension_to_filetypes))


SERIES_HINT = ("a run's time series holds many states: read one with ncdtruss.io.mesh.read_state(RUN_DIR, state) "
               "or write it out with `ncdtruss export RUN_DIR --state K -o FILE`")


def _read_mesh(path, file_format=None):
    """meshio.read, with one InputError when no format of the extension reads the file.

    meshio 5.3 prints its reader's complaint and calls ``sys.exit`` when a reader fails,
    so its output is captured and SystemExit turned into the error."""
    import meshio

    fmts = [file_format] if file_format else _extension_formats(path)
    series = os.path.basename(path) in ("network.pvd", "network.xdmf")
    if not fmts:
        hint = SERIES_HINT if series else f"meshio reads {_extensions()}"
        raise InputError(f"{path}: not a mesh file meshio reads (unknown extension "
                         f"{''.join(Path(path).suffixes)!r}); {hint}")
    if "gmsh" in fmts:                       # .msh is ANSYS or Gmsh: Gmsh first
        fmts = ["gmsh"] + [f for f in fmts if f != "gmsh"]
    why = []
    for fmt in fmts:
        out = _io.StringIO()
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
                return meshio.read(path, file_format=fmt)
        except SystemExit:
            said = " ".join(out.getvalue().split())
            why.append(f"{fmt}: {said[:200] or 'not a ' + fmt + ' file'}")
        except Exception as e:  # any reader failure: the file is not of this format
            why.append(f"{fmt}: {type(e).__name__}: {' '.join(str(e).split())[:200]}")
    hint = SERIES_HINT if series else (f"give a mesh file of the format its extension says "
                                       f"(meshio reads {_extensions()})")
    raise InputError(f"{path}: meshio could not read it as {' or '.join(fmts)} ({'; '.join(why)}); {hint}")


def _write_format(path, file_format):
    if file_format:
        return file_format
    fmts = _extension_formats(path)
    if not fmts:
        raise InputError(f"{path}: unknown mesh file extension {''.join(Path(path).suffixes)!r}; "
                         f"meshio writes {_extensions()} (e.g. .msh, .vtu, .xdmf, .vtk)")
    if "gmsh" in fmts:
        return "gmsh22"
    if fmts[0] == "vtk":
        return "vtk42"       # ParaView's legacy reader rejects the type names of meshio's VTK 5.1
    return fmts[0]


# -- reading -------------------------------------------------------------------------------------

def read_network(path, period=None, *, row_tol=None, isolated=None) -> Network:
    """The network of a mesh file (see the module docstring for every convention).

    period   : L; overrides the file's field data ``L``/``period`` and cell data ``period``
    row_tol  : distance from the lowest / highest y within which particles form the bottom /
               top row when the file has no point data ``boundary`` (default 1e-6 · height)
    isolated : "error" (a point in no bond is an error) or "keep"; default "keep" for
               ncdtruss's own files, "error" for any other
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such mesh file")
    return network_from_mesh(_read_mesh(path), period, name=path, row_tol=row_tol, isolated=isolated)


def _err(name, what):
    return InputError(f"{name}: {what}")


def _first(mask):
    """The index of the first True in a 1-D boolean array, or None when there is none."""
    hits = np.flatnonzero(mask)
    return int(hits[0]) if hits.size else None


def _int_array(a, name, label, what):
    """Integer-valued data (Gmsh stores every field as float) as int64."""
    a = np.asarray(a)
    if a.ndim == 2 and a.shape[1] == 1:
        a = a[:, 0]
    if a.ndim != 1:
        raise _err(name, f"{label} {what!r} has shape {a.shape}; expected one value per {label.split()[0]}")
    if a.dtype.kind in "iub":
        return a.astype(np.int64)
    f = np.asarray(a, float)
    k = _first(~(np.isfinite(f) & (f == np.round(f))))
    if k is not None:
        raise _err(name, f"{label} {what!r} of {label.split()[0]} {k} is {f[k]!r}; expected an integer")
    return f.astype(np.int64)


def _column(a):
    """A one-component field as a 1-D array (VTU scalars may read as (k, 1))."""
    return a[:, 0] if a.ndim == 2 and a.shape[1] == 1 else a


def _describe(counts):
    """{cell type: count} as words, e.g. "1 vertex, 2 triangle"."""
    return ", ".join(f"{n} {t}" for t, n in counts.items())


def network_from_mesh(mesh, period=None, *, name="mesh", row_tol=None, isolated=None) -> Network:
    """The network of a ``meshio.Mesh`` already in memory (``name`` is used in messages);
    see :func:`read_network`.

    The steps, each checking what it reads (so the first thing wrong in a file is the
    error): the points, the line cells and their data, the ghost points and which points
    are particles, the period, the particle each ghost images, the segments between
    particles with their seam shifts and lengths, the collapse of a seam bond's two image
    segments into one bond, isolated particles, rest lengths and boundary rows."""
    x, scale = _points(mesh, name)
    npt = len(x)
    cells = _line_cells(mesh, name, npt)
    cdat = _cell_data(mesh, cells.blocks, name)
    pdat = _point_data(mesh, name, npt)
    ghost = _ghost_flags(name, pdat, npt)
    keep = _particle_mask(ghost, cells)
    kept = np.flatnonzero(keep)                  # particle k is point kept[k] of the file
    X = x[kept]
    L, how = _period(name, period, mesh, cdat)
    owner = _owners(name, x, ghost, keep, pdat, L, how, scale)
    seg = _segments(name, cells, owner, kept, ghost)
    shift = _shifts(name, seg, cdat, X, L)
    _check_bond_ids(name, seg, cdat)
    d = _lengths(name, seg, shift, X, L, how)
    first = _bond_cells(name, seg, shift, len(kept))
    i, j, s = seg.lo[first], seg.hi[first], shift[first]
    _check_isolated(name, isolated, pdat, cdat, kept, i, j)
    d0 = _rest_lengths(name, cdat, first, d, cells.ids)
    bottom, top, rows = _rows(name, pdat, kept, X, row_tol)
    pd, cd, fd = _other_fields(mesh, pdat, cdat, kept, first)
    return Network(X, i.astype(np.int64), j.astype(np.int64), s.astype(np.int64), d0, bottom, top,
                   float(L), pd, cd, fd, rows, kept.astype(np.int64), name)


def _points(mesh, name):
    """The file's points as (x, scale): x (npt, 2) float, the x, y of every point (ax), checked
    to be finite and 2D (z = 0 up to 1e-12 · scale); scale = max(1, largest |coordinate|) (ax)."""
    pts = np.asarray(mesh.points, dtype=float)
    if pts.size == 0:
        raise _err(name, "no points; a network is points (the particles) joined by line cells (the bonds)")
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise _err(name, f"points of shape {pts.shape}; expected 2D points (n, 2) or (n, 3) with z = 0")
    k = _first(~np.isfinite(pts).all(axis=1))
    if k is not None:
        raise _err(name, f"point {k} has a non-finite coordinate {tuple(pts[k].tolist())}; every coordinate "
                         "must be a finite number")
    scale = max(1.0, float(np.abs(pts).max()))
    if pts.shape[1] == 3:
        zbad = np.abs(pts[:, 2]) > 1e-12 * scale
        k = _first(zbad)
        if k is not None:
            raise _err(name, f"point {k} has z = {pts[k, 2]:.6g}; a network is 2D: every point needs z = 0 "
                             f"({int(zbad.sum())} point(s) have z != 0)")
    return np.ascontiguousarray(pts[:, :2]), scale


@dataclass
class _LineCells:
    """The file's line and line3 cells (the bonds as drawn), in meshio's order.

    ends   : (m, 2) int64, the point indices of each cell's two end nodes (a line3's first two)
    ids    : (m,) int64, each cell's index over all cell blocks (the cell id in messages)
    middle : (m3,) int64, the middle nodes of the line3 cells
    blocks : the indices of the cell blocks they come from (to pick their cell data)
    """

    ends: np.ndarray
    ids: np.ndarray
    middle: np.ndarray
    blocks: list


def _line_cells(mesh, name, npt) -> _LineCells:
    """The line and line3 cells of ``mesh``, checked to join existing points; every other cell
    type is left out with one UserWarning (for the caller of read_network / network_from_mesh)."""
    ends, ids, mids, blocks, ignored = [], [], [], [], {}
    offset = 0
    for bk, block in enumerate(mesh.cells):
        data = np.asarray(block.data)
        nc = len(data)
        if block.type in ("line", "line3") and nc:
            ends.append(data[:, :2].astype(np.int64))
            ids.append(offset + np.arange(nc))
            blocks.append(bk)
            if block.type == "line3":
                mids.append(data[:, 2].astype(np.int64))
        elif nc:
            ignored[block.type] = ignored.get(block.type, 0) + nc
        offset += nc
    if not ends:
        found = f"it has {_describe(ignored)} cells" if ignored else "it has no cells at all"
        raise _err(name, f"no line cells (bonds): {found}; a network is points joined by 'line' "
                         "(or 'line3') cells")
    if ignored:
        warnings.warn(f"{name}: ignored {_describe(ignored)} cell(s); only line and line3 cells are bonds",
                      UserWarning, stacklevel=4)
    cells = _LineCells(np.concatenate(ends), np.concatenate(ids),
                       np.concatenate(mids) if mids else np.zeros(0, np.int64), blocks)
    c = cells.ends
    k = _first(((c < 0) | (c >= npt)).any(axis=1))
    if k is not None:
        raise _err(name, f"cell {cells.ids[k]} joins points {c[k, 0]} and {c[k, 1]}, but the file has points "
                         f"0..{npt - 1} only (a bond to a missing point)")
    if ((cells.middle < 0) | (cells.middle >= npt)).any():
        raise _err(name, f"a line3 cell has a middle node outside the points 0..{npt - 1}")
    return cells


def _cell_data(mesh, blocks, name="mesh"):
    """The cell data given on every line block, one row per line cell: {name: (m, ...) array};
    an error naming the field when a block's data has not one row per cell."""
    out = {}
    for key, arrays in mesh.cell_data.items():
        if not all(bk < len(arrays) for bk in blocks):
            continue
        for bk in blocks:
            if len(arrays[bk]) != len(mesh.cells[bk].data):
                raise _err(name, f"cell data {key!r} has {len(arrays[bk])} values for the "
                                 f"{len(mesh.cells[bk].data)} {mesh.cells[bk].type} cells of block {bk}")
        out[key] = _column(np.concatenate([np.asarray(arrays[bk]) for bk in blocks]))
    return out


def _point_data(mesh, name, npt):
    """The point data, checked to have one row per point: {name: (npt, ...) array}."""
    pdat = {k: _column(np.asarray(v)) for k, v in mesh.point_data.items()}
    for k, v in pdat.items():
        if len(v) != npt:
            raise _err(name, f"point data {k!r} has {len(v)} values for {npt} points")
    return pdat


def _ghost_flags(name, pdat, npt):
    """(npt,) int64, point data ``ghost``: 0 for a particle, 1 / -1 for the image one period
    L to the right / left of one (all 0 when the file has no ``ghost``)."""
    if "ghost" not in pdat:
        return np.zeros(npt, np.int64)
    ghost = _int_array(pdat["ghost"], name, "point data", "ghost")
    k = _first(np.abs(ghost) > 1)
    if k is not None:
        raise _err(name, f"point {k} has ghost = {ghost[k]}; allowed: 0 (a particle), -1 or 1 (its image "
                         "one period to the left or right)")
    return ghost


def _particle_mask(ghost, cells):
    """(npt,) bool, the points that are particles: not ghosts, and not used only as the middle
    node of line3 cells."""
    keep = ghost == 0
    if len(cells.middle):
        used = np.zeros(len(ghost), bool)
        used[cells.ends.ravel()] = True
        only_mid = np.zeros(len(ghost), bool)
        only_mid[cells.middle] = True
        keep &= ~(only_mid & ~used)
    return keep


def _owners(name, x, ghost, keep, pdat, L, how, scale):
    """(npt,) int64, the particle (its point index) each point stands for: a particle itself,
    a ghost the particle it images (:func:`_ghost_owners`), a dropped line3 middle node -1."""
    kept = np.flatnonzero(keep)
    owner = np.full(len(x), -1, np.int64)
    owner[kept] = kept
    gp = np.flatnonzero(ghost != 0)
    if len(gp):
        owner[gp] = _ghost_owners(name, x, ghost, keep, gp, pdat, L, how, 1e-9 * max(L, scale))
    return owner


def _ghost_owners(name, x, ghost, keep, gp, pdat, L, how, tol):
    """(g,) int64, the particle point of each ghost point ``gp``: named by point data
    ``particle_id`` (checked to be a particle sitting at the ghost's x − ghost·L, y within
    ``tol`` (ax)), else the particle found there."""
    image = x[gp].copy()
    image[:, 0] -= ghost[gp] * L
    if "particle_id" in pdat:
        pid = _int_array(pdat["particle_id"], name, "point data", "particle_id")[gp]
        ok = (pid >= 0) & (pid < len(x))
        ok[ok] = keep[pid[ok]]
        k = _first(~ok)
        if k is not None:
            raise _err(name, f"point {gp[k]} is a ghost (ghost = {ghost[gp[k]]}) of particle_id {pid[k]}, "
                             "which is not a particle point; particle_id must name a point with ghost = 0")
        k = _first(np.hypot(*(x[pid] - image).T) > tol)
        if k is not None:
            raise _err(name, f"point {gp[k]} is a ghost (ghost = {ghost[gp[k]]}) of point {pid[k]} but does "
                             f"not sit at its image x + ghost*L (L = {L:.10g} from {how}); check the period")
        return pid
    from scipy.spatial import cKDTree

    kept = np.flatnonzero(keep)
    if len(kept) == 0:
        raise _err(name, "every point is a ghost (point data 'ghost' != 0); a network needs particles")
    dist, near = cKDTree(x[kept]).query(image)
    k = _first(dist > tol)
    if k is not None:
        raise _err(name, f"point {gp[k]} is a ghost (ghost = {ghost[gp[k]]}) but no particle sits at its "
                         f"image (x - ghost*L, y) with L = {L:.10g} from {how}; check the period")
    return kept[near]


@dataclass
class _Segments:
    """The line cells as segments between two particles, one row per cell, (m,) int64 each.

    ids         : the cell's index in the file (for messages)
    a, b        : the point indices of its two end nodes, in the cell's order
    na, nb      : the particles (indices into the kept points) those two ends stand for
    ka, kb      : the ghost flags of the two end points (0: a particle, ±1: an image)
    lo, hi      : na, nb in order, lo < hi: the bond (i, j) the segment draws
    has_ghost   : whether an end is a ghost point
    ghost_shift : the shift of hi relative to lo that the ghost ends give (kb − ka seen from lo)
    """

    ids: np.ndarray
    a: np.ndarray
    b: np.ndarray
    na: np.ndarray
    nb: np.ndarray
    ka: np.ndarray
    kb: np.ndarray
    lo: np.ndarray = field(init=False)
    hi: np.ndarray = field(init=False)
    has_ghost: np.ndarray = field(init=False)
    ghost_shift: np.ndarray = field(init=False)

    def __post_init__(self):
        flip = self.na > self.nb
        self.lo = np.where(flip, self.nb, self.na)
        self.hi = np.where(flip, self.na, self.nb)
        self.has_ghost = (self.ka != 0) | (self.kb != 0)
        self.ghost_shift = np.where(flip, self.ka - self.kb, self.kb - self.ka)


def _segments(name, cells, owner, kept, ghost) -> _Segments:
    """The cells as segments between particles (``owner`` of each point, :func:`_owners`),
    checked to end at particles or their images and to join two different particles."""
    a, b = cells.ends[:, 0], cells.ends[:, 1]
    pa, pb = owner[a], owner[b]
    k = _first((pa < 0) | (pb < 0))
    if k is not None:
        raise _err(name, f"cell {cells.ids[k]} ends at a point that is only a line3 middle node")
    k = _first(pa == pb)
    if k is not None:
        what = "itself" if a[k] == b[k] else f"point {b[k]}, an image of the same particle {pa[k]}"
        raise _err(name, f"cell {cells.ids[k]} joins point {a[k]} to {what}; a bond joins two different particles")
    particle = np.full(len(owner), -1, np.int64)      # point index -> particle index
    particle[kept] = np.arange(len(kept))
    return _Segments(cells.ids, a, b, particle[pa], particle[pb], ghost[a], ghost[b])


def _shifts(name, seg, cdat, X, L):
    """(m,) int64, each segment's seam shift s (the bond joins lo to hi's image at x_hi + s L):
    from its ghost end, else cell data ``bond_shift`` or ``shift`` (which must agree with a
    ghost end), else the minimum image of the particles ``X`` (n, 2); checked to be -1, 0 or 1."""
    sname = "bond_shift" if "bond_shift" in cdat else ("shift" if "shift" in cdat else None)
    if sname is not None:
        given = _int_array(cdat[sname], name, "cell data", sname)
        k = _first(seg.has_ghost & (given != seg.ghost_shift))
        if k is not None:
            raise _err(name, f"cell {seg.ids[k]}: cell data {sname!r} = {given[k]} but its ghost end puts the "
                             f"bond ({seg.lo[k]}, {seg.hi[k]}) at shift {seg.ghost_shift[k]}; the two must agree")
        shift = np.where(seg.has_ghost, seg.ghost_shift, given)
    else:
        minimum_image = -np.rint((X[seg.hi, 0] - X[seg.lo, 0]) / L).astype(np.int64)
        shift = np.where(seg.has_ghost, seg.ghost_shift, minimum_image)
    k = _first(np.abs(shift) > 1)
    if k is not None:
        raise _err(name, f"cell {seg.ids[k]}: bond ({seg.lo[k]}, {seg.hi[k]}) would have shift {shift[k]}; "
                         f"allowed: -1, 0, 1 (particles must lie within one period L = {L:.10g} in x)")
    return shift


def _check_bond_ids(name, seg, cdat):
    """Cell data ``bond_i``, ``bond_j`` (ncdtruss's files), when given, must name the
    particles each cell joins."""
    if "bond_i" not in cdat or "bond_j" not in cdat:
        return
    bi = _int_array(cdat["bond_i"], name, "cell data", "bond_i")
    bj = _int_array(cdat["bond_j"], name, "cell data", "bond_j")
    k = _first((bi != seg.lo) | (bj != seg.hi))
    if k is not None:
        raise _err(name, f"cell {seg.ids[k]}: cell data bond_i, bond_j = ({bi[k]}, {bj[k]}) but the cell joins "
                         f"particles {seg.lo[k]} and {seg.hi[k]}; the two must agree")


def _lengths(name, seg, shift, X, L, how):
    """(m,) float, each segment's bond length |x_hi + shift·L e_x − x_lo| (ax), checked to be
    positive and below L/2 (the nearest image)."""
    r = bond_vectors(X, L, seg.lo, seg.hi, shift)
    d = np.hypot(r[:, 0], r[:, 1])
    k = _first(d == 0)
    if k is not None:
        raise _err(name, f"cell {seg.ids[k]} joins points {seg.a[k]} and {seg.b[k]}, which sit at the same place "
                         "(a zero-length bond); bonds need a positive length")
    k = _first(d >= L / 2)
    if k is not None:
        raise _err(name, f"cell {seg.ids[k]}: bond ({seg.lo[k]}, {seg.hi[k]}, shift {shift[k]}) is {d[k]:.6g} "
                         f"long, not below L/2 = {L / 2:.6g} (L = {L:.10g} from {how}); every bond must be shorter "
                         "than half the period (its nearest image): check the period or the mesh")
    return d


def _bond_cells(name, seg, shift, n):
    """The cells that are the bonds, (b,) indices into the segments in file order: the first
    cell of each (lo, hi, shift). A seam bond may be drawn as two image segments, one from
    each end to a ghost point; they are one bond. Any other repeat is an error."""
    keys = pair_keys(seg.lo, seg.hi, shift, max(n, 1))
    # side 0: no ghost end; 1: from lo to hi's image; 2: from hi to lo's image; 3: ghost to ghost
    pend = np.where(seg.ka == 0, seg.na, seg.nb)     # the particle end of a ghost segment
    side = np.where(~seg.has_ghost, 0, np.where((seg.ka != 0) & (seg.kb != 0), 3, np.where(pend == seg.lo, 1, 2)))
    order = np.lexsort((seg.ids, side, keys))
    ks, ss = keys[order], side[order]
    dup = np.flatnonzero((ks[1:] == ks[:-1]) & ~((ss[:-1] == 1) & (ss[1:] == 2)))
    if dup.size:
        p, q = order[dup[0]], order[dup[0] + 1]
        first, second = sorted((int(seg.ids[p]), int(seg.ids[q])))
        raise _err(name, f"cells {first} and {second} are the same bond (i, j, shift) = ({seg.lo[p]}, {seg.hi[p]}, "
                         f"{shift[p]}) (duplicate bonds); each bond once (a seam bond may be drawn as one segment "
                         "from each end, to ghost points)")
    _, first_cell = np.unique(keys, return_index=True)
    return np.sort(first_cell)


def _check_isolated(name, isolated, pdat, cdat, kept, i, j):
    """With ``isolated`` "error" (the default for a file not ncdtruss's own: point data
    ``ghost`` and cell data ``bond_i``/``bond_j``), every particle must be in a bond (i, j)."""
    own = "ghost" in pdat and "bond_i" in cdat and "bond_j" in cdat
    mode = isolated if isolated is not None else ("keep" if own else "error")
    if mode not in ("keep", "error"):
        raise InputError(f"isolated = {isolated!r}: choose 'keep' or 'error'")
    if mode == "keep":
        return
    inbond = np.zeros(len(kept), bool)
    inbond[i] = True
    inbond[j] = True
    k = _first(~inbond)
    if k is not None:
        raise _err(name, f"point {int(kept[k])} is in no bond (no line cell uses it; {int((~inbond).sum())} such "
                         "point(s)); every point must be a particle with a bond: remove it, or read with "
                         "isolated='keep'")


def _rest_lengths(name, cdat, first, d, ids):
    """(b,) float, the bonds' rest lengths d0 (ax): cell data ``d0`` of each bond's first cell
    (``first``), checked to be positive, else the current lengths ``d`` (stress free)."""
    if "d0" not in cdat:
        return d[first].copy()
    d0 = np.asarray(cdat["d0"], float)[first]
    if d0.ndim != 1:
        raise _err(name, f"cell data 'd0' has shape {cdat['d0'].shape}; expected one rest length per cell")
    k = _first(~(np.isfinite(d0) & (d0 > 0)))
    if k is not None:
        raise _err(name, f"cell {ids[first[k]]} has d0 = {d0[k]!r}; a rest length must be a positive number")
    return d0


def _other_fields(mesh, pdat, cdat, kept, first):
    """The fields that read_network does not interpret itself, as (point_data, cell_data,
    field_data): point data per particle (rows ``kept``), cell data per bond (its first cell,
    rows ``first``), and the size-one numeric field data as Python scalars."""
    pd = {k: v[kept] for k, v in pdat.items() if k not in _POINT_STRUCTURE}
    cd = {k: v[first] for k, v in cdat.items() if k not in _CELL_STRUCTURE}
    fd = {}
    for k, v in mesh.field_data.items():
        v = np.asarray(v)
        if v.size == 1 and v.dtype.kind in "iuf":
            fd[k] = int(v.ravel()[0]) if v.dtype.kind in "iu" else float(v.ravel()[0])
    return pd, cd, fd


def _period(name, period, mesh, cdat):
    """(L, where it came from)."""
    if period is not None:
        L, how = period, "the period argument"
    else:
        L = how = None
        for key in ("L", "period"):
            v = mesh.field_data.get(key)
            if v is not None and np.size(v) == 1:
                L, how = float(np.asarray(v).ravel()[0]), f"field data {key!r}"
                break
        if L is None and "period" in cdat:
            v = np.asarray(cdat["period"], float).ravel()
            if len(v) and np.all(v == v[0]):
                L, how = float(v[0]), "cell data 'period'"
            else:
                raise _err(name, "cell data 'period' is not the same on every line cell; it must be the one "
                                 "period L")
        if L is None:
            raise _err(name, "no period: the file has no field data 'L' or 'period' and no cell data 'period'; "
                             "give it (read_network(path, period=L)), the width in x of the periodic specimen")
    try:
        L = float(L)
    except (TypeError, ValueError):
        raise _err(name, f"period {L!r} ({how}) is not a number") from None
    if not (np.isfinite(L) and L > 0):
        raise _err(name, f"period L = {L!r} ({how}); it must be a positive number")
    return L, how


def _by_x(idx, X):
    """The particle indices ``idx`` sorted by x (then by index)."""
    return idx[np.lexsort((idx, X[idx, 0]))]


def _rows(name, pdat, kept, X, row_tol):
    """(bottom, top, how): the boundary rows as particle indices sorted by x, from point data
    ``boundary`` (how = "boundary"), else the particles within ``row_tol`` (ax; default 1e-6
    of the height) of the lowest / highest y of ``X`` (n, 2) (how = "tolerance")."""
    if "boundary" in pdat:
        flag = _int_array(pdat["boundary"], name, "point data", "boundary")[kept]
        k = _first(~np.isin(flag, (0, 1, 2)))
        if k is not None:
            raise _err(name, f"point {kept[k]} has boundary = {flag[k]}; allowed: 0 (none), 1 (bottom row, "
                             "fixed in y), 2 (top row, loaded)")
        bottom, top = np.flatnonzero(flag == 1), np.flatnonzero(flag == 2)
        for row, what, v in ((bottom, "bottom", 1), (top, "top", 2)):
            if len(row) == 0:
                raise _err(name, f"no {what} row: point data 'boundary' marks no particle {v} ({what}); the "
                                 "network needs a bottom row (1, fixed in y) and a top row (2, loaded)")
        return _by_x(bottom, X), _by_x(top, X), "boundary"
    y = X[:, 1]
    if len(y) == 0:
        raise _err(name, "no particles, so no bottom or top row")
    ymin, ymax = float(y.min()), float(y.max())
    tol = 1e-6 * (ymax - ymin) if row_tol is None else float(row_tol)
    if not (np.isfinite(tol) and tol >= 0):
        raise InputError(f"row_tol = {row_tol!r}: expected a distance >= 0")
    bottom = np.flatnonzero(y <= ymin + tol)
    top = np.flatnonzero(y >= ymax - tol)
    if len(bottom) == 0 or len(top) == 0:
        raise _err(name, "no bottom or no top row found")
    if np.intersect1d(bottom, top).size:
        raise _err(name, f"no separate bottom and top rows: the particles within row_tol = {tol:.6g} of the lowest "
                         f"y ({ymin:.6g}) and of the highest ({ymax:.6g}) overlap; give point data 'boundary' "
                         "(1 bottom, 2 top) or a smaller row_tol")
    return _by_x(bottom, X), _by_x(top, X), "tolerance"


# -- writing ---------------------------------------------------------------------------------------

def _pad3(v):
    """A field of 2-vectors (k, 2) padded to (k, 3) with z = 0 (Gmsh and VTK need 3); any other as it is."""
    if v.ndim == 2 and v.shape[1] == 2:
        return np.column_stack([v, np.zeros(len(v), v.dtype)])
    return v


def write_network(path, positions, period, i, j, shift, d0, point_data=None, cell_data=None, field_data=None,
                  *, bottom=None, top=None, file_format=None, verify=True) -> str:
    """Write a network state as points + line cells in the format of ``path``'s extension
    (or ``file_format``, a meshio format name such as "gmsh", "gmsh22", "vtk42"); the
    layout is io/series.py's (module docstring). ``point_data`` arrays have one row per
    particle, ``cell_data`` one per bond; the ghost points and second segments get copies.
    ``bottom``/``top`` (index arrays) are written as point data ``boundary``.

    With ``verify`` (default) the file is read back with :func:`read_network`: a format that
    loses the bonds, positions, rest lengths or rows (meshio's STL, OFF, Medit, ... keep no
    line cells or not the fields) is an InputError and its file is removed. What meshio
    says while writing (a field it skips) becomes one UserWarning. Returns path."""
    import meshio

    path = os.fspath(path)
    fmt = _write_format(path, file_format)
    net = _network_to_write(positions, period, i, j, shift, d0, bottom, top)
    drawing = _drawing(net)
    pd, cd = _drawn_fields(net, drawing, point_data, cell_data)
    fd = _gmsh_groups(fmt, cd, len(drawing.cells))
    mesh = meshio.Mesh(drawing.points, [("line", drawing.cells)], point_data=pd,
                       cell_data={k: [v] for k, v in cd.items()}, field_data=fd)
    _write_checked(path, mesh, fmt, net, field_data, verify)
    return path


def _network_to_write(positions, period, i, j, shift, d0, bottom, top) -> Network:
    """write_network's arguments, checked (a ValueError names what is wrong), as a
    :class:`Network`: positions (n, 2) float, i, j, shift (b,) int64, d0 (b,) float, the
    period a float, ``bottom`` / ``top`` as given (None: not written)."""
    x = np.asarray(positions, float)
    if x.ndim != 2 or x.shape[1] != 2:
        raise ValueError(f"positions must have shape (n, 2), got {x.shape}")
    n = len(x)
    i, j, shift = (np.asarray(a, np.int64).ravel() for a in (i, j, shift))
    d0 = np.asarray(d0, float).ravel()
    b = len(i)
    if not (len(j) == len(shift) == len(d0) == b):
        raise ValueError(f"i, j, shift, d0 must have one value per bond: {len(i)}, {len(j)}, {len(shift)}, {len(d0)}")
    if b and ((i < 0).any() or (j >= n).any() or (i >= j).any() or (np.abs(shift) > 1).any()):
        raise ValueError("bonds need 0 <= i < j < n and shift in {-1, 0, 1}")
    return Network(x, i, j, shift, d0, bottom, top, float(period))


@dataclass
class _Drawing:
    """io/series.py's drawing of a network of n particles and b bonds, ms of them seam bonds
    (shift != 0): particles are points 0 … n−1; a seam bond is drawn as two image segments,
    I → image of J and J → image of I, to ghost points appended after the particles.

    points    : (n + 2 ms, 3) float, the points (z = 0) (ax)
    cells     : (b + ms, 2) int64, the line cells: cell k draws bond k (a seam bond's first
                segment), the seam bonds' second segments follow
    ghost     : (n + 2 ms,) int32, point data ``ghost``: 0 for a particle, ±1 for an image
    point_src : (n + 2 ms,) the particle each point draws
    cell_src  : (b + ms,) the bond each cell draws
    """

    points: np.ndarray
    cells: np.ndarray
    ghost: np.ndarray
    point_src: np.ndarray
    cell_src: np.ndarray


def _drawing(net) -> _Drawing:
    """The points and line cells that draw ``net`` (:class:`_Drawing`)."""
    n, b = net.n, len(net)
    seam = np.flatnonzero(net.shift != 0)
    ms = len(seam)
    ghost_of = np.concatenate([net.j[seam], net.i[seam]])     # the particle each ghost point images
    ghost_shift = np.concatenate([net.shift[seam], -net.shift[seam]])
    points = np.zeros((n + 2 * ms, 3))
    points[:n, :2] = net.positions
    points[n:, :2] = net.positions[ghost_of]
    points[n:, 0] += ghost_shift * net.period
    cells = np.empty((b + ms, 2), np.int64)
    cells[:b, 0], cells[:b, 1] = net.i, net.j
    cells[seam, 1] = n + np.arange(ms)                # I -> image of J
    cells[b:, 0] = net.j[seam]
    cells[b:, 1] = n + ms + np.arange(ms)             # J -> image of I
    return _Drawing(points, cells, np.concatenate([np.zeros(n, np.int32), ghost_shift.astype(np.int32)]),
                    np.concatenate([np.arange(n), ghost_of]), np.concatenate([np.arange(b), seam]))


def _drawn_fields(net, drawing, point_data, cell_data):
    """(point data, cell data) of the drawing: what write_network always writes (module
    docstring), then the caller's fields, each point / cell getting its particle's / bond's row."""
    psrc, csrc = drawing.point_src, drawing.cell_src
    pd = {"ghost": drawing.ghost, "particle_id": psrc.astype(np.int32)}
    if net.bottom is not None or net.top is not None:
        flag = np.zeros(net.n, np.int32)
        flag[np.asarray(net.bottom if net.bottom is not None else [], np.int64)] = 1
        flag[np.asarray(net.top if net.top is not None else [], np.int64)] = 2
        pd["boundary"] = flag[psrc]
    cd = {"bond_i": net.i[csrc].astype(np.int32), "bond_j": net.j[csrc].astype(np.int32),
          "bond_shift": net.shift[csrc].astype(np.int32), "d0": net.d0[csrc], "period": np.full(len(csrc), net.period)}
    _copy_fields(pd, point_data, net.n, psrc, _WRITTEN_POINT, "point")
    _copy_fields(cd, cell_data, len(net), csrc, _WRITTEN_CELL, "cell")
    return pd, cd


def _copy_fields(out, data, count, src, reserved, what):
    """Add the caller's ``what`` ("point" or "cell") data, ``count`` rows each, to ``out``:
    drawn point / cell k gets row ``src[k]`` (2-vectors padded to 3)."""
    for k, v in (data or {}).items():
        if k in reserved:
            raise ValueError(f"{what} data {k!r} is written by write_network itself")
        v = np.asarray(v)
        if len(v) != count:
            raise ValueError(f"{what} data {k!r} has {len(v)} rows; expected {count}")
        out[k] = _pad3(v)[src]


def _gmsh_groups(fmt, cd, count):
    """For Gmsh, every one of the ``count`` cells in one physical group, named "bonds" (cell
    data added to ``cd``); returns the field data (meshio writes it as Gmsh's group names)."""
    if fmt not in ("gmsh", "gmsh22"):
        return {}
    cd["gmsh:physical"] = np.ones(count, np.int32)
    cd["gmsh:geometrical"] = np.ones(count, np.int32)
    return {"bonds": np.array([1, 1])}


def _write_checked(path, mesh, fmt, net, field_data, verify):
    """meshio.write ``mesh`` to ``path`` (a .vtu gets ``field_data`` and L too); with ``verify``
    read it back (:func:`_lost`). A format that cannot hold ``net`` is an InputError, its file
    removed; what meshio printed becomes one UserWarning (for write_network's caller)."""
    import meshio

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    before = _stat(path)
    said = _io.StringIO()
    try:
        with contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):
            meshio.write(path, mesh, file_format=fmt)
        if fmt == "vtu":
            _vtu_field_data(path, {**(field_data or {}), "L": net.period})
        problem = _lost(path, _READ_FORMAT.get(fmt, fmt), net) if verify else None
    except Exception as e:  # meshio's WriteError, or a writer that cannot take line cells
        text = " ".join(str(e).split())
        if isinstance(e, meshio.WriteError) and text.startswith("Unknown format"):
            raise InputError(f"{path}: file_format {fmt!r} is not a format meshio writes: {text}") from None
        problem = f"meshio could not write it ({type(e).__name__}: {text[:300]})"
    said = " ".join(said.getvalue().split())
    if problem:
        if _stat(path) != before and os.path.isfile(path):
            os.unlink(path)                  # no broken file left behind
        raise InputError(f"{path}: the format {fmt!r} cannot hold this network: {problem}"
                         + (f" (meshio said: {said[:300]})" if said else "")
                         + "; write .vtu, .vtk, .xdmf or .msh instead") from None
    if said:
        warnings.warn(f"{path}: meshio said: {said}", UserWarning, stacklevel=3)


# what reads the formats write_network writes
_READ_FORMAT = {"gmsh22": "gmsh", "vtk42": "vtk", "vtk51": "vtk"}


def _stat(path):
    """(mtime, size, inode) of ``path``, None when there is no such file: tells whether we wrote it."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_mtime_ns, st.st_size, st.st_ino)


def _lost(path, fmt, net):
    """What of the network ``net`` (as :func:`_network_to_write` gives it) the file written
    does not give back (None: everything)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            back = network_from_mesh(_read_mesh(path, fmt), net.period, name=path, isolated="keep")
    except InputError as e:
        return f"read back, {str(e)[len(path) + 2:] if str(e).startswith(path) else e}"
    if back.n != net.n or not np.array_equal(back.positions, net.positions):
        return f"the particles do not come back ({back.n} points for {net.n} particles)"
    if not (np.array_equal(back.i, net.i) and np.array_equal(back.j, net.j) and np.array_equal(back.shift, net.shift)):
        return f"the bonds do not come back ({len(back)} for {len(net)})"
    if not np.array_equal(back.d0, net.d0):
        return "the rest lengths d0 do not come back (the format keeps no cell data 'd0')"
    for rows, got, what in ((net.bottom, back.bottom, "bottom"), (net.top, back.top, "top")):
        if rows is not None and not np.array_equal(np.sort(np.asarray(rows, np.int64)), np.sort(got)):
            return f"the {what} row does not come back (no point data 'boundary')"
    return None


def _vtu_field_data(path, values):
    """Add a <FieldData> block to a VTU meshio wrote (its writer writes none)."""
    tree = ET.parse(path)
    grid = tree.getroot().find("UnstructuredGrid")
    old = grid.find("FieldData")
    if old is not None:
        grid.remove(old)
    fdel = ET.Element("FieldData")
    for k, v in values.items():
        a = np.atleast_1d(np.asarray(v))
        if a.dtype.kind not in "iuf" or a.ndim != 1:
            continue
        kind = "Int64" if a.dtype.kind in "iu" else "Float64"
        da = ET.SubElement(fdel, "DataArray", type=kind, Name=str(k), NumberOfTuples=str(len(a)),
                           format="ascii")
        da.text = " ".join(str(int(t)) if kind == "Int64" else repr(float(t)) for t in a)
    grid.insert(0, fdel)
    tree.write(path, encoding="utf-8", xml_declaration=True)


# -- a run's time series ---------------------------------------------------------------------------

def _series_states(run_dir):
    """(collection file, {state: source}) of a run's series: a VTU path per state for
    network.pvd, the XDMF <Grid> element per state for network.xdmf."""
    from .series import PVD_NAME, find_series

    path = find_series(run_dir)
    base = os.path.dirname(path)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise InputError(f"{path}: not a readable collection file ({e})") from None
    states = {}
    if os.path.basename(path) == PVD_NAME:
        for ds in root.iter("DataSet"):
            states[int(round(float(ds.get("timestep"))))] = os.path.join(base, ds.get("file"))
    else:
        for grid in root.iter("Grid"):
            t = grid.find("Time")
            if grid.get("GridType") == "Uniform" and t is not None:
                states[int(round(float(t.get("Value"))))] = grid
    return path, states


def pick_state(spec, states, where):
    """The state ``spec`` names ('last', 'first' or a state index) among the written ``states``."""
    from .series import _ranges

    written = sorted(states)
    if not written:
        raise InputError(f"{where}: the series has no states")
    s = str(spec).strip().lower()
    if s == "last":
        return written[-1]
    if s == "first":
        return written[0]
    try:
        k = int(s)
    except ValueError:
        raise InputError(f"state {spec!r}: expected 'last', 'first' or a state index; {where} has states "
                         f"{_ranges(written)}") from None
    if k not in states:
        raise InputError(f"{where}: state {k} is not in the series (it has states {_ranges(written)})")
    return k


def _xdmf_mesh(xdmf_path, grid):
    """One state of ncdtruss's own XDMF series (io/series.py) as a meshio.Mesh: read here
    with h5py because meshio's XDMF reader takes neither its per-state meshes nor its
    grid-centred attributes."""
    import h5py
    import meshio

    base = os.path.dirname(xdmf_path)
    handles = {}

    def item(el):
        if el.get("Format", "XML") == "HDF":
            fname, _, dset = el.text.strip().rpartition(":")
            full = os.path.join(base, fname)
            if full not in handles:
                if not os.path.exists(full):
                    raise InputError(f"{xdmf_path}: its heavy data file {full} is missing")
                handles[full] = h5py.File(full, "r")
            return np.asarray(handles[full][dset])
        kind = float if el.get("NumberType", "Float") == "Float" else int
        return np.array([kind(t) for t in el.text.split()])

    try:
        points = cells = None
        pd, cd, fd = {}, {}, {}
        for child in grid:
            if child.tag == "Geometry":
                points = item(child.find("DataItem"))
            elif child.tag == "Topology":
                cells = item(child.find("DataItem"))
            elif child.tag == "Attribute":
                v = item(child.find("DataItem"))
                center = child.get("Center")
                if center == "Node":
                    pd[child.get("Name")] = v
                elif center == "Cell":
                    cd[child.get("Name")] = [v]
                else:
                    fd[child.get("Name")] = v
    finally:
        for h in handles.values():
            h.close()
    if points is None or cells is None:
        raise InputError(f"{xdmf_path}: grid {grid.get('Name')} has no Geometry or Topology")
    return meshio.Mesh(points, [("line", np.asarray(cells, np.int64).reshape(-1, 2))], point_data=pd,
                       cell_data=cd, field_data=fd)


def _pvtu_mesh(path):
    """A state written in pieces under MPI (``vtu/network_SSSSSS.pvtu``) as one meshio.Mesh
    in the serial layout (:func:`ncdtruss.io.series.pvtu_arrays`; meshio reads no .pvtu)."""
    import meshio

    from .series import pvtu_arrays

    points, cells, pd, cd, fd = pvtu_arrays(path)
    return meshio.Mesh(points, [("line", cells)], point_data=pd, cell_data={k: [v] for k, v in cd.items()},
                       field_data=fd)


def read_state(run_dir, state="last", *, row_tol=None) -> Network:
    """State ``state`` ('last', 'first' or a state index) of the time series a run wrote
    (``network.pvd`` and its ``vtu/network_SSSSSS.vtu``, else ``network.xdmf`` + ``network.h5``),
    as a :class:`Network` (isolated particles kept)."""
    path, states = _series_states(run_dir)
    k = pick_state(state, states, path)
    src = states[k]
    if isinstance(src, str):
        if not os.path.isfile(src):
            raise InputError(f"{path}: state {k} is listed but its file {src} is missing")
        if src.endswith(".pvtu"):
            return network_from_mesh(_pvtu_mesh(src), name=src, row_tol=row_tol, isolated="keep")
        return read_network(src, row_tol=row_tol, isolated="keep")
    return network_from_mesh(_xdmf_mesh(path, src), name=f"{path} (state {k})", row_tol=row_tol,
                             isolated="keep")


def export_state(run_dir, state, out_path, file_format=None) -> str:
    """Write state ``state`` of a run's time series to ``out_path`` in the format of its
    extension (or ``file_format``), every point and cell field kept (field data in .vtu
    only). A series written without the ``boundary`` field is exported without it. Returns
    the path written."""
    out_path = os.fspath(out_path)
    _write_format(out_path, file_format)          # an unknown extension fails before any reading
    net = read_state(run_dir, state)
    rows = net.rows == "boundary"
    return write_network(out_path, net.positions, net.period, net.i, net.j, net.shift, net.d0,
                         net.point_data, net.cell_data, net.field_data,
                         bottom=net.bottom if rows else None, top=net.top if rows else None,
                         file_format=file_format)
