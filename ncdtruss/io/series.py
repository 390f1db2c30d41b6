"""Time series of the bond network for ParaView: VTU + PVD and XDMF + HDF5 (issues 4, 13).

Each written equilibrium state is one unstructured grid: the particles are its points
and the bonds its line cells (VTK_LINE, two nodes each). The bond set changes at every
update, so every state carries its own points and cells:

* **VTU/PVD** — ``vtu/network_SSSSSS.vtu`` per state, listed with their time in
  ``network.pvd``. Each is a zlib-compressed VTU with its arrays in the appended raw
  section, as VTK's own writer makes it (:mod:`ncdtruss.io.vtkxml`), the field data inline;
* **XDMF** — ``network.xdmf``, a ``Collection``/``Temporal`` grid whose every member has
  its own ``Geometry`` and ``Topology`` (``Polyline``, ``NodesPerElement="2"``), heavy
  data in ``network.h5`` (one group per state). meshio's XDMF ``TimeSeriesWriter``
  shares one mesh over all steps, so the collection is written here.

``network.pvd`` and ``network.xdmf`` grow by one entry per state: the entry and the
closing tags are written over the old closing tags (:class:`Collection`), so a state
costs the same whatever the number of states before it, and after every state the file
is whole (an interrupted run leaves a series that opens).

Under MPI (``mpiexec -n P ncdtruss run``) each rank writes its **piece** of the VTU
state, ParaView's parallel convention: ``vtu/network_SSSSSS_pK.vtu`` (rank K) and
``vtu/network_SSSSSS.pvtu`` (rank 0, written once every piece is complete), which lists
the pieces and declares their arrays; ``network.pvd`` lists the ``.pvtu``. Piece K holds
the particles rank K owns (a run on strips: its strip's rows, :mod:`ncdtruss.strips`; a
replicated run: the index range of :func:`piece_range`; particles are numbered row by
row, so both are horizontal strips) and the bonds whose first particle I is among them,
with the points they reach: the ghost points of its seam bonds and copies of the other
pieces' particles at the far end of a bond (flagged with VTK's ``vtkGhostType`` = 1, a
duplicate point). Each piece point and cell also carries ``global_point_id`` /
``global_cell_id`` (VTK's ``GlobalIds``), its index in the serial layout below, so
:func:`read_pvtu` puts the pieces back together as the serial run's grid. The XDMF of a
replicated run is written by rank 0 alone, whole; on strips no rank holds the whole
state, and each rank writes its piece to its own HDF5 file, listed by rank 0 as a spatial
collection per state (:class:`XdmfSeries`).

The "time" of both collections is the state index (monotone); the load goes back on
unloading, so it is a field-data value of each state together with σ22, ε11, ε22, L.

The periodic seam
-----------------
A bond (I, J, s) with s ≠ 0 joins I to the image of J at x_J + s L. Drawn between the
particles themselves it would span the specimen; instead it is drawn as **two image
segments**: I → (x_J + s L) and J → (x_I − s L). The two far ends are *ghost points*,
copies of the particles' periodic images, appended after the n particles. Each segment
has the bond's true length and direction and carries the bond's cell data. Layout of a
state with b bonds, m of them across the seam:

* points ``0 … n−1`` are the particles (point index = particle index); points
  ``n … n+m−1`` the images of J of the seam bonds, ``n+m … n+2m−1`` the images of I;
* cells ``0 … b−1`` are the bonds in the state's bond order (for a seam bond, its
  segment from I); cells ``b … b+m−1`` the segments from J of the seam bonds.

Always written (structure, not optional): point field ``ghost`` (0 for a particle, k =
±1 for an image at x + k L) and cell fields ``bond_i``, ``bond_j``, ``bond_shift`` (the
bond (I, J, s), as in ``events.csv``). Optional fields (``output.fields``, all by
default): points ``displacement`` (x − x0, ax), ``particle_id``, ``boundary`` (0 none, 1
bottom row, 2 top row), ``net_force`` (force of the bonds on the particle, c0); cells
``axial_force`` (c0, tension positive), ``strain``, ``d0`` (ax), ``born``, ``attached``
(1 if attached since the previous written state). Field data: ``state``, ``load``,
``sigma22``, ``sigma22_norm``, ``eps11``, ``eps22``, ``L``, ``H``.
"""
from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from ..bonds import pair_keys
from ..config import SERIES_FIELDS, SERIES_FORMATS
from ..element import axial_force, geometry
from ..errors import InputError
from .files import atomic_write_bytes, atomic_write_chunks, remove_stale_temporaries
from .vtkxml import pvtu_text, write_vtu

POINT_FIELDS = ("displacement", "particle_id", "boundary", "net_force")
CELL_FIELDS = ("axial_force", "strain", "d0", "born", "attached")
STRUCTURE_POINT_FIELDS = ("ghost",)
STRUCTURE_CELL_FIELDS = ("bond_i", "bond_j", "bond_shift")
FIELD_DATA = ("state", "load", "sigma22", "sigma22_norm", "eps11", "eps22", "L", "H")

PVD_NAME = "network.pvd"
VTU_DIR = "vtu"
XDMF_NAME = "network.xdmf"
H5_NAME = "network.h5"


@dataclass
class Frame:
    """One state's drawing: points (p, 3), line cells (c, 2), and their data.

    A piece of the drawing (a rank's part under MPI, :func:`network_frame` with ``part``)
    also has ``point_ids`` and ``cell_ids``, the index of each of its points and cells in
    the whole drawing, and ``owned``, False for a point that copies a particle another
    piece holds (the far end of a bond to it); they are None for the whole drawing."""

    state: int
    time: float
    points: np.ndarray
    cells: np.ndarray
    point_data: dict = field(default_factory=dict)
    cell_data: dict = field(default_factory=dict)
    field_data: dict = field(default_factory=dict)
    point_ids: np.ndarray | None = None
    cell_ids: np.ndarray | None = None
    owned: np.ndarray | None = None


def piece_range(n, rank, size):
    """The particles [lo, hi) of piece ``rank`` of ``size``: contiguous index ranges of
    equal length. Particles are numbered row by row, so a piece is a horizontal strip, as
    the DOF rows of the solve (:class:`~ncdtruss.distributed.Partition`) are; unlike those
    the ranges do not move when particles leave or join the solve (rattlers), so a particle
    stays in the same piece file over the whole series."""
    return rank * n // size, (rank + 1) * n // size


def _layout(n, bonds, part):
    """The points and cells of the drawing (module docstring) a piece holds: (point ids,
    cell ids, cells in the piece's point numbering, owned mask or None). ``part`` = (lo,
    hi): the bonds whose first particle I is in [lo, hi) (a seam bond with both its
    segments), the particles [lo, hi) and every point those cells reach; None: all."""
    b = len(bonds)
    is_seam = bonds.shift != 0
    seam = np.flatnonzero(is_seam)
    m = len(seam)
    if part is None:
        kb, ks = np.arange(b), np.arange(m)
    else:
        lo, hi = part
        kb = np.flatnonzero((bonds.i >= lo) & (bonds.i < hi))
        ks = np.flatnonzero((bonds.i[seam] >= lo) & (bonds.i[seam] < hi))
    far = bonds.j[kb].astype(np.int64)
    crossing = is_seam[kb]
    far[crossing] = n + (np.cumsum(is_seam) - 1)[kb[crossing]]     # I -> image of J
    cells = np.empty((len(kb) + len(ks), 2), np.int64)
    cells[:len(kb), 0] = bonds.i[kb]
    cells[:len(kb), 1] = far
    cells[len(kb):, 0] = bonds.j[seam[ks]]
    cells[len(kb):, 1] = n + m + ks                                  # J -> image of I
    cell_ids = np.concatenate([kb, b + ks])
    if part is None:
        return np.arange(n + 2 * m), cell_ids, cells, None
    point_ids = np.unique(np.concatenate([np.arange(lo, hi), cells.reshape(-1)]))
    owned = ((point_ids >= lo) & (point_ids < hi)) | (point_ids >= n)
    return point_ids, cell_ids, np.searchsorted(point_ids, cells), owned


def network_frame(x, period, bonds, x0, bottom, top, c0=1.0, fields=SERIES_FIELDS, attached_keys=None,
                  row=None, part=None, halo=None) -> Frame:
    """Build the drawing of one state (see the module docstring for the layout).

    x, x0        : (n, 2) current and initial positions (ax)
    period       : L (ax)
    bonds        : the state's :class:`~ncdtruss.bonds.Bonds`
    bottom, top  : index arrays of the boundary rows
    fields       : which optional fields to compute (names from ``config.SERIES_FIELDS``)
    attached_keys: int64 pair keys of the bonds attached since the previous written state
    row          : the run's record of the state (field data); None for none
    part         : (lo, hi): only the piece of the particles [lo, hi) (:func:`_layout`),
                   with its ``point_ids``, ``cell_ids`` and ``owned``; None: everything
    halo         : a strip's :class:`~ncdtruss.strips.Halo`: ``x`` and ``bonds`` are a
                   strip's (the bonds with an owned end), and the net force of a ghost
                   particle (the far end of a seam bond) is its owner's
    """
    n = len(x)
    b = len(bonds)
    want = set(fields)
    seam = np.flatnonzero(bonds.shift != 0)
    ss = bonds.shift[seam]
    ghost_of = np.concatenate([bonds.j[seam], bonds.i[seam]])    # the particle each ghost point images
    ghost_shift = np.concatenate([ss, -ss])
    point_ids, cell_ids, cells, owned = _layout(n, bonds, part)
    image = point_ids >= n
    point_src = point_ids.copy()                                 # the particle of each point
    point_src[image] = ghost_of[point_ids[image] - n]
    shift = np.zeros(len(point_ids), np.int64)
    shift[image] = ghost_shift[point_ids[image] - n]
    points = np.zeros((len(point_ids), 3))
    points[:, :2] = x[point_src]
    points[image, 0] += shift[image] * period
    cell_src = cell_ids.copy()                                   # the bond of each cell
    cell_src[cell_ids >= b] = seam[cell_ids[cell_ids >= b] - b]

    pd = {"ghost": shift.astype(np.int32)}
    cd = {"bond_i": bonds.i[cell_src].astype(np.int32), "bond_j": bonds.j[cell_src].astype(np.int32),
          "bond_shift": bonds.shift[cell_src].astype(np.int32)}
    if "displacement" in want:
        u = np.zeros((len(point_ids), 3))
        u[:, :2] = x[point_src] - x0[point_src]
        pd["displacement"] = u
    if "particle_id" in want:
        pd["particle_id"] = point_src.astype(np.int32)
    if "boundary" in want:
        flag = np.zeros(n, np.int32)
        flag[bottom] = 1
        flag[top] = 2
        pd["boundary"] = flag[point_src]
    _force_fields(want, x, period, bonds, c0, point_src, cell_src, part is None or halo is not None, pd, cd, halo)
    if "d0" in want:
        cd["d0"] = bonds.d0[cell_src]
    if "born" in want:
        cd["born"] = bonds.born[cell_src].astype(np.int32)
    if "attached" in want:
        if attached_keys is None or len(attached_keys) == 0:
            cd["attached"] = np.zeros(len(cell_src), np.int32)
        else:
            keys = pair_keys(bonds.i[cell_src], bonds.j[cell_src], bonds.shift[cell_src], n)
            cd["attached"] = np.isin(keys, attached_keys).astype(np.int32)
    fd = {}
    state = 0
    if row is not None:
        state = int(row["state"])
        fd = {k: (int(row[k]) if k == "state" else float(row[k])) for k in FIELD_DATA}
    if part is None:
        return Frame(state, float(state), points, cells, pd, cd, fd)
    return Frame(state, float(state), points, cells, pd, cd, fd, point_ids, cell_ids, owned)


def _force_fields(want, x, period, bonds, c0, point_src, cell_src, whole, pd, cd, halo=None):
    """net_force (points), axial_force and strain (cells) into ``pd`` / ``cd``, from the
    bonds they need: all of them for the whole drawing (and a strip's piece: its bonds are
    those with an owned end, the ghosts' net forces come from their owners through
    ``halo``); for a piece of a replicated state, those touching one of its points'
    particles (net_force) or those it draws."""
    if not want & {"net_force", "axial_force", "strain"}:
        return
    n = len(x)
    if whole:
        used, at = slice(None), cell_src
    else:
        if "net_force" in want:
            need = np.zeros(n, bool)
            need[point_src] = True
            used = np.flatnonzero(need[bonds.i] | need[bonds.j])
        else:
            used = np.unique(cell_src)
        at = np.searchsorted(used, cell_src)
    i, j, d0 = bonds.i[used], bonds.j[used], bonds.d0[used]
    _, d, nvec = geometry(x, period, i, j, bonds.shift[used])
    f = axial_force(d, d0, c0)
    if "net_force" in want:
        # a bond in tension pulls I towards J (+f n on I) and J towards I
        fn = f[:, None] * nvec
        net = np.zeros((n, 3))
        for k in range(2):
            net[:, k] = np.bincount(i, fn[:, k], n) - np.bincount(j, fn[:, k], n)
        if halo is not None:
            halo.exchange(net)
        pd["net_force"] = net[point_src]
    if "axial_force" in want:
        cd["axial_force"] = f[at]
    if "strain" in want:
        cd["strain"] = ((d - d0) / d0)[at]


# -- collections (network.pvd, network.xdmf) ------------------------------------------------

class Collection:
    """An XML file made of a fixed head, one entry per state and a fixed tail
    (``network.pvd``, ``network.xdmf``).

    :meth:`add` writes the new entry followed by the tail over the old tail, with one
    ``pwrite`` at the tail's offset: what a state costs does not depend on how many states
    the file holds, and the file is whole XML before and after every add (a run that stops
    leaves a collection that opens). :meth:`reset` writes the file anew with the given
    entries (atomically: temporary file and rename), at the start and on a restart."""

    def __init__(self, path, head, tail):
        self.path = path
        self.head, self.tail = head.encode(), tail.encode()
        self.end = None            # byte offset of the tail in the file; None: not written yet

    def reset(self, entries=()):
        body = self.head + b"".join(e.encode() + b"\n" for e in entries)
        atomic_write_bytes(self.path, body + self.tail)
        self.end = len(body)

    def add(self, entry) -> int:
        """Append ``entry`` (one XML element, text); returns the bytes written."""
        if self.end is None:
            self.reset()
        data = entry.encode() + b"\n" + self.tail
        fd = os.open(self.path, os.O_WRONLY)
        try:
            done = 0
            while done < len(data):                # one call but for a short write
                done += os.pwrite(fd, data[done:], self.end + done)
        finally:
            os.close(fd)
        self.end += len(data) - len(self.tail)
        return len(data)


# -- VTU / PVTU / PVD ------------------------------------------------------------------------

PVD_HEAD = '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n<Collection>\n'
PVD_TAIL = "</Collection>\n</VTKFile>\n"
_STATE_FILE = re.compile(r"network_(\d{6})(_p\d+)?\.p?vtu$")
GHOST_TYPE = "vtkGhostType"           # VTK's name; 1 = DUPLICATEPOINT: a point another piece owns
POINT_IDS, CELL_IDS = "global_point_id", "global_cell_id"


def _pvd_entry(time, rel):
    return f'<DataSet timestep="{time!r}" group="" part="0" file="{rel}"/>'


class Ranks:
    """The processes writing a series: ``rank``, ``size``, :meth:`barrier`. ``comm``: the
    run's PETSc (or mpi4py) communicator, or None (one process)."""

    def __init__(self, comm=None):
        mpi = None if comm is None else comm.tompi4py() if hasattr(comm, "tompi4py") else comm
        if mpi is None or mpi.Get_size() == 1:
            self.rank, self.size, self._mpi = 0, 1, None
        else:
            self.rank, self.size, self._mpi = mpi.Get_rank(), mpi.Get_size(), mpi

    def barrier(self):
        if self._mpi is not None:
            self._mpi.Barrier()

    def gather(self, obj) -> list | None:
        """Every rank's ``obj`` on rank 0 (a list in rank order), None on the others."""
        if self._mpi is None:
            return [obj]
        return self._mpi.gather(obj, root=0)


def piece_data(frame: Frame):
    """The point and cell data of a piece as written: the frame's, with the global ids
    and VTK's ghost flag (module docstring)."""
    pd = {**frame.point_data, POINT_IDS: frame.point_ids, GHOST_TYPE: (~frame.owned).astype(np.uint8)}
    cd = {**frame.cell_data, CELL_IDS: frame.cell_ids}
    return pd, cd


class VtuSeries:
    """``network.pvd`` listing a ``.vtu`` per state (one process) or a ``.pvtu`` per state
    and its pieces, one ``.vtu`` per rank (under MPI); see the module docstring."""

    def __init__(self, outdir, ranks=None):
        self.outdir = outdir
        self.ranks = ranks or Ranks()
        self.pvd = Collection(os.path.join(outdir, PVD_NAME), PVD_HEAD, PVD_TAIL)

    def resume(self, first_state):
        """Continue a series (a restarted run): keep the entries before ``first_state`` and
        remove the files of the later states (rank 0)."""
        if self.ranks.rank != 0:
            return
        kept = []
        if os.path.exists(self.pvd.path):
            for ds in ET.parse(self.pvd.path).getroot().iter("DataSet"):
                if float(ds.get("timestep")) < first_state:
                    kept.append(_pvd_entry(float(ds.get("timestep")), ds.get("file")))
        self.pvd.reset(kept)
        for old in series_files(self.outdir):
            if int(_STATE_FILE.match(os.path.basename(old)).group(1)) >= first_state:
                os.unlink(old)

    def add(self, frame: Frame):
        """Write one state: ``frame`` is the whole drawing (one process) or this rank's
        piece of it (under MPI: :func:`network_frame` with ``part``)."""
        stem = f"{VTU_DIR}/network_{frame.state:06d}"
        if self.ranks.size == 1:
            write_vtu(os.path.join(self.outdir, stem + ".vtu"), frame.points, frame.cells, frame.point_data,
                      frame.cell_data, frame.field_data)
            self.pvd.add(_pvd_entry(frame.time, stem + ".vtu"))
            return
        pd, cd = piece_data(frame)
        ids = (POINT_IDS, CELL_IDS)
        write_vtu(os.path.join(self.outdir, f"{stem}_p{self.ranks.rank}.vtu"), frame.points, frame.cells, pd, cd,
                  frame.field_data, ids)
        self.ranks.barrier()                 # every piece is complete before the .pvtu lists it
        if self.ranks.rank == 0:
            sources = [f"{os.path.basename(stem)}_p{k}.vtu" for k in range(self.ranks.size)]
            atomic_write_chunks(os.path.join(self.outdir, stem + ".pvtu"), [pvtu_text(pd, cd, sources, ids).encode()],
                                tidy=False)
            self.pvd.add(_pvd_entry(frame.time, stem + ".pvtu"))


def series_files(outdir) -> list:
    """The state files of a series in ``outdir``: ``vtu/network_SSSSSS.vtu``, ``.pvtu`` and
    the pieces ``vtu/network_SSSSSS_pK.vtu``."""
    d = os.path.join(outdir, VTU_DIR)
    if not os.path.isdir(d):
        return []
    return [os.path.join(d, f) for f in sorted(os.listdir(d)) if _STATE_FILE.match(f)]


# -- XDMF / HDF5 ------------------------------------------------------------------------------

def _xdmf_type(a):
    if a.dtype.kind == "f":
        return f'NumberType="Float" Precision="{a.dtype.itemsize}"'
    if a.dtype.itemsize == 1:
        return 'NumberType="UChar" Precision="1"' if a.dtype.kind == "u" else 'NumberType="Char" Precision="1"'
    kind = "UInt" if a.dtype.kind == "u" else "Int"
    return f'NumberType="{kind}" Precision="{a.dtype.itemsize}"'


XDMF_HEAD = ('<?xml version="1.0"?>\n<Xdmf Version="3.0">\n<Domain>\n'
             '<Grid Name="network" GridType="Collection" CollectionType="Temporal">\n')
XDMF_TAIL = "</Grid>\n</Domain>\n</Xdmf>\n"


def piece_h5(rank) -> str:
    """The HDF5 file of piece ``rank`` of a series written on strips."""
    return f"network_p{rank}.h5"


_PIECE_H5 = re.compile(r"network_p\d+\.h5$")


class XdmfSeries:
    """``network.xdmf`` (temporal collection; each state its own Geometry and Topology)
    with the arrays in ``network.h5`` under ``/state_SSSSSS/``.

    Under MPI, a replicated state (``ranks`` None) is written by rank 0 alone, whole: the
    XDMF of such a run is the serial run's. h5py here is built without MPI
    (``h5py.get_config().mpi`` is False, as for Debian's python3-h5py), so the ranks
    cannot write one HDF5 file together. On strips (``ranks`` given) no rank holds the
    whole state, so each writes its piece (the VTU piece's points, cells and arrays, with
    the global ids and the ghost flag) to its own ``network_pK.h5``, and rank 0 lists the
    pieces of every state as a spatial collection (``GridType="Collection"
    CollectionType="Spatial"``), one ``Uniform`` grid per piece, inside the temporal one."""

    def __init__(self, outdir, ranks=None):
        self.outdir = outdir
        self.ranks = ranks
        self.xdmf = Collection(os.path.join(outdir, XDMF_NAME), XDMF_HEAD, XDMF_TAIL)
        self.h5name = H5_NAME if ranks is None else piece_h5(ranks.rank)
        self.h5 = os.path.join(outdir, self.h5name)
        self.fresh = True          # the first add truncates the HDF5 file

    def resume(self, first_state):
        """Continue a series (a restarted run): keep the states before ``first_state``
        (each rank its HDF5 file, rank 0 the XDMF text)."""
        import h5py

        if os.path.exists(self.h5):
            with h5py.File(self.h5, "a") as h:
                for name in [g for g in h if g.startswith("state_") and int(g[6:]) >= first_state]:
                    del h[name]
            self.fresh = False
        if (self.ranks is not None and self.ranks.rank != 0) or not os.path.exists(self.xdmf.path):
            return
        grids = []
        series = ET.parse(self.xdmf.path).getroot().find("Domain/Grid")
        for grid in series.findall("Grid"):
            t = grid.find("Time")
            if t is not None and float(t.get("Value")) < first_state:
                grids.append(ET.tostring(grid, encoding="unicode").strip())
        self.xdmf.reset(grids)

    def add(self, frame: Frame):
        import h5py

        group = f"state_{frame.state:06d}"
        pd, cd = (frame.point_data, frame.cell_data) if self.ranks is None else piece_data(frame)
        # opened and closed per state: the file is complete and unlocked between states
        with h5py.File(self.h5, "w" if self.fresh else "a") as h:
            self.fresh = False
            if group in h:
                del h[group]
            g = h.create_group(group)
            g["geometry"] = frame.points
            g["topology"] = frame.cells
            for k, v in {**pd, **cd}.items():
                g[k] = v
        if self.ranks is None:
            self.xdmf.add(xdmf_grid(frame, group))
            return
        texts = self.ranks.gather(xdmf_grid(frame, group, self.h5name, pd, cd,
                                            name=f"{group}_p{self.ranks.rank}"))
        if self.ranks.rank == 0:
            self.xdmf.add(f'<Grid Name="{group}" GridType="Collection" CollectionType="Spatial">\n'
                          f'<Time Value="{frame.time!r}"/>\n' + "\n".join(texts) + "\n</Grid>")


def xdmf_grid(frame: Frame, group, h5=H5_NAME, point_data=None, cell_data=None, name=None) -> str:
    """The ``<Grid>`` of one state, its arrays in the HDF5 file ``h5`` under ``/group/``
    (the frame's data, or ``point_data`` / ``cell_data``); ``name``: a piece's grid (no
    time of its own: its spatial collection has it)."""
    def item(key, a):
        dims = " ".join(str(s) for s in a.shape)
        return (f'<DataItem Dimensions="{dims}" {_xdmf_type(a)} Format="HDF">'
                f'{h5}:/{group}/{key}</DataItem>')

    p, c = frame.points, frame.cells
    out = [f'<Grid Name="{name or group}" GridType="Uniform">']
    if name is None:
        out.append(f'<Time Value="{frame.time!r}"/>')
    out += [f'<Topology TopologyType="Polyline" NumberOfElements="{len(c)}" NodesPerElement="2">'
            + item("topology", c) + "</Topology>",
            '<Geometry GeometryType="XYZ">' + item("geometry", p) + "</Geometry>"]
    for center, data in (("Node", frame.point_data if point_data is None else point_data),
                         ("Cell", frame.cell_data if cell_data is None else cell_data)):
        for k, v in data.items():
            kind = "Vector" if v.ndim == 2 else "Scalar"
            out.append(f'<Attribute Name="{k}" AttributeType="{kind}" Center="{center}">'
                       + item(k, v) + "</Attribute>")
    for k, v in frame.field_data.items():
        kind = 'NumberType="Int" Precision="8"' if isinstance(v, (int, np.integer)) \
            else 'NumberType="Float" Precision="8"'
        out.append(f'<Attribute Name="{k}" AttributeType="Scalar" Center="Grid">'
                   f'<DataItem Dimensions="1" {kind} Format="XML">{v!r}</DataItem></Attribute>')
    out.append("</Grid>")
    return "\n".join(out)


# -- the observer ------------------------------------------------------------------------------

class SeriesWriter:
    """Run observer that writes the states as a time series (see the module docstring).

    formats          : subset of ("vtu", "xdmf")
    every            : write every k-th state (by state index); the first and the last
                       recorded states are always written
    topology_changes : also write every state whose bond set changed since the previous
                       recorded state
    fields           : optional fields to write (empty: all of ``config.SERIES_FIELDS``)

    Under MPI every rank has one (``ncdtruss run`` gives it to all) and the run's ``comm``
    says which rank it is: each writes its VTU piece, rank 0 the rest. A run on strips
    (one with ``piece_frame``, :class:`~ncdtruss.strip_run.StripRun`) makes each rank's
    piece itself, with the serial layout's ids, and each rank writes its piece of the
    XDMF too (:class:`XdmfSeries`).
    """

    def __init__(self, outdir, formats=("vtu", "xdmf"), every=1, topology_changes=False, fields=()):
        bad = [f for f in formats if f not in SERIES_FORMATS]
        if bad or not formats:
            raise InputError(f"output.write = {list(formats)!r}: choose formats from {SERIES_FORMATS}")
        bad = [f for f in fields if f not in SERIES_FIELDS]
        if bad:
            raise InputError(f"output.fields: unknown field(s) {bad}; choose from {SERIES_FIELDS}")
        if int(every) < 1:
            raise InputError(f"output.every = {every!r}: expected an integer >= 1")
        self.outdir = outdir
        self.formats = tuple(formats)
        self.every = int(every)
        self.topology_changes = bool(topology_changes)
        self.fields = tuple(fields) if fields else SERIES_FIELDS
        self.ranks = None          # the run's processes, known at the first written state
        self.sinks = []
        self.written = []          # state indices written so far
        self._pending = None       # the latest state not written (written at close if last)
        self._attached = []        # keys of bonds attached since the previous written state

    def on_state(self, run, row):
        st = run.state
        state = int(row["state"])
        n = run.specimen.n
        if "attached" in self.fields:
            self._attached.extend(b.keys(n) for b in st.attached_since)
        due = not self.written or state % self.every == 0
        if self.topology_changes and not due:
            # (on strips a process sees its own bonds: every process decides on all's)
            due = run.anyall(bool(st.detached_since or st.attached_since))
        strips = getattr(run, "piece_frame", None) is not None
        snapshot = (st.x.copy(), float(st.period), st.bonds.copy(), dict(row),
                    run.bond_updates() if strips else None)
        if due:
            self._write(run, *snapshot)
        else:
            self._pending = snapshot

    def close(self, run):
        if self._pending is not None:
            self._write(run, *self._pending)

    def _write(self, run, x, period, bonds, row, updates=None):
        sp = run.specimen
        if self.ranks is None:
            self._start(Ranks(getattr(run, "comm", None)), int(row["state"]), updates is not None)
        keys = np.concatenate(self._attached) if self._attached else None
        if updates is not None:         # on strips: this process's piece, in the serial layout's ids
            piece = run.piece_frame(x, period, bonds, updates, self.fields, keys, row)
            for s in self.sinks:
                s.add(piece)
        else:
            args = (x, period, bonds, sp.positions, sp.bottom, sp.top, run.c0, self.fields, keys, row)
            whole = network_frame(*args) if self.ranks.size == 1 or "xdmf" in self.formats and \
                self.ranks.rank == 0 else None
            for s in self.sinks:
                if isinstance(s, VtuSeries) and self.ranks.size > 1:
                    s.add(network_frame(*args, part=piece_range(len(x), self.ranks.rank, self.ranks.size)))
                else:
                    s.add(whole)
        self.written.append(int(row["state"]))
        self._attached = []
        self._pending = None

    def _start(self, ranks, first_state, pieces=False):
        """Before the first state. A run that starts at state 0 first removes a series an
        earlier run left in this directory (only this module's own file names), so that no
        file of another run is listed; a restarted run (first state > 0) continues the
        series there, keeping its states before ``first_state``. Rank 0 does both (and each
        rank prunes its own HDF5 piece); the others wait for it. ``pieces``: a run on
        strips (each rank writes its XDMF piece)."""
        self.ranks = ranks
        if "vtu" in self.formats:
            self.sinks.append(VtuSeries(self.outdir, ranks))
        if "xdmf" in self.formats and (pieces or ranks.rank == 0):
            self.sinks.append(XdmfSeries(self.outdir, ranks if pieces else None))
        if ranks.rank != 0 and first_state > 0:
            for s in self.sinks:
                if isinstance(s, XdmfSeries):
                    s.resume(first_state)
        if ranks.rank == 0:
            os.makedirs(os.path.join(self.outdir, VTU_DIR) if "vtu" in self.formats else self.outdir,
                        exist_ok=True)
            if "vtu" in self.formats:
                remove_stale_temporaries(os.path.join(self.outdir, VTU_DIR), ".network_")
            if first_state > 0:
                for s in self.sinks:
                    s.resume(first_state)
            else:
                stale = [os.path.join(self.outdir, f) for f in (PVD_NAME, XDMF_NAME, H5_NAME)]
                stale += [os.path.join(self.outdir, f) for f in sorted(os.listdir(self.outdir)) if _PIECE_H5.match(f)]
                for path in stale + series_files(self.outdir):
                    if os.path.isfile(path):
                        os.unlink(path)
        ranks.barrier()


# bytes of one written state, a + b x bonds, with every field: the fit of
# benchmarks/series_size.py over states of 10^2 .. 10^6 particles (321 .. 3.45 million
# bonds), within 3 % of each and of the default specimen's run (19.3 kB VTU, 46.4 kB HDF5
# group + XDMF text per state for 326 bonds). a: the XML of the state (and, for XDMF, the
# HDF5 group's datasets and the 4.3 kB <Grid> text); b: the compressed arrays (VTU: 45 B
# per bond, most of it the points, bond forces, strains, rest lengths) or the raw ones (HDF5).
STATE_BYTES = {"vtu": (5.7e3, 45.1), "xdmf": (18.4e3, 85.7)}


# states the event scheme records beyond the output grid per event of
# budget.estimate_events (with E22 = sqrt(2) c0/ax, as ncdtruss run's word on events): the
# geometric mean over runs of 6x6 .. 30x30 particles under stress control (0.09-0.21; the
# estimate runs 1.2-3 x above the events counted, 0.33-0.45 states per counted event);
# under strain control 0.32-0.40 over 6x6 .. 20x20, lambda 0.3-0.8, 10-100 increments
STATES_PER_EVENT = {"stress": 0.14, "strain": 0.36}


def estimate_size(cfg, particles, bonds, events=0):
    """(states, bytes per state, bytes) the time series of ``cfg`` will take, or None
    when it writes none. States: the output grid's (every ``output.every``-th), plus, for
    the event scheme, :data:`STATES_PER_EVENT` (of the control) per estimated attach/detach event
    (``events``, :func:`ncdtruss.budget.estimate_events`), a third more for the relaxed
    scheme's avalanche rounds; bytes per state: :data:`STATE_BYTES` for ``bonds`` bonds,
    scaled down for fewer fields. The state count is the uncertain part (within 1.3 x on
    the runs above under stress control); the bytes of a state are within 5-15 %."""
    o = cfg.output
    if not o.write:
        return None
    grid = (len(cfg.load.resolved_targets()) - 1) * cfg.load.increments + 1
    if cfg.scheme.name == "event":
        grid = int(grid + STATES_PER_EVENT[cfg.load.control] * events)
    elif cfg.scheme.name != "staggered":
        grid = int(grid * 4 / 3)
    states = grid // o.every + 1
    fraction = (len(o.fields) + 4) / (len(SERIES_FIELDS) + 4) if o.fields else 1.0
    per_state = fraction * sum(STATE_BYTES[f][0] + STATE_BYTES[f][1] * bonds for f in o.write)
    return states, per_state, states * per_state


def observers_for(cfg, outdir):
    """The observers ``ncdtruss run`` passes to the run: a :class:`SeriesWriter` if
    ``cfg.output.write`` names formats, else none (nothing computed, nothing written)."""
    o = cfg.output
    if not o.write:
        return []
    return [SeriesWriter(outdir, o.write, o.every, o.topology_changes, o.fields)]


# -- reading a series back ----------------------------------------------------------------------

class Series:
    """A written series, read with VTK's readers (pyvista): ``states`` lists the state
    indices, ``read(state)`` returns that state's ``pyvista.UnstructuredGrid`` (a state
    written in pieces under MPI comes back as one grid in the serial layout,
    :func:`read_pvtu`)."""

    def __init__(self, path):
        import pyvista as pv

        self.path = path
        self.format = "vtu" if path.endswith(".pvd") else "xdmf"
        if self.format == "vtu":
            self.files = {}
            root = ET.parse(path).getroot()
            base = os.path.dirname(path)
            for ds in root.iter("DataSet"):
                self.files[int(round(float(ds.get("timestep"))))] = os.path.join(base, ds.get("file"))
            self.states = sorted(self.files)
        else:
            self.reader = pv.XdmfReader(path)
            self.states = [int(round(t)) for t in self.reader.time_values]

    def read(self, state):
        import pyvista as pv

        if state not in self.states:
            raise InputError(f"{self.path}: state {state} is not in the series (it has states "
                             f"{_ranges(self.states)})")
        if self.format == "vtu":
            path = self.files[state]
            mesh = read_pvtu(path) if path.endswith(".pvtu") else pv.read(path)
        else:
            self.reader.set_active_time_value(float(state))
            mesh = self.reader.read()
            while isinstance(mesh, pv.MultiBlock) and len(mesh) == 1:
                mesh = mesh[0]
            if isinstance(mesh, pv.MultiBlock):          # a state in pieces (a run on strips)
                points, cells, pd, cd, fd = merge_pieces(mesh.combine(), self.path)
                fd = fd or {k: np.asarray(mesh[0].field_data[k]) for k in mesh[0].field_data.keys()}
                mesh = _grid(points, cells, pd, cd, fd)
        return mesh


def pvtu_arrays(path):
    """The state a ``.pvtu`` of this module holds, its pieces put back together in the
    serial layout (module docstring): (points, cells (c, 2), point data, cell data, field
    data). Each point goes where its ``global_point_id`` says (a copy of another piece's
    particle, ``vtkGhostType`` 1, only gives its id to the cells that reach it), each cell
    where its ``global_cell_id`` says; these two arrays and ``vtkGhostType`` are dropped."""
    try:
        import pyvista as pv
    except ImportError:
        raise InputError(f"{path}: a state written in pieces (.pvtu) is read with VTK's reader, through "
                         "pyvista, which is not installed (pip install 'ncdtruss[viz]')") from None
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such file (a state of the series is missing)")
    return merge_pieces(pv.read(path), path)


def merge_pieces(m, path):
    """:func:`pvtu_arrays` of the pieces of one state read as one grid ``m`` (the pieces'
    points and cells one after the other, as VTK reads a ``.pvtu`` or a spatial
    collection of an XDMF); ``path`` names the file in an error."""
    import pyvista as pv

    pd = {k: np.asarray(m.point_data[k]) for k in m.point_data.keys()}
    cd = {k: np.asarray(m.cell_data[k]) for k in m.cell_data.keys()}
    missing = [k for k, d in ((POINT_IDS, pd), (GHOST_TYPE, pd), (CELL_IDS, cd)) if k not in d]
    if missing:
        raise InputError(f"{path}: its pieces have no {', '.join(missing)}: not a series ncdtruss wrote under MPI")
    gid = pd.pop(POINT_IDS).astype(np.int64)
    own = pd.pop(GHOST_TYPE) == 0
    cid = cd.pop(CELL_IDS).astype(np.int64)
    npt = int(own.sum())
    if not np.array_equal(np.sort(gid[own]), np.arange(npt)) or not np.array_equal(np.sort(cid), np.arange(len(cid))):
        raise InputError(f"{path}: its pieces do not make one state (global point or cell ids missing or twice)")
    points = np.empty((npt, 3))
    points[gid[own]] = np.asarray(m.points)[own]
    order = np.argsort(cid)
    cells = m.cells_dict.get(pv.CellType.LINE, m.cells_dict.get(pv.CellType.POLY_LINE, np.zeros((0, 2), np.int64)))
    cells = gid[np.asarray(cells, np.int64)][order]
    point_data = {}
    for k, v in pd.items():
        point_data[k] = np.empty((npt,) + v.shape[1:], v.dtype)
        point_data[k][gid[own]] = v[own]
    cell_data = {k: v[order] for k, v in cd.items()}
    field_data = {k: np.asarray(m.field_data[k]) for k in m.field_data.keys()}
    return points, cells, point_data, cell_data, field_data


def read_pvtu(path):
    """:func:`pvtu_arrays` as a ``pyvista.UnstructuredGrid`` of line cells."""
    return _grid(*pvtu_arrays(path))


def _grid(points, cells, pd, cd, fd):
    import pyvista as pv

    grid = pv.UnstructuredGrid({pv.CellType.LINE: cells}, points)
    for k, v in pd.items():
        grid.point_data[k] = v
    for k, v in cd.items():
        grid.cell_data[k] = v
    for k, v in fd.items():
        grid.field_data[k] = v
    return grid


def _ranges(states):
    """[0, 1, 2, 5, 7, 8] -> '0-2, 5, 7-8'."""
    if not states:
        return "none"
    out, start, prev = [], states[0], states[0]
    for s in list(states[1:]) + [None]:
        if s is not None and s == prev + 1:
            prev = s
            continue
        out.append(f"{start}" if start == prev else f"{start}-{prev}")
        if s is not None:
            start = prev = s
    return ", ".join(out)


def find_series(run_dir) -> str:
    """The collection file of a run directory: ``network.pvd``, else ``network.xdmf``."""
    if not os.path.isdir(run_dir):
        raise InputError(f"{run_dir}: no such run directory")
    for name in (PVD_NAME, XDMF_NAME):
        p = os.path.join(run_dir, name)
        if os.path.exists(p):
            return p
    raise InputError(f"{run_dir}: the run wrote no time series ({PVD_NAME} or {XDMF_NAME}); "
                     f"run it again with --write vtu (or --write vtu,xdmf)")


def open_series(run_dir) -> Series:
    """Open the series a run wrote (``network.pvd`` preferred, else ``network.xdmf``)."""
    return Series(find_series(run_dir))
