"""Time series of the bond network for ParaView: VTU + PVD and XDMF + HDF5 (issue 4).

Each written equilibrium state is one unstructured grid: the particles are its points
and the bonds its line cells (VTK_LINE, two nodes each). The bond set changes at every
update, so every state carries its own points and cells:

* **VTU/PVD** — ``vtu/network_SSSSSS.vtu`` per state, listed with their time in
  ``network.pvd``;
* **XDMF** — ``network.xdmf``, a ``Collection``/``Temporal`` grid whose every member has
  its own ``Geometry`` and ``Topology`` (``Polyline``, ``NodesPerElement="2"``), heavy
  data in ``network.h5`` (one group per state). meshio's XDMF ``TimeSeriesWriter``
  shares one mesh over all steps, so the collection is written here.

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

import base64
import glob
import os
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from ..config import SERIES_FIELDS, SERIES_FORMATS
from ..element import axial_force, geometry
from ..errors import InputError
from .files import atomic_write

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
    """One state's drawing: points (p, 3), line cells (c, 2), and their data."""

    state: int
    time: float
    points: np.ndarray
    cells: np.ndarray
    point_data: dict = field(default_factory=dict)
    cell_data: dict = field(default_factory=dict)
    field_data: dict = field(default_factory=dict)


def network_frame(x, period, bonds, x0, bottom, top, c0=1.0, fields=SERIES_FIELDS, attached_keys=None,
                  row=None) -> Frame:
    """Build the drawing of one state (see the module docstring for the layout).

    x, x0        : (n, 2) current and initial positions (ax)
    period       : L (ax)
    bonds        : the state's :class:`~ncdtruss.bonds.Bonds`
    bottom, top  : index arrays of the boundary rows
    fields       : which optional fields to compute (names from ``config.SERIES_FIELDS``)
    attached_keys: int64 pair keys of the bonds attached since the previous written state
    row          : the run's record of the state (field data); None for none
    """
    n = len(x)
    b = len(bonds)
    want = set(fields)
    seam = np.flatnonzero(bonds.shift != 0)
    m = len(seam)
    si, sj, ss = bonds.i[seam], bonds.j[seam], bonds.shift[seam]
    ghost_of = np.concatenate([sj, si])                  # the particle each ghost point images
    ghost_shift = np.concatenate([ss, -ss])
    points = np.zeros((n + 2 * m, 3))
    points[:n, :2] = x
    points[n:, :2] = x[ghost_of]
    points[n:, 0] += ghost_shift * period
    cells = np.empty((b + m, 2), np.int64)
    cells[:b, 0] = bonds.i
    cells[:b, 1] = bonds.j
    cells[seam, 1] = n + np.arange(m)                    # I -> image of J
    cells[b:, 0] = sj
    cells[b:, 1] = n + m + np.arange(m)                  # J -> image of I
    point_src = np.concatenate([np.arange(n), ghost_of])
    cell_src = np.concatenate([np.arange(b), seam])

    pd = {"ghost": np.concatenate([np.zeros(n, np.int32), ghost_shift.astype(np.int32)])}
    cd = {"bond_i": bonds.i[cell_src].astype(np.int32), "bond_j": bonds.j[cell_src].astype(np.int32),
          "bond_shift": bonds.shift[cell_src].astype(np.int32)}
    if "displacement" in want:
        u = np.zeros((n, 3))
        u[:, :2] = x - x0
        pd["displacement"] = u[point_src]
    if "particle_id" in want:
        pd["particle_id"] = point_src.astype(np.int32)
    if "boundary" in want:
        flag = np.zeros(n, np.int32)
        flag[bottom] = 1
        flag[top] = 2
        pd["boundary"] = flag[point_src]
    if want & {"net_force", "axial_force", "strain"}:
        _, d, nvec = geometry(x, period, bonds.i, bonds.j, bonds.shift)
        f = axial_force(d, bonds.d0, c0)
        if "net_force" in want:
            # a bond in tension pulls I towards J (+f n on I) and J towards I
            fn = f[:, None] * nvec
            net = np.zeros((n, 3))
            for k in range(2):
                net[:, k] = np.bincount(bonds.i, fn[:, k], n) - np.bincount(bonds.j, fn[:, k], n)
            pd["net_force"] = net[point_src]
        if "axial_force" in want:
            cd["axial_force"] = f[cell_src]
        if "strain" in want:
            cd["strain"] = ((d - bonds.d0) / bonds.d0)[cell_src]
    if "d0" in want:
        cd["d0"] = bonds.d0[cell_src]
    if "born" in want:
        cd["born"] = bonds.born[cell_src].astype(np.int32)
    if "attached" in want:
        if attached_keys is None or len(attached_keys) == 0:
            flag = np.zeros(b, np.int32)
        else:
            flag = np.isin(bonds.keys(n), attached_keys).astype(np.int32)
        cd["attached"] = flag[cell_src]
    fd = {}
    state = 0
    if row is not None:
        state = int(row["state"])
        fd = {k: (int(row[k]) if k == "state" else float(row[k])) for k in FIELD_DATA}
    return Frame(state, float(state), points, cells, pd, cd, fd)


# -- VTU / PVD ------------------------------------------------------------------------------

_VTK_TYPE = {np.dtype(np.float64): "Float64", np.dtype(np.int32): "Int32", np.dtype(np.int64): "Int64",
             np.dtype(np.uint8): "UInt8"}
_ENDIAN = "LittleEndian" if sys.byteorder == "little" else "BigEndian"


def _vtu_array(name, a, ncomp=None) -> str:
    """A binary (base64, UInt64 byte-count header) DataArray element."""
    a = np.ascontiguousarray(a)
    if ncomp is None:
        ncomp = a.shape[1] if a.ndim == 2 else 1
    raw = a.tobytes()
    blob = base64.b64encode(np.uint64(len(raw)).tobytes() + raw).decode("ascii")
    nm = f' Name="{name}"' if name else ""
    return (f'<DataArray type="{_VTK_TYPE[a.dtype]}"{nm} NumberOfComponents="{ncomp}" '
            f'format="binary">{blob}</DataArray>')


def vtu_text(frame: Frame) -> str:
    """The VTU (VTK XML UnstructuredGrid) document of one frame, with field data.

    Written by hand because meshio's VTU writer (5.3) does not write field data.
    """
    p, c = frame.points, frame.cells
    out = ['<?xml version="1.0"?>',
           f'<VTKFile type="UnstructuredGrid" version="1.0" byte_order="{_ENDIAN}" header_type="UInt64">',
           "<UnstructuredGrid>"]
    if frame.field_data:
        out.append("<FieldData>")
        for k, v in frame.field_data.items():
            kind = "Int64" if isinstance(v, (int, np.integer)) else "Float64"
            out.append(f'<DataArray type="{kind}" Name="{k}" NumberOfTuples="1" format="ascii">{v!r}</DataArray>')
        out.append("</FieldData>")
    out.append(f'<Piece NumberOfPoints="{len(p)}" NumberOfCells="{len(c)}">')
    out.append("<Points>" + _vtu_array("Points", p.astype(np.float64)) + "</Points>")
    out.append("<Cells>")
    out.append(_vtu_array("connectivity", c.reshape(-1).astype(np.int64)))
    out.append(_vtu_array("offsets", 2 * np.arange(1, len(c) + 1, dtype=np.int64)))
    out.append(_vtu_array("types", np.full(len(c), 3, np.uint8)))          # VTK_LINE
    out.append("</Cells>")
    for tag, data in (("PointData", frame.point_data), ("CellData", frame.cell_data)):
        out.append(f"<{tag}>")
        out.extend(_vtu_array(k, v) for k, v in data.items())
        out.append(f"</{tag}>")
    out.append("</Piece></UnstructuredGrid></VTKFile>\n")
    return "\n".join(out)


class VtuSeries:
    """``vtu/network_SSSSSS.vtu`` per state and ``network.pvd`` listing them."""

    def __init__(self, outdir):
        self.outdir = outdir
        self.pvd = os.path.join(outdir, PVD_NAME)
        self.entries = []

    def resume(self, first_state):
        """Continue a series (a restarted run): keep the entries before ``first_state``."""
        if os.path.exists(self.pvd):
            for ds in ET.parse(self.pvd).getroot().iter("DataSet"):
                if float(ds.get("timestep")) < first_state:
                    self.entries.append(f'<DataSet timestep="{ds.get("timestep")}" group="" part="0" '
                                        f'file="{ds.get("file")}"/>')
        for old in glob.glob(os.path.join(self.outdir, VTU_DIR, "network_*.vtu")):
            if int(os.path.basename(old)[8:-4]) >= first_state:
                os.unlink(old)

    def add(self, frame: Frame):
        rel = f"{VTU_DIR}/network_{frame.state:06d}.vtu"
        atomic_write(os.path.join(self.outdir, rel), vtu_text(frame))
        self.entries.append(f'<DataSet timestep="{frame.time!r}" group="" part="0" file="{rel}"/>')
        atomic_write(self.pvd, '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n<Collection>\n'
                     + "\n".join(self.entries) + "\n</Collection>\n</VTKFile>\n")


# -- XDMF / HDF5 ------------------------------------------------------------------------------

def _xdmf_type(a):
    if a.dtype.kind == "f":
        return f'NumberType="Float" Precision="{a.dtype.itemsize}"'
    return f'NumberType="Int" Precision="{a.dtype.itemsize}"'


class XdmfSeries:
    """``network.xdmf`` (temporal collection; each state its own Geometry and Topology)
    with the arrays in ``network.h5`` under ``/state_SSSSSS/``."""

    def __init__(self, outdir):
        self.outdir = outdir
        self.xdmf = os.path.join(outdir, XDMF_NAME)
        self.h5 = os.path.join(outdir, H5_NAME)
        self.grids = []
        self.fresh = True          # the first add truncates the HDF5 file

    def resume(self, first_state):
        """Continue a series (a restarted run): keep the states before ``first_state``."""
        import h5py

        if not (os.path.exists(self.xdmf) and os.path.exists(self.h5)):
            return
        for grid in ET.parse(self.xdmf).getroot().iter("Grid"):
            t = grid.find("Time")
            if grid.get("GridType") == "Uniform" and t is not None and float(t.get("Value")) < first_state:
                self.grids.append(ET.tostring(grid, encoding="unicode").strip())
        with h5py.File(self.h5, "a") as h:
            for name in [g for g in h if g.startswith("state_") and int(g[6:]) >= first_state]:
                del h[name]
        self.fresh = False

    def add(self, frame: Frame):
        import h5py

        group = f"state_{frame.state:06d}"
        # opened and closed per state: the file is complete and unlocked between states
        with h5py.File(self.h5, "w" if self.fresh else "a") as h:
            self.fresh = False
            if group in h:
                del h[group]
            g = h.create_group(group)
            g["geometry"] = frame.points
            g["topology"] = frame.cells
            for k, v in {**frame.point_data, **frame.cell_data}.items():
                g[k] = v

        def item(name, a):
            dims = " ".join(str(s) for s in a.shape)
            return (f'<DataItem Dimensions="{dims}" {_xdmf_type(a)} Format="HDF">'
                    f'{H5_NAME}:/{group}/{name}</DataItem>')

        p, c = frame.points, frame.cells
        out = [f'<Grid Name="{group}" GridType="Uniform">',
               f'<Time Value="{frame.time!r}"/>',
               f'<Topology TopologyType="Polyline" NumberOfElements="{len(c)}" NodesPerElement="2">'
               + item("topology", c) + "</Topology>",
               '<Geometry GeometryType="XYZ">' + item("geometry", p) + "</Geometry>"]
        for center, data in (("Node", frame.point_data), ("Cell", frame.cell_data)):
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
        self.grids.append("\n".join(out))
        atomic_write(self.xdmf, '<?xml version="1.0"?>\n<Xdmf Version="3.0">\n<Domain>\n'
                     '<Grid Name="network" GridType="Collection" CollectionType="Temporal">\n'
                     + "\n".join(self.grids) + "\n</Grid>\n</Domain>\n</Xdmf>\n")


# -- the observer ------------------------------------------------------------------------------

class SeriesWriter:
    """Run observer that writes the states as a time series (see the module docstring).

    formats          : subset of ("vtu", "xdmf")
    every            : write every k-th state (by state index); the first and the last
                       recorded states are always written
    topology_changes : also write every state whose bond set changed since the previous
                       recorded state
    fields           : optional fields to write (empty: all of ``config.SERIES_FIELDS``)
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
        self.every = int(every)
        self.topology_changes = bool(topology_changes)
        self.fields = tuple(fields) if fields else SERIES_FIELDS
        self.sinks = []
        if "vtu" in formats:
            self.sinks.append(VtuSeries(outdir))
        if "xdmf" in formats:
            self.sinks.append(XdmfSeries(outdir))
        self.written = []          # state indices written so far
        self._pending = None       # the latest state not written (written at close if last)
        self._attached = []        # keys of bonds attached since the previous written state
        self._prev_state = None

    def on_state(self, run, row):
        st = run.state
        state = int(row["state"])
        n = run.specimen.n
        if "attached" in self.fields:
            self._attached.extend(b.keys(n) for b in st.attached_since)
        changed = bool(st.detached_since or st.attached_since)
        due = (not self.written or state % self.every == 0
               or (self.topology_changes and changed))
        snapshot = (st.x.copy(), float(st.period), st.bonds.copy(), dict(row))
        if due:
            self._write(run, *snapshot)
        else:
            self._pending = snapshot

    def close(self, run):
        if self._pending is not None:
            self._write(run, *self._pending)

    def _write(self, run, x, period, bonds, row):
        sp = run.specimen
        if not self.written:
            self._start(int(row["state"]))
        keys = np.concatenate(self._attached) if self._attached else None
        frame = network_frame(x, period, bonds, sp.positions, sp.bottom, sp.top, run.c0,
                              self.fields, keys, row)
        for s in self.sinks:
            s.add(frame)
        self.written.append(frame.state)
        self._attached = []
        self._pending = None

    def _start(self, first_state):
        """Before the first state. A run that starts at state 0 first removes a series an
        earlier run left in this directory (only this module's own file names), so that no
        file of another run is listed; a restarted run (first state > 0) continues the
        series there, keeping its states before ``first_state``."""
        os.makedirs(self.outdir, exist_ok=True)
        if first_state > 0:
            for s in self.sinks:
                s.resume(first_state)
            if any(isinstance(s, VtuSeries) for s in self.sinks):
                os.makedirs(os.path.join(self.outdir, VTU_DIR), exist_ok=True)
            return
        stale = [os.path.join(self.outdir, f) for f in (PVD_NAME, XDMF_NAME, H5_NAME)]
        stale += glob.glob(os.path.join(self.outdir, VTU_DIR, "network_*.vtu"))
        for path in stale:
            if os.path.isfile(path):
                os.unlink(path)
        if any(isinstance(s, VtuSeries) for s in self.sinks):
            os.makedirs(os.path.join(self.outdir, VTU_DIR), exist_ok=True)


# bytes per bond of one written state (measured on the default specimen with every field:
# a VTU state 51 kB, an HDF5 group 42 kB and its XDMF text 4.3 kB for 321 bonds)
BYTES_PER_BOND = {"vtu": 160.0, "xdmf": 145.0}


def estimate_size(cfg, particles, bonds):
    """(states, bytes per state, bytes) the time series of ``cfg`` will take, or None
    when it writes none. States: the output grid's (every ``output.every``-th), a third
    more for the avalanche rounds of the relaxed and event schemes; fewer fields scale
    the size down."""
    o = cfg.output
    if not o.write:
        return None
    grid = (len(cfg.load.resolved_targets()) - 1) * cfg.load.increments + 1
    if cfg.scheme.name != "staggered":
        grid = int(grid * 4 / 3)
    states = grid // o.every + 1
    fraction = (len(o.fields) + 4) / (len(SERIES_FIELDS) + 4) if o.fields else 1.0
    per_state = fraction * bonds * sum(BYTES_PER_BOND[f] for f in o.write)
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
    indices, ``read(state)`` returns that state's ``pyvista.UnstructuredGrid``."""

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
            mesh = pv.read(self.files[state])
        else:
            self.reader.set_active_time_value(float(state))
            mesh = self.reader.read()
            if isinstance(mesh, pv.MultiBlock):
                mesh = mesh[0]
        return mesh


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
