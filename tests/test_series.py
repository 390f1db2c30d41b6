"""The time series (VTU/PVD and XDMF/HDF5) read back with VTK's own readers.

Every check compares what ParaView's readers (pyvista's PVDReader and XdmfReader) see
with the run's records, its event log, or the bond geometry recomputed from the file.
"""
import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")
pytest.importorskip("h5py")

from ncdtruss import run  # noqa: E402
from ncdtruss.bonds import pair_keys  # noqa: E402
from ncdtruss.config import SERIES_FIELDS  # noqa: E402
from ncdtruss.errors import InputError  # noqa: E402
from ncdtruss.io.series import SeriesWriter, network_frame, observers_for  # noqa: E402
from conftest import small_config  # noqa: E402


def config(increments=20):
    cfg = small_config()
    cfg.load.increments = increments
    return cfg


class Spy:
    """Keeps what the run shows each observer: the number of seam bonds per state."""

    def __init__(self):
        self.seam = []
        self.c0 = None

    def on_state(self, run, row):
        self.seam.append(int((run.state.bonds.shift != 0).sum()))
        self.c0 = run.c0


class Interrupt:
    """Raises KeyboardInterrupt after state ``at`` was recorded, and checks on the way that
    the collection files parse after every state (they are rewritten as states are added)."""

    def __init__(self, at, outdir, writer):
        self.at, self.outdir, self.writer = at, outdir, writer

    def on_state(self, run, row):
        if os.path.exists(os.path.join(self.outdir, "network.pvd")):
            root = ET.parse(os.path.join(self.outdir, "network.pvd")).getroot()
            assert len(list(root.iter("DataSet"))) == len(self.writer.written)
        if row["state"] == self.at:
            raise KeyboardInterrupt


def states_of(reader):
    return [int(round(t)) for t in reader.time_values]


def read_pvd(path):
    r = pv.PVDReader(path)
    out = {}
    for k, t in enumerate(r.time_values):
        r.set_active_time_point(k)
        out[int(round(t))] = r.read()[0]
    return out


def read_xdmf(path):
    r = pv.XdmfReader(path)
    out = {}
    for t in r.time_values:
        r.set_active_time_value(t)
        m = r.read()
        out[int(round(t))] = m[0] if isinstance(m, pv.MultiBlock) else m
    return out


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("series"))
    spy = Spy()
    writer = SeriesWriter(out, ("vtu", "xdmf"))
    res = run(config(), observers=[writer, spy])
    assert res.outcome == "completed"
    assert res.summary["detachments"] > 5 and res.summary["attachments"] > 5   # the test is not vacuous
    assert max(spy.seam) > 0
    return out, res, spy, writer


@pytest.mark.parametrize("fmt", ["pvd", "xdmf"])
def test_every_state_matches_the_records(full, fmt):
    out, res, spy, writer = full
    meshes = (read_pvd if fmt == "pvd" else read_xdmf)(os.path.join(out, f"network.{fmt}"))
    rec = res.records
    n = res.specimen.n
    assert sorted(meshes) == list(rec["state"]) == writer.written
    x0 = res.specimen.positions
    top = res.specimen.top
    interior = np.setdiff1d(np.arange(n), np.concatenate([res.specimen.bottom, top]))
    for k, m in meshes.items():
        b, seam = rec["bonds"][k], spy.seam[k]
        assert m.n_points == n + 2 * seam
        assert m.n_cells == b + seam
        fd = m.field_data
        for key in ("sigma22", "eps22", "eps11", "L", "load"):
            assert fd[key][0] == pytest.approx(rec[key][k], rel=1e-14, abs=1e-300), key
        assert int(fd["state"][0]) == k
        p = np.asarray(m.points)
        pd, cd = m.point_data, m.cell_data
        ghost = np.asarray(pd["ghost"])
        assert (ghost[:n] == 0).all() and (ghost[n:] != 0).all()
        # ghost points sit at their particle's periodic image
        pid = np.asarray(pd["particle_id"])
        assert np.array_equal(pid[:n], np.arange(n))
        assert np.allclose(p[n:, 0], p[pid[n:], 0] + ghost[n:] * rec["L"][k], atol=1e-12)
        assert np.allclose(p[n:, 1], p[pid[n:], 1], atol=1e-12)
        # displacement is x - x0 for particles and images alike
        u = np.asarray(pd["displacement"])
        assert np.allclose(p[:n, :2] - u[:n, :2], x0, atol=1e-12)
        assert np.allclose(u[n:], u[pid[n:]])
        # each drawn segment has the bond's length: f = c0 (d - d0)/d0 recomputed from the file
        conn = m.cells_dict[pv.CellType.LINE if fmt == "pvd" else pv.CellType.POLY_LINE]
        d = np.linalg.norm(p[conn[:, 1]] - p[conn[:, 0]], axis=1)
        d0 = np.asarray(cd["d0"])
        f = np.asarray(cd["axial_force"])
        assert np.allclose(f, spy.c0 * (d - d0) / d0, rtol=1e-9, atol=1e-12)
        assert np.allclose(np.asarray(cd["strain"]), (d - d0) / d0, rtol=1e-9, atol=1e-12)
        assert np.abs(f).max() > 0 or k == 0
        # one cell per bond (the seam bonds twice): the distinct (i, j, shift) are the bond set
        keys = pair_keys(np.asarray(cd["bond_i"]), np.asarray(cd["bond_j"]), np.asarray(cd["bond_shift"]), n)
        assert len(np.unique(keys)) == b
        # equilibrium: no net bond force on interior particles; on the top row the bonds
        # carry the applied load F (stress control: F = sigma22 L)
        net = np.asarray(pd["net_force"])
        assert np.abs(net[interior]).max() < 1e-8
        assert net[top, 1].sum() == pytest.approx(-rec["F"][k], rel=1e-7, abs=1e-12)
        assert set(np.unique(np.asarray(pd["boundary"])[:n])) <= {0, 1, 2}
        assert (np.asarray(pd["boundary"])[top] == 2).all()


def test_topology_changes_are_in_the_file(full):
    """The update after state s (events.csv rows with state s) shows in state s + 1: the
    bond count changes by attachments - detachments, the attached flag marks exactly the
    attached bonds, and the bonds missing from s + 1 are the detached ones."""
    out, res, spy, writer = full
    meshes = read_pvd(os.path.join(out, "network.pvd"))
    n = res.specimen.n
    ev = res.events
    ekeys = pair_keys(ev["i"], ev["j"], ev["shift"], n)

    def keys(m):
        cd = m.cell_data
        return np.unique(pair_keys(np.asarray(cd["bond_i"]), np.asarray(cd["bond_j"]),
                                   np.asarray(cd["bond_shift"]), n))

    # the update after the last state changes the bond set of no recorded state
    changed = np.setdiff1d(np.unique(ev["state"]), [len(meshes) - 1])
    assert len(changed) >= 5
    for s in changed:
        before, after = meshes[s], meshes[s + 1]
        att = set(ekeys[(ev["state"] == s) & (ev["kind"] == "attach")])
        det = set(ekeys[(ev["state"] == s) & (ev["kind"] == "detach")])
        kb, ka = keys(before), keys(after)
        assert len(ka) - len(kb) == len(att) - len(det)
        assert set(np.setdiff1d(kb, ka)) == det
        assert set(np.setdiff1d(ka, kb)) == att
        cd = after.cell_data
        flagged = pair_keys(np.asarray(cd["bond_i"]), np.asarray(cd["bond_j"]), np.asarray(cd["bond_shift"]),
                            n)[np.asarray(cd["attached"]) == 1]
        assert set(flagged) == att
        born = np.asarray(cd["born"])[np.asarray(cd["attached"]) == 1]
        assert (born == s).all()
    quiet = np.setdiff1d(np.arange(1, len(meshes)), changed + 1)
    assert all(np.asarray(meshes[k].cell_data["attached"]).sum() == 0 for k in quiet)


def test_interrupted_run_leaves_a_series_that_opens(tmp_path):
    out = str(tmp_path)
    writer = SeriesWriter(out, ("vtu", "xdmf"))
    res = run(config(), observers=[writer, Interrupt(5, out, writer)])
    assert res.outcome == "interrupted"
    assert len(res.records["state"]) == 6
    for meshes in (read_pvd(os.path.join(out, "network.pvd")), read_xdmf(os.path.join(out, "network.xdmf"))):
        assert sorted(meshes) == [0, 1, 2, 3, 4, 5]
        assert meshes[5].field_data["sigma22"][0] == pytest.approx(res.records["sigma22"][5])
        assert meshes[5].n_cells >= res.records["bonds"][5]


def test_every_k_keeps_first_and_last_and_fields_are_only_those_asked(tmp_path):
    out = str(tmp_path)
    writer = SeriesWriter(out, ("vtu",), every=4, fields=["axial_force", "displacement"])
    res = run(config(), observers=[writer, Interrupt(10, out, writer)])
    assert res.outcome == "interrupted"
    assert writer.written == [0, 4, 8, 10]          # 10 is the last state: written at close
    assert not os.path.exists(os.path.join(out, "network.xdmf"))
    meshes = read_pvd(os.path.join(out, "network.pvd"))
    assert sorted(meshes) == [0, 4, 8, 10]
    m = meshes[8]
    assert set(m.point_data) == {"ghost", "displacement"}
    assert set(m.cell_data) == {"bond_i", "bond_j", "bond_shift", "axial_force"}
    assert m.field_data["eps22"][0] == pytest.approx(res.records["eps22"][8])
    assert sorted(os.listdir(os.path.join(out, "vtu"))) == [f"network_{k:06d}.vtu" for k in (0, 4, 8, 10)]


def test_topology_changes_option_writes_the_changed_states(tmp_path):
    # a series an earlier run left here must not survive next to the new one
    (tmp_path / "vtu").mkdir()
    for stale in ("network.pvd", "vtu/network_000999.vtu", "records.csv"):
        (tmp_path / stale).write_text("old")
    writer = SeriesWriter(str(tmp_path), ("xdmf",), every=1000, topology_changes=True, fields=["attached"])
    res = run(config(), observers=[writer])
    last = int(res.records["state"][-1])
    expected = sorted({0, last} | set((np.unique(res.events["state"]) + 1).tolist()) - {last + 1})
    assert writer.written == expected
    assert not (tmp_path / "network.pvd").exists() and not (tmp_path / "vtu/network_000999.vtu").exists()
    assert (tmp_path / "records.csv").exists()       # only the series' own files are replaced
    meshes = read_xdmf(str(tmp_path / "network.xdmf"))
    assert sorted(meshes) == expected
    assert set(meshes[expected[1]].cell_data) == {"bond_i", "bond_j", "bond_shift", "attached"}
    n = res.specimen.n
    ev = res.events
    for prev, k in zip(expected[:-1], expected[1:]):
        cd = meshes[k].cell_data
        flagged = pair_keys(np.asarray(cd["bond_i"]), np.asarray(cd["bond_j"]), np.asarray(cd["bond_shift"]),
                            n)[np.asarray(cd["attached"]) == 1]
        since = (ev["state"] >= prev) & (ev["state"] < k) & (ev["kind"] == "attach")
        assert set(flagged) <= set(pair_keys(ev["i"], ev["j"], ev["shift"], n)[since])
        assert len(np.unique(flagged)) == since.sum() or k == last


def test_attached_flag_spans_the_states_not_written():
    """With every k, 'attached' marks everything attached since the previous *written* state."""
    from ncdtruss.bonds import Bonds

    x = np.array([[0.5, 0.5], [1.5, 0.5], [0.5, 1.5], [1.5, 1.6]])
    bonds = Bonds([0, 0, 1, 0], [1, 2, 3, 1], [0, 0, 0, -1], [1.0, 1.0, 1.1, 2.9], [0, 0, 3, 7])
    keys = pair_keys(np.array([1, 0]), np.array([3, 1]), np.array([0, -1]), 4)
    fr = network_frame(x, 4.0, bonds, x, np.array([0, 1]), np.array([2, 3]), 1.0, SERIES_FIELDS, keys)
    # 4 bonds + 1 seam segment; the seam bond (0, 1, -1) gives ghosts 1 -> x - L and 0 -> x + L
    assert fr.cells.shape == (5, 2) and fr.points.shape == (6, 3)
    assert np.array_equal(fr.cell_data["attached"], [0, 0, 1, 1, 1])
    assert np.allclose(fr.points[4], [1.5 - 4.0, 0.5, 0]) and np.allclose(fr.points[5], [0.5 + 4.0, 0.5, 0])
    assert np.array_equal(fr.cells[3], [0, 4]) and np.array_equal(fr.cells[4], [1, 5])
    assert np.array_equal(fr.point_data["boundary"], [1, 1, 2, 2, 1, 1])


def test_observers_for_and_bad_options(tmp_path):
    cfg = config()
    assert observers_for(cfg, str(tmp_path)) == []
    cfg.output.write = ["vtu"]
    cfg.output.every = 3
    (ob,) = observers_for(cfg, str(tmp_path))
    assert isinstance(ob, SeriesWriter) and ob.every == 3 and ob.fields == SERIES_FIELDS
    assert not os.listdir(tmp_path)                  # nothing written before the first state
    with pytest.raises(InputError, match="output.write"):
        SeriesWriter(str(tmp_path), ("vtk",))
    with pytest.raises(InputError, match="output.fields"):
        SeriesWriter(str(tmp_path), ("vtu",), fields=["force"])


class Recorder:
    """Keeps what an observer sees at each state, to replay it to writers."""

    def __init__(self):
        self.states = []

    def on_state(self, run, row):
        st = run.state
        self.states.append(dict(x=st.x.copy(), period=st.period, bonds=st.bonds.copy(), row=dict(row),
                                detached_since=list(st.detached_since), attached_since=list(st.attached_since)))


def replay(writer, res, recorded, states, close=True):
    from types import SimpleNamespace

    for k in states:
        st = recorded[k]
        state = SimpleNamespace(x=st["x"], period=st["period"], bonds=st["bonds"],
                                detached_since=st["detached_since"], attached_since=st["attached_since"])
        fake = SimpleNamespace(specimen=res.specimen, c0=1.0, state=state)
        writer.on_state(fake, st["row"])
    if close:
        writer.close(fake)


def test_a_restarted_run_continues_the_series(tmp_path):
    """A run restarted from a checkpoint records states from k > 0 on: the writer keeps the
    states before k that are in the directory and replaces the later ones."""
    rec = Recorder()
    res = run(config(), observers=[rec])
    last = len(rec.states) - 1
    out = str(tmp_path)
    replay(SeriesWriter(out, ("vtu", "xdmf")), res, rec.states, range(0, 12), close=False)   # killed after 11
    replay(SeriesWriter(out, ("vtu", "xdmf")), res, rec.states, range(8, last + 1))         # from a checkpoint
    for meshes in (read_pvd(os.path.join(out, "network.pvd")), read_xdmf(os.path.join(out, "network.xdmf"))):
        assert sorted(meshes) == list(range(last + 1))
        for k, m in meshes.items():
            assert m.field_data["sigma22"][0] == res.records["sigma22"][k]
            assert m.n_cells == res.records["bonds"][k] + int((rec.states[k]["bonds"].shift != 0).sum())
    assert len(os.listdir(os.path.join(out, "vtu"))) == last + 1


# -- the files themselves: compressed appended VTU, pieces, collections ----------------------

def deformed_frame(nx=40, ny=40, part=None, state=7):
    """The drawing of a generated specimen strained and shaken (every field, nonzero forces)."""
    from ncdtruss import generate, initial_bonds, interaction_radius

    sp = generate(nx, ny, 0.5, seed=5)
    bonds = initial_bonds(sp.positions, sp.period0, interaction_radius(1.1, 1, 1))
    rng = np.random.default_rng(2)
    x = sp.positions * [1.002, 0.997] + rng.normal(0, 1e-3, sp.positions.shape)
    bonds.born[:] = rng.integers(0, 40, len(bonds))
    keys = bonds.keys(sp.n)[rng.random(len(bonds)) < 0.05]
    row = dict(state=state, load=-0.0123456789012345, sigma22=0.2, sigma22_norm=0.3, eps11=1e-3, eps22=-2e-3,
               L=sp.period0 * 1.002, H=float(ny))
    return network_frame(x, sp.period0 * 1.002, bonds, sp.positions, sp.bottom, sp.top, 1.3, SERIES_FIELDS,
                         keys, row, part=part), sp.n


def decode_vtu(path):
    """Read a compressed appended VTU by hand, after VTK's XML format documentation: every
    array's header [blocks, block size, last partial block size, compressed sizes] (UInt64)
    is checked against its blocks; returns {name: (element attributes, raw bytes)}."""
    import zlib

    raw = open(path, "rb").read()
    cut = raw.index(b'<AppendedData encoding="raw">')
    data = raw.index(b"_", cut) + 1
    root = ET.fromstring(raw[:cut] + b"</VTKFile>")
    assert root.get("compressor") == "vtkZLibDataCompressor" and root.get("header_type") == "UInt64"
    out, ends = {}, []
    for el in root.iter("DataArray"):
        if el.get("format") != "appended":
            continue
        at = data + int(el.get("offset"))
        nblocks, block, last = np.frombuffer(raw, np.uint64, 3, at).astype(int)
        sizes = np.frombuffer(raw, np.uint64, nblocks, at + 24).astype(int)
        assert block == 32768
        at += 24 + 8 * nblocks
        blocks = []
        for k, c in enumerate(sizes):
            blocks.append(zlib.decompress(raw[at:at + c]))
            at += c
            full = k < nblocks - 1 or last == 0
            assert len(blocks[-1]) == (block if full else last)
        ends.append(at)
        out[el.get("Name")] = (el.attrib, b"".join(blocks))
    assert raw[max(ends):] == b"\n</AppendedData>\n</VTKFile>\n"      # nothing between or after the arrays
    return out, root


def test_vtu_arrays_decompress_to_the_frame_exactly(tmp_path):
    from ncdtruss.io.vtkxml import write_vtu

    fr, n = deformed_frame()
    path = str(tmp_path / "s.vtu")
    size = write_vtu(path, fr.points, fr.cells, fr.point_data, fr.cell_data, fr.field_data)
    assert size == os.path.getsize(path)
    arrays, root = decode_vtu(path)
    assert arrays["Points"][1] == fr.points.tobytes()
    assert arrays["connectivity"][1] == fr.cells.astype(np.int64).tobytes()
    assert arrays["offsets"][1] == (2 * np.arange(1, len(fr.cells) + 1)).astype(np.int64).tobytes()
    assert arrays["types"][1] == np.full(len(fr.cells), 3, np.uint8).tobytes()
    for k, v in {**fr.point_data, **fr.cell_data}.items():
        attrib, data = arrays[k]
        assert data == v.tobytes(), k
        assert attrib["NumberOfComponents"] == str(v.shape[1] if v.ndim == 2 else 1)
    assert len(arrays["connectivity"][1]) > 2 * 32768           # several blocks, the last one partial
    # the arrays lie in the appended section in the reverse of their XML order (what
    # meshio's reader needs to find each by its offset; vtkxml.vtu_chunks)
    at = [int(el.get("offset")) for el in root.iter("DataArray") if el.get("format") == "appended"]
    assert at[-1] == 0 and all(a > b for a, b in zip(at, at[1:]))
    fd = {el.get("Name"): el.text for el in root.find("UnstructuredGrid/FieldData")}
    assert fd["load"] == "-0.0123456789012345" and fd["state"] == "7"
    # ... and what VTK (pyvista) and meshio read is the frame, bit for bit
    m = pv.read(path)
    assert np.array_equal(m.points, fr.points) and np.array_equal(m.cells_dict[pv.CellType.LINE], fr.cells)
    for k, v in fr.point_data.items():
        assert np.array_equal(m.point_data[k], v), k
    for k, v in fr.cell_data.items():
        assert np.array_equal(m.cell_data[k], v), k
    assert {k: m.field_data[k][0] for k in m.field_data.keys()} == fr.field_data
    import meshio

    mm = meshio.read(path)
    assert np.array_equal(mm.points, fr.points) and np.array_equal(mm.cells[0].data, fr.cells)
    assert np.array_equal(mm.cell_data["axial_force"][0].reshape(-1), fr.cell_data["axial_force"])
    assert mm.field_data["load"][0] == fr.field_data["load"]


def test_noise_is_stored_and_structure_compressed(tmp_path):
    """Random float64 (like a bond force's mantissas) does not shrink at zlib level 1 and is
    stored (level 0, zlib's stored blocks: 11 bytes per 32 kB block); integers of few
    values compress by orders of magnitude. Both come back exactly."""
    from ncdtruss.io.vtkxml import write_vtu

    rng = np.random.default_rng(0)
    noise, flags = rng.random(20000), rng.integers(0, 2, 20000).astype(np.int32)
    path = str(tmp_path / "n.vtu")
    write_vtu(path, np.zeros((20000, 3)), np.zeros((0, 2), np.int64), {"noise": noise, "flags": flags}, {})
    raw = open(path, "rb").read()
    arrays, root = decode_vtu(path)
    assert arrays["noise"][1] == noise.tobytes() and arrays["flags"][1] == flags.tobytes()
    data = raw.index(b"_", raw.index(b"<AppendedData")) + 1
    el = {e.get("Name"): e for e in root.iter("DataArray")}
    sizes = {}
    for k in ("noise", "flags"):
        at = data + int(el[k].get("offset"))
        nb = int(np.frombuffer(raw, np.uint64, 1, at)[0])
        sizes[k] = np.frombuffer(raw, np.uint64, nb, at + 24).astype(int)
    assert len(sizes["noise"]) == 5 and (sizes["noise"][:-1] == 32768 + 11).all()
    assert sizes["flags"].sum() < flags.nbytes / 6
    m = pv.read(path)
    assert m.n_cells == 0 and np.array_equal(m.point_data["noise"], noise)


def wchar():
    """Bytes this process has passed to write(2) and its kind, as the kernel counts them."""
    with open("/proc/self/io") as f:
        for line in f:
            if line.startswith("wchar:"):
                return int(line.split()[1])


def as_state(frame, k):
    from dataclasses import replace

    return replace(frame, state=k, time=float(k), field_data={**frame.field_data, "state": k})


@pytest.mark.skipif(not os.path.exists("/proc/self/io"), reason="needs Linux's /proc/self/io")
def test_a_state_costs_the_same_bytes_whatever_came_before(tmp_path):
    """300 states of one drawing: every add writes the state's file and one collection entry
    with the closing tags (the same number of bytes each time: the kernel's count of bytes
    written), and the collection parses after each add with every state so far."""
    from ncdtruss.io.series import PVD_TAIL, VtuSeries, XdmfSeries

    fr, _ = deformed_frame(8, 8)
    os.makedirs(tmp_path / "vtu")
    vtu, xdmf = VtuSeries(str(tmp_path)), XdmfSeries(str(tmp_path))
    cost = {"vtu": [], "xdmf": []}
    for k in range(100, 400):
        for name, sink in (("vtu", vtu), ("xdmf", xdmf)):
            before = wchar()
            sink.add(as_state(fr, k))
            cost[name].append(wchar() - before)
        if k % 50 == 0 or k == 399:
            ds = ET.parse(tmp_path / "network.pvd").getroot().findall("Collection/DataSet")
            assert [int(float(d.get("timestep"))) for d in ds] == list(range(100, k + 1))
            grids = ET.parse(tmp_path / "network.xdmf").getroot().findall("Domain/Grid/Grid")
            assert len(grids) == k - 99
    entry = len('<DataSet timestep="100.0" group="" part="0" file="vtu/network_000100.vtu"/>\n')
    vtu_bytes = os.path.getsize(tmp_path / "vtu" / "network_000200.vtu")
    assert set(cost["vtu"][1:]) == {vtu_bytes + entry + len(PVD_TAIL)}    # the first one also wrote the head
    # the HDF5 file's own bookkeeping grows slowly with its groups (HDF5's B-trees); the
    # XDMF text rewritten whole would be ~1000 kB per add by the end, not ~40 kB
    c = np.array(cost["xdmf"])
    assert np.median(c[-50:]) < 1.25 * np.median(c[:50])
    read = read_xdmf(str(tmp_path / "network.xdmf"))
    assert sorted(read) == list(range(100, 400))
    assert np.array_equal(read[399].points, fr.points)


def test_collection_entry_and_tail_overwrite_only_the_tail(tmp_path):
    from ncdtruss.io.series import Collection

    c = Collection(str(tmp_path / "c.xml"), "<a>\n", "</a>\n")
    assert c.add("<b k='1'/>") == len("<b k='1'/>\n</a>\n")
    c.add("<b k='2'/>")
    assert (tmp_path / "c.xml").read_text() == "<a>\n<b k='1'/>\n<b k='2'/>\n</a>\n"
    c.reset(["<b k='1'/>"])                      # a restart keeps the entries before it
    c.add("<b k='3'/>")
    assert (tmp_path / "c.xml").read_text() == "<a>\n<b k='1'/>\n<b k='3'/>\n</a>\n"


class FakeRanks:
    """Rank ``rank`` of ``size`` in one process (the barrier is the caller's order)."""

    def __init__(self, rank, size):
        self.rank, self.size = rank, size

    def barrier(self):
        pass


def test_pieces_put_back_together_are_the_serial_state(tmp_path):
    """A state written in 3 pieces (as 3 ranks would: the others first, rank 0 last, which
    writes the .pvtu): each piece holds its particles and the bonds whose first particle
    it owns; VTK reads the .pvtu as the union, and Series.read / read_state put it back
    into the serial layout, bit for bit."""
    from ncdtruss.io.mesh import read_state
    from ncdtruss.io.series import Series, VtuSeries, piece_range

    whole, n = deformed_frame()
    os.makedirs(tmp_path / "vtu")
    for rank in (1, 2, 0):
        piece, _ = deformed_frame(part=piece_range(n, rank, 3))
        lo, hi = piece_range(n, rank, 3)
        assert np.array_equal(piece.point_ids[piece.owned & (piece.point_ids < n)], np.arange(lo, hi))
        assert ((piece.cell_data["bond_i"] >= lo) & (piece.cell_data["bond_i"] < hi)).all()
        VtuSeries(str(tmp_path), FakeRanks(rank, 3)).add(piece)
    pieces = [f"network_000007_p{k}.vtu" for k in range(3)]
    assert sorted(os.listdir(tmp_path / "vtu")) == ["network_000007.pvtu"] + pieces
    union = pv.read(str(tmp_path / "vtu" / "network_000007.pvtu"))
    own = np.asarray(union.point_data["vtkGhostType"]) == 0
    gid = np.asarray(union.point_data["global_point_id"])
    assert own.sum() == len(whole.points) and np.array_equal(np.sort(gid[own]), np.arange(len(whole.points)))
    assert np.array_equal(np.asarray(union.points), whole.points[gid])     # copies sit where the particle is
    assert union.n_cells == len(whole.cells) and union.field_data["load"][0] == whole.field_data["load"]
    mesh = Series(str(tmp_path / "network.pvd")).read(7)
    assert np.array_equal(mesh.points, whole.points)
    assert np.array_equal(mesh.cells_dict[pv.CellType.LINE], whole.cells)
    assert set(mesh.point_data.keys()) == set(whole.point_data) and set(mesh.cell_data.keys()) == set(whole.cell_data)
    for k, v in {**whole.point_data, **whole.cell_data}.items():
        got = mesh.point_data[k] if k in whole.point_data else mesh.cell_data[k]
        assert np.array_equal(got, v) and np.asarray(got).dtype == v.dtype, k
    net = read_state(str(tmp_path), 7)
    keys = pair_keys(net.i, net.j, net.shift, n)
    cd = whole.cell_data
    assert np.array_equal(np.sort(keys), np.unique(pair_keys(cd["bond_i"], cd["bond_j"], cd["bond_shift"], n)))
    assert np.array_equal(net.positions, whole.points[:n, :2]) and net.period == whole.field_data["L"]


def _series_bytes(out):
    files = [os.path.join(out, f) for f in ("network.pvd", "network.xdmf", "network.h5")]
    files += [os.path.join(out, "vtu", f) for f in os.listdir(os.path.join(out, "vtu"))]
    return sum(os.path.getsize(f) for f in files if os.path.exists(f))


def _estimate(cfg, res, formats):
    import math

    from ncdtruss.budget import estimate_events
    from ncdtruss.io.series import estimate_size

    cfg.output.write = list(formats)
    b = res.summary["initial_bonds"]
    return estimate_size(cfg, res.specimen.n, b, estimate_events(cfg, b, math.sqrt(2.0)))


def test_the_size_estimate_is_the_size_written(full, tmp_path):
    """estimate_size (printed by ncdtruss run before a series of > 100 MB, with the same
    events estimate) against the bytes written: the module's run (6 x 6, both formats) and
    a 16 x 16 run with 10 increments, whose states are mostly the event scheme's."""
    out, res, spy, writer = full
    states, per_state, total = _estimate(config(), res, ["vtu", "xdmf"])
    real = _series_bytes(out)
    assert 1 / 1.25 < states / len(writer.written) < 1.25
    assert 1 / 1.25 < per_state / (real / len(writer.written)) < 1.25
    assert 1 / 1.5 < total / real < 1.5
    vtu = sum(os.path.getsize(os.path.join(out, "vtu", f)) for f in os.listdir(os.path.join(out, "vtu")))
    assert 1 / 1.25 < _estimate(config(), res, ["vtu"])[1] / (vtu / len(writer.written)) < 1.25
    cfg = small_config(nx=16, ny=16)
    cfg.load.increments = 10
    big = SeriesWriter(str(tmp_path), ("vtu",))
    res = run(cfg, observers=[big])
    states, per_state, total = _estimate(cfg, res, ["vtu"])
    assert len(big.written) > 5 * 21                       # mostly event states, not the 21 of the grid
    real = _series_bytes(str(tmp_path))
    assert 1 / 1.1 < per_state / (real / len(big.written)) < 1.1
    assert 1 / 1.5 < total / real < 1.5


def test_the_size_estimate_counts_the_states_of_a_strain_controlled_run(tmp_path):
    """Under strain control the event scheme records more states per event than under
    stress control (an avalanche at every step): the estimate's state count (0.36 states
    per estimated event beyond the output grid; 0.14 under stress control) is within
    1.5 x of the states a strain-controlled run writes."""
    cfg = small_config(nx=10, ny=10)
    cfg.load.control, cfg.load.increments = "strain", 10
    writer = SeriesWriter(str(tmp_path), ("vtu",))
    res = run(cfg, observers=[writer])
    states = _estimate(cfg, res, ["vtu"])[0]
    assert len(writer.written) > 5 * 21                   # mostly event states, not the 21 of the grid
    assert 1 / 1.5 < states / len(writer.written) < 1.5, (states, len(writer.written))
