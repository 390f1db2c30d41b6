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
its VTU files through meshio; a run that wrote only ``network.xdmf`` is read here with
h5py, since meshio's XDMF reader takes neither per-state meshes nor grid-centred
attributes) and :func:`export_state` writes it in another format (``ncdtruss export``).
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

from ..bonds import Bonds, pair_keys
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
    bad = ~(np.isfinite(f) & (f == np.round(f)))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise _err(name, f"{label} {what!r} of {label.split()[0]} {k} is {f[k]!r}; expected an integer")
    return f.astype(np.int64)


def _column(a):
    """A one-component field as a 1-D array (VTU scalars may read as (k, 1))."""
    return a[:, 0] if a.ndim == 2 and a.shape[1] == 1 else a


def _describe(counts):
    return ", ".join(f"{n} {t}" for t, n in counts.items())


def network_from_mesh(mesh, period=None, *, name="mesh", row_tol=None, isolated=None) -> Network:
    """The network of a ``meshio.Mesh`` already in memory (``name`` is used in messages);
    see :func:`read_network`."""
    pts = np.asarray(mesh.points, dtype=float)
    if pts.size == 0:
        raise _err(name, "no points; a network is points (the particles) joined by line cells (the bonds)")
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise _err(name, f"points of shape {pts.shape}; expected 2D points (n, 2) or (n, 3) with z = 0")
    npt = len(pts)
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise _err(name, f"point {k} has a non-finite coordinate {tuple(pts[k].tolist())}; every coordinate "
                         "must be a finite number")
    scale = max(1.0, float(np.abs(pts).max())) if npt else 1.0
    if pts.shape[1] == 3:
        zbad = np.abs(pts[:, 2]) > 1e-12 * scale
        if zbad.any():
            k = int(np.flatnonzero(zbad)[0])
            raise _err(name, f"point {k} has z = {pts[k, 2]:.6g}; a network is 2D: every point needs z = 0 "
                             f"({int(zbad.sum())} point(s) have z != 0)")
    x = np.ascontiguousarray(pts[:, :2])

    # -- the line cells ---------------------------------------------------------------------
    ends, ids, mids, line_blocks, ignored = [], [], [], [], {}
    offset = 0
    for bk, block in enumerate(mesh.cells):
        data = np.asarray(block.data)
        nc = len(data)
        if block.type in ("line", "line3") and nc:
            ends.append(data[:, :2].astype(np.int64))
            ids.append(offset + np.arange(nc))
            line_blocks.append(bk)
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
                      UserWarning, stacklevel=3)
    c = np.concatenate(ends)
    cid = np.concatenate(ids)
    mid = np.concatenate(mids) if mids else np.zeros(0, np.int64)
    out = ((c < 0) | (c >= npt)).any(axis=1)
    if out.any():
        k = int(np.flatnonzero(out)[0])
        raise _err(name, f"cell {cid[k]} joins points {c[k, 0]} and {c[k, 1]}, but the file has points "
                         f"0..{npt - 1} only (a bond to a missing point)")
    if ((mid < 0) | (mid >= npt)).any():
        raise _err(name, f"a line3 cell has a middle node outside the points 0..{npt - 1}")
    cdat = {}
    for key, arrays in mesh.cell_data.items():
        if all(bk < len(arrays) for bk in line_blocks):
            cdat[key] = _column(np.concatenate([np.asarray(arrays[bk]) for bk in line_blocks]))
    pdat = {k: _column(np.asarray(v)) for k, v in mesh.point_data.items()}
    for k, v in pdat.items():
        if len(v) != npt:
            raise _err(name, f"point data {k!r} has {len(v)} values for {npt} points")

    # -- particles, ghosts -------------------------------------------------------------------
    if "ghost" in pdat:
        ghost = _int_array(pdat["ghost"], name, "point data", "ghost")
        badg = np.abs(ghost) > 1
        if badg.any():
            k = int(np.flatnonzero(badg)[0])
            raise _err(name, f"point {k} has ghost = {ghost[k]}; allowed: 0 (a particle), -1 or 1 (its image "
                             "one period to the left or right)")
    else:
        ghost = np.zeros(npt, np.int64)
    keep = ghost == 0
    if len(mid):
        used = np.zeros(npt, bool)
        used[c.ravel()] = True
        only_mid = np.zeros(npt, bool)
        only_mid[mid] = True
        keep &= ~(only_mid & ~used)
    kept = np.flatnonzero(keep)
    n = len(kept)
    newidx = np.full(npt, -1, np.int64)
    newidx[kept] = np.arange(n)
    X = x[kept]

    L, how = _period(name, period, mesh, cdat)

    owner = np.full(npt, -1, np.int64)           # the particle (file index) each point is
    owner[kept] = kept
    gp = np.flatnonzero(ghost != 0)
    if len(gp):
        image = x[gp].copy()
        image[:, 0] -= ghost[gp] * L
        tol = 1e-9 * max(L, scale)
        if "particle_id" in pdat:
            pid = _int_array(pdat["particle_id"], name, "point data", "particle_id")[gp]
            ok = (pid >= 0) & (pid < npt)
            ok[ok] = keep[pid[ok]]
            if not ok.all():
                k = int(np.flatnonzero(~ok)[0])
                raise _err(name, f"point {gp[k]} is a ghost (ghost = {ghost[gp[k]]}) of particle_id {pid[k]}, "
                                 "which is not a particle point; particle_id must name a point with ghost = 0")
            far = np.hypot(*(x[pid] - image).T) > tol
            if far.any():
                k = int(np.flatnonzero(far)[0])
                raise _err(name, f"point {gp[k]} is a ghost (ghost = {ghost[gp[k]]}) of point {pid[k]} but does "
                                 f"not sit at its image x + ghost*L (L = {L:.10g} from {how}); check the period")
            owner[gp] = pid
        else:
            from scipy.spatial import cKDTree

            if n == 0:
                raise _err(name, "every point is a ghost (point data 'ghost' != 0); a network needs particles")
            dist, near = cKDTree(X).query(image)
            far = dist > tol
            if far.any():
                k = int(np.flatnonzero(far)[0])
                raise _err(name, f"point {gp[k]} is a ghost (ghost = {ghost[gp[k]]}) but no particle sits at its "
                                 f"image (x - ghost*L, y) with L = {L:.10g} from {how}; check the period")
            owner[gp] = kept[near]

    a, b = c[:, 0], c[:, 1]
    pa, pb = owner[a], owner[b]
    if (pa < 0).any() or (pb < 0).any():
        k = int(np.flatnonzero((pa < 0) | (pb < 0))[0])
        raise _err(name, f"cell {cid[k]} ends at a point that is only a line3 middle node")
    same = pa == pb
    if same.any():
        k = int(np.flatnonzero(same)[0])
        what = "itself" if a[k] == b[k] else f"point {b[k]}, an image of the same particle {pa[k]}"
        raise _err(name, f"cell {cid[k]} joins point {a[k]} to {what}; a bond joins two different particles")
    na, nb = newidx[pa], newidx[pb]
    flip = na > nb
    lo = np.where(flip, nb, na)
    hi = np.where(flip, na, nb)
    ka, kb = ghost[a], ghost[b]
    has_ghost = (ka != 0) | (kb != 0)
    geo = np.where(flip, ka - kb, kb - ka)       # shift of hi relative to lo from the ghost ends
    sname = "bond_shift" if "bond_shift" in cdat else ("shift" if "shift" in cdat else None)
    if sname is not None:
        given = _int_array(cdat[sname], name, "cell data", sname)
        clash = has_ghost & (given != geo)
        if clash.any():
            k = int(np.flatnonzero(clash)[0])
            raise _err(name, f"cell {cid[k]}: cell data {sname!r} = {given[k]} but its ghost end puts the bond "
                             f"({lo[k]}, {hi[k]}) at shift {geo[k]}; the two must agree")
        shift = np.where(has_ghost, geo, given)
    else:
        shift = np.where(has_ghost, geo, -np.rint((X[hi, 0] - X[lo, 0]) / L).astype(np.int64))
    bads = np.abs(shift) > 1
    if bads.any():
        k = int(np.flatnonzero(bads)[0])
        raise _err(name, f"cell {cid[k]}: bond ({lo[k]}, {hi[k]}) would have shift {shift[k]}; allowed: -1, 0, 1 "
                         f"(particles must lie within one period L = {L:.10g} in x)")
    if "bond_i" in cdat and "bond_j" in cdat:
        bi = _int_array(cdat["bond_i"], name, "cell data", "bond_i")
        bj = _int_array(cdat["bond_j"], name, "cell data", "bond_j")
        wrong = (bi != lo) | (bj != hi)
        if wrong.any():
            k = int(np.flatnonzero(wrong)[0])
            raise _err(name, f"cell {cid[k]}: cell data bond_i, bond_j = ({bi[k]}, {bj[k]}) but the cell joins "
                             f"particles {lo[k]} and {hi[k]}; the two must agree")
    r = X[hi] - X[lo]
    r[:, 0] += shift * L
    d = np.hypot(r[:, 0], r[:, 1])
    zero = d == 0
    if zero.any():
        k = int(np.flatnonzero(zero)[0])
        raise _err(name, f"cell {cid[k]} joins points {a[k]} and {b[k]}, which sit at the same place (a zero-length "
                         "bond); bonds need a positive length")
    long = d >= L / 2
    if long.any():
        k = int(np.flatnonzero(long)[0])
        raise _err(name, f"cell {cid[k]}: bond ({lo[k]}, {hi[k]}, shift {shift[k]}) is {d[k]:.6g} long, not below "
                         f"L/2 = {L / 2:.6g} (L = {L:.10g} from {how}); every bond must be shorter than half the "
                         "period (its nearest image): check the period or the mesh")

    # -- one bond per (i, j, shift): a seam bond may be drawn once from each end --------------
    keys = pair_keys(lo, hi, shift, max(n, 1))
    pend = np.where(ka == 0, na, nb)             # the particle end of a ghost segment
    side = np.where(~has_ghost, 0, np.where((ka != 0) & (kb != 0), 3, np.where(pend == lo, 1, 2)))
    order = np.lexsort((cid, side, keys))
    ks, ss = keys[order], side[order]
    dup = np.flatnonzero((ks[1:] == ks[:-1]) & ~((ss[:-1] == 1) & (ss[1:] == 2)))
    if dup.size:
        p, q = order[dup[0]], order[dup[0] + 1]
        first, second = sorted((int(cid[p]), int(cid[q])))
        raise _err(name, f"cells {first} and {second} are the same bond (i, j, shift) = ({lo[p]}, {hi[p]}, "
                         f"{shift[p]}) (duplicate bonds); each bond once (a seam bond may be drawn as one segment "
                         "from each end, to ghost points)")
    _, first_cell = np.unique(keys, return_index=True)
    first_cell = np.sort(first_cell)             # bonds in the order of their first cell
    bi_, bj_, bs_ = lo[first_cell], hi[first_cell], shift[first_cell]

    own = "ghost" in pdat and "bond_i" in cdat and "bond_j" in cdat
    mode = isolated if isolated is not None else ("keep" if own else "error")
    if mode not in ("keep", "error"):
        raise InputError(f"isolated = {isolated!r}: choose 'keep' or 'error'")
    inbond = np.zeros(n, bool)
    inbond[bi_] = True
    inbond[bj_] = True
    if mode == "error" and not inbond.all():
        k = int(kept[np.flatnonzero(~inbond)[0]])
        raise _err(name, f"point {k} is in no bond (no line cell uses it; {int((~inbond).sum())} such point(s)); "
                         "every point must be a particle with a bond: remove it, or read with isolated='keep'")

    if "d0" in cdat:
        d0 = np.asarray(cdat["d0"], float)[first_cell]
        if d0.ndim != 1:
            raise _err(name, f"cell data 'd0' has shape {cdat['d0'].shape}; expected one rest length per cell")
        badd = ~(np.isfinite(d0) & (d0 > 0))
        if badd.any():
            k = int(first_cell[np.flatnonzero(badd)[0]])
            raise _err(name, f"cell {cid[k]} has d0 = {d0[np.flatnonzero(badd)[0]]!r}; a rest length must be a "
                             "positive number")
    else:
        d0 = d[first_cell].copy()

    bottom, top, rows = _rows(name, pdat, kept, X, row_tol)

    pd = {k: v[kept] for k, v in pdat.items() if k not in _POINT_STRUCTURE}
    cd = {k: v[first_cell] for k, v in cdat.items() if k not in _CELL_STRUCTURE}
    fd = {}
    for k, v in mesh.field_data.items():
        v = np.asarray(v)
        if v.size == 1 and v.dtype.kind in "iuf":
            fd[k] = int(v.ravel()[0]) if v.dtype.kind in "iu" else float(v.ravel()[0])
    return Network(X, bi_.astype(np.int64), bj_.astype(np.int64), bs_.astype(np.int64), d0, bottom, top,
                   float(L), pd, cd, fd, rows, kept.astype(np.int64), name)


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
    return idx[np.lexsort((idx, X[idx, 0]))]


def _rows(name, pdat, kept, X, row_tol):
    if "boundary" in pdat:
        flag = _int_array(pdat["boundary"], name, "point data", "boundary")[kept]
        bad = ~np.isin(flag, (0, 1, 2))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise _err(name, f"point {kept[k]} has boundary = {flag[k]}; allowed: 0 (none), 1 (bottom row, "
                             "fixed in y), 2 (top row, loaded)")
        bottom, top = np.flatnonzero(flag == 1), np.flatnonzero(flag == 2)
        for rows, what, v in ((bottom, "bottom", 1), (top, "top", 2)):
            if len(rows) == 0:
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
    L = float(period)
    seam = np.flatnonzero(shift != 0)
    m = len(seam)
    ghost_of = np.concatenate([j[seam], i[seam]])
    ghost_shift = np.concatenate([shift[seam], -shift[seam]])
    points = np.zeros((n + 2 * m, 3))
    points[:n, :2] = x
    points[n:, :2] = x[ghost_of]
    points[n:, 0] += ghost_shift * L
    cells = np.empty((b + m, 2), np.int64)
    cells[:b, 0], cells[:b, 1] = i, j
    cells[seam, 1] = n + np.arange(m)                 # I -> image of J
    cells[b:, 0] = j[seam]
    cells[b:, 1] = n + m + np.arange(m)               # J -> image of I
    point_src = np.concatenate([np.arange(n), ghost_of])
    cell_src = np.concatenate([np.arange(b), seam])

    pd = {"ghost": np.concatenate([np.zeros(n, np.int32), ghost_shift.astype(np.int32)]),
          "particle_id": point_src.astype(np.int32)}
    if bottom is not None or top is not None:
        flag = np.zeros(n, np.int32)
        flag[np.asarray(bottom if bottom is not None else [], np.int64)] = 1
        flag[np.asarray(top if top is not None else [], np.int64)] = 2
        pd["boundary"] = flag[point_src]
    cd = {"bond_i": i[cell_src].astype(np.int32), "bond_j": j[cell_src].astype(np.int32),
          "bond_shift": shift[cell_src].astype(np.int32), "d0": d0[cell_src], "period": np.full(b + m, L)}
    for data, count, src, out, reserved, what in ((point_data, n, point_src, pd, _WRITTEN_POINT, "point"),
                                                  (cell_data, b, cell_src, cd, _WRITTEN_CELL, "cell")):
        for k, v in (data or {}).items():
            if k in reserved:
                raise ValueError(f"{what} data {k!r} is written by write_network itself")
            v = np.asarray(v)
            if len(v) != count:
                raise ValueError(f"{what} data {k!r} has {len(v)} rows; expected {count}")
            out[k] = _pad3(v)[src]
    fd = {}
    if fmt in ("gmsh", "gmsh22"):
        # every bond in one physical group, named "bonds"; meshio takes field data as Gmsh's names
        cd["gmsh:physical"] = np.ones(b + m, np.int32)
        cd["gmsh:geometrical"] = np.ones(b + m, np.int32)
        fd = {"bonds": np.array([1, 1])}
    mesh = meshio.Mesh(points, [("line", cells)], point_data=pd, cell_data={k: [v] for k, v in cd.items()},
                       field_data=fd)
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    before = _stat(path)
    said = _io.StringIO()
    try:
        with contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):
            meshio.write(path, mesh, file_format=fmt)
        if fmt == "vtu":
            _vtu_field_data(path, {**(field_data or {}), "L": L})
        problem = _lost(path, _READ_FORMAT.get(fmt, fmt), x, L, i, j, shift, d0, bottom, top) if verify else None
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
        warnings.warn(f"{path}: meshio said: {said}", UserWarning, stacklevel=2)
    return path


# what reads the formats write_network writes
_READ_FORMAT = {"gmsh22": "gmsh", "vtk42": "vtk", "vtk51": "vtk"}


def _stat(path):
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_mtime_ns, st.st_size, st.st_ino)


def _lost(path, fmt, x, L, i, j, shift, d0, bottom, top):
    """What of the network a written file does not give back (None: everything)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            back = network_from_mesh(_read_mesh(path, fmt), L, name=path, isolated="keep")
    except InputError as e:
        return f"read back, {str(e)[len(path) + 2:] if str(e).startswith(path) else e}"
    if back.n != len(x) or not np.array_equal(back.positions, x):
        return f"the particles do not come back ({back.n} points for {len(x)} particles)"
    if not (np.array_equal(back.i, i) and np.array_equal(back.j, j) and np.array_equal(back.shift, shift)):
        return f"the bonds do not come back ({len(back)} for {len(i)})"
    if not np.array_equal(back.d0, d0):
        return "the rest lengths d0 do not come back (the format keeps no cell data 'd0')"
    for rows, got, what in ((bottom, back.bottom, "bottom"), (top, back.top, "top")):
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
