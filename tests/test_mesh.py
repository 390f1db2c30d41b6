"""Networks from and to mesh files (ncdtruss.io.mesh): meshio's formats, ncdtruss's own time
series read back as networks, every bad file, ``ncdtruss export``, and random networks."""
import os
import shutil
import subprocess
import sys
import warnings

import meshio
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from ncdtruss.bonds import pair_keys, pairs_within
from ncdtruss.cli import main as cli_main
from ncdtruss.errors import InputError
from ncdtruss.io.files import read_records
from ncdtruss.io.mesh import network_from_mesh, read_network, read_state, write_network

ARRAYS = ("positions", "i", "j", "shift", "d0", "bottom", "top")


def assert_same(a, b, fields=True):
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.period == b.period
    if fields:
        for what in ("point_data", "cell_data"):
            da, db = getattr(a, what), getattr(b, what)
            assert sorted(da) == sorted(db), what
            for k in da:
                np.testing.assert_array_equal(np.asarray(da[k], float), np.asarray(db[k], float), err_msg=k)


def lattice(nx=6, ny=4, radius=1.05, seed=1):
    """A triangular lattice, periodic in x (L = nx), with seam bonds, rest lengths that
    are not the lengths, and a vector and a scalar field."""
    rng = np.random.default_rng(seed)
    j, i = np.divmod(np.arange(nx * ny), nx)
    x = np.column_stack([i + 0.25 + 0.5 * (j % 2), j * np.sqrt(3) / 2])
    bi, bj, bs, d = pairs_within(x, float(nx), radius)
    return dict(positions=x, period=float(nx), i=bi, j=bj, shift=bs, d0=d * rng.uniform(0.95, 1.05, len(d)),
                point_data={"u": rng.normal(size=(len(x), 2))}, cell_data={"force": rng.normal(size=len(d))},
                bottom=np.flatnonzero(j == 0), top=np.flatnonzero(j == ny - 1))


def write(path, net, **kw):
    return write_network(path, net["positions"], net["period"], net["i"], net["j"], net["shift"], net["d0"],
                         net["point_data"], net["cell_data"], bottom=net["bottom"], top=net["top"], **kw)


# -- (a) one network, every format ----------------------------------------------------------------

@pytest.mark.parametrize("name,fmt", [("net.vtu", None), ("net.xdmf", None), ("net.msh", None),
                                      ("net41.msh", "gmsh"), ("net.vtk", None)])
def test_formats_read_back_identical(tmp_path, name, fmt):
    net = lattice()
    b, seam = len(net["i"]), int((net["shift"] != 0).sum())
    assert seam >= 4 and b > 40                              # the seam is exercised
    path = write(tmp_path / name, net, file_format=fmt)
    got = read_network(path)
    for k in ("positions", "i", "j", "shift", "d0", "bottom", "top"):
        np.testing.assert_array_equal(getattr(got, k), net[k], err_msg=k)
    assert got.period == 6.0 and got.rows == "boundary"
    np.testing.assert_array_equal(got.point_data["u"], np.column_stack([net["point_data"]["u"], np.zeros(24)]))
    np.testing.assert_array_equal(got.cell_data["force"], net["cell_data"]["force"])
    # the file itself: io/series.py's layout, seam bonds as two image segments
    m = meshio.read(path) if not path.endswith(".msh") else meshio.read(path, file_format="gmsh")
    assert len(m.points) == 24 + 2 * seam
    assert sum(len(c.data) for c in m.cells) == b + seam
    pts, cells = m.points, np.concatenate([c.data for c in m.cells])
    seg = np.hypot(*(pts[cells[:, 1], :2] - pts[cells[:, 0], :2]).T)
    assert seg.max() < 1.05 + 1e-12                          # no line spans the specimen


def test_formats_agree_with_each_other(tmp_path):
    net = lattice(nx=7, ny=5, radius=1.4, seed=4)
    nets = [read_network(write(tmp_path / f"n.{ext}", net)) for ext in ("vtu", "xdmf", "msh")]
    for other in nets[1:]:
        assert_same(nets[0], other)
    assert nets[0].keys().tolist() == pair_keys(net["i"], net["j"], net["shift"], 35).tolist()


def test_vtu_keeps_field_data_seen_by_vtk(tmp_path):
    net = lattice()
    path = write(tmp_path / "f.vtu", net)
    write_network(path, net["positions"], 6.0, net["i"], net["j"], net["shift"], net["d0"],
                  field_data={"state": 7, "load": -0.25})
    got = read_network(path)
    assert got.field_data == {"state": 7, "load": -0.25, "L": 6.0}
    assert got.rows == "tolerance"                           # no rows given: lowest / highest y
    np.testing.assert_array_equal(got.bottom, net["bottom"])
    np.testing.assert_array_equal(got.top, net["top"])
    pv = pytest.importorskip("pyvista")                      # VTK's own reader sees the field data
    m = pv.read(path)
    assert m.n_cells == len(net["i"]) + int((net["shift"] != 0).sum())
    assert float(m.field_data["L"][0]) == 6.0 and int(m.field_data["state"][0]) == 7


def test_foreign_mesh_minimum_image_and_stress_free(tmp_path):
    """Points + plain lines (seam bonds drawn across the specimen), no data: the shift by the
    minimum image, d0 = length, rows by the tolerance, the period from the argument."""
    net = lattice()
    x = net["positions"]
    pts = np.column_stack([x, np.zeros(len(x))])
    cells = np.column_stack([net["j"], net["i"]])             # reversed node order on purpose
    meshio.write(tmp_path / "plain.vtu", meshio.Mesh(pts, [("line", cells)]))
    got = read_network(tmp_path / "plain.vtu", period=6.0)
    np.testing.assert_array_equal(got.i, net["i"])
    np.testing.assert_array_equal(got.j, net["j"])
    np.testing.assert_array_equal(got.shift, net["shift"])
    r = x[net["j"]] - x[net["i"]]
    r[:, 0] += 6.0 * net["shift"]
    np.testing.assert_allclose(got.d0, np.hypot(*r.T), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(got.bottom, net["bottom"])
    np.testing.assert_array_equal(got.top, net["top"])
    assert got.rows == "tolerance"


def test_gmsh_file_with_other_elements_and_line3(tmp_path):
    """A hand-written Gmsh 2.2 file: lines, a line3, a vertex and a triangle (ignored with a
    warning); the line3's middle node is not a particle; node 7, only in the triangle, is a
    point in no bond; the line 1-6 is 2.5 long in x and wraps (L = 3)."""
    text = """$MeshFormat
2.2 0 8
$EndMeshFormat
$Nodes
7
1 0 0 0
2 1 0 0
3 0.5 1 0
4 1.5 1 0
5 1.25 0.5 0
6 2.5 0 0
7 0.5 -0.5 0
$EndNodes
$Elements
8
1 15 2 0 1 1
2 1 2 0 1 1 2
3 1 2 0 1 1 3
4 1 2 0 1 2 3
5 8 2 0 1 2 4 5
6 1 2 0 1 3 4
7 1 2 0 1 1 6
8 2 2 0 1 1 2 7
$EndElements
"""
    path = tmp_path / "user.msh"
    path.write_text(text)
    with pytest.warns(UserWarning, match=r"ignored 1 vertex, 1 triangle"):
        with pytest.raises(InputError, match=r"user\.msh: point 6 is in no bond"):
            read_network(path, period=3.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        got = read_network(path, period=3.0, isolated="keep")
    assert got.n == 6                                        # node 5 (a line3 middle) dropped
    np.testing.assert_array_equal(got.point_ids, [0, 1, 2, 3, 5, 6])
    assert list(zip(got.i, got.j, got.shift)) == [(0, 1, 0), (0, 2, 0), (1, 2, 0), (1, 3, 0), (2, 3, 0),
                                                  (0, 4, -1)]
    assert got.d0[5] == pytest.approx(0.5)                   # node 6 at x = 2.5 is 0.5 left of node 1


# -- a real run ---------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-m", "ncdtruss", "run", "-q", "--write", "vtu,xdmf",
                        "--set", "load.increments=10", "-o", str(out)], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    return str(out)


def series_files(run_dir):
    import xml.etree.ElementTree as ET

    root = ET.parse(os.path.join(run_dir, "network.pvd")).getroot()
    return {int(round(float(d.get("timestep")))): os.path.join(run_dir, d.get("file")) for d in root.iter("DataSet")}


def test_run_state_reads_back_as_its_bond_set(run_dir):
    """(b) every written state: bond count = records' bonds, keys = the series' bond_i/j/shift of
    the first b cells (the non-duplicate ones), positions = the series' particle points."""
    rec = read_records(run_dir)
    files = series_files(run_dir)
    assert sorted(files) == list(rec["state"])
    seams, keysets = [], set()
    for k, f in files.items():
        net = read_network(f)
        m = meshio.read(f)
        b = int(rec["bonds"][k])
        assert len(net) == b
        cd = {name: np.asarray(m.cell_data[name][0]).ravel() for name in ("bond_i", "bond_j", "bond_shift", "d0")}
        np.testing.assert_array_equal(net.i, cd["bond_i"][:b])
        np.testing.assert_array_equal(net.j, cd["bond_j"][:b])
        np.testing.assert_array_equal(net.shift, cd["bond_shift"][:b])
        np.testing.assert_array_equal(net.d0, cd["d0"][:b])
        n = net.n
        assert n == int((np.asarray(m.point_data["ghost"]).ravel() == 0).sum())
        np.testing.assert_array_equal(net.positions, m.points[:n, :2])
        assert net.period == rec["L"][k]
        assert net.field_data["state"] == k
        boundary = np.asarray(m.point_data["boundary"]).ravel()[:n]
        np.testing.assert_array_equal(np.sort(net.bottom), np.flatnonzero(boundary == 1))
        np.testing.assert_array_equal(np.sort(net.top), np.flatnonzero(boundary == 2))
        assert len(net.bonds()) == b and net.bonds().born.shape == (b,)
        seams.append(int((net.shift != 0).sum()))
        keysets.add(tuple(net.keys()))
    assert max(seams) > 0 and len(keysets) > 1               # seam bonds, and the bond set changed


def test_meshio_reads_every_series_state_like_the_records(run_dir):
    """(c) meshio as a second reader of the series: cells = bonds + seam bonds, ghost points
    at their particles' images, field data and the height equal to the records."""
    rec = read_records(run_dir)
    for k, f in series_files(run_dir).items():
        m = meshio.read(f)
        assert [c.type for c in m.cells] == ["line"]
        cells = m.cells[0].data
        cd = {name: np.asarray(m.cell_data[name][0]).ravel() for name in ("bond_i", "bond_j", "bond_shift")}
        b = int(rec["bonds"][k])
        seam = int((cd["bond_shift"][:b] != 0).sum())
        assert len(cells) == b + seam
        assert len(np.unique(pair_keys(cd["bond_i"], cd["bond_j"], cd["bond_shift"], 10 ** 6))) == b
        ghost = np.asarray(m.point_data["ghost"]).ravel()
        n = int((ghost == 0).sum())
        assert len(m.points) == n + 2 * seam and (ghost[:n] == 0).all()
        L = float(m.field_data["L"][0])
        assert L == rec["L"][k] and int(m.field_data["state"][0]) == k
        for key in ("load", "sigma22", "eps11", "eps22"):
            assert float(m.field_data[key][0]) == rec[key][k], key
        pid = np.asarray(m.point_data["particle_id"]).ravel()
        np.testing.assert_allclose(m.points[n:, 0], m.points[pid[n:], 0] + ghost[n:] * L, rtol=0, atol=1e-12)
        # every segment has its bond's true length
        x = m.points[:, :2]
        seg = np.hypot(*(x[cells[:, 1]] - x[cells[:, 0]]).T)
        r = x[cd["bond_j"]] - x[cd["bond_i"]]
        r[:, 0] += cd["bond_shift"] * L
        np.testing.assert_allclose(seg, np.hypot(*r.T), rtol=1e-13)
        boundary = np.asarray(m.point_data["boundary"]).ravel()[:n]
        H = x[:n][boundary == 2, 1].mean() - x[:n][boundary == 1, 1].mean()
        assert H == pytest.approx(rec["H"][k], rel=1e-13)


def test_xdmf_only_run_exports_the_same_state(run_dir, tmp_path):
    xdmf_only = tmp_path / "xdmf_only"
    shutil.copytree(run_dir, xdmf_only, ignore=shutil.ignore_patterns("network.pvd", "vtu"))
    for state in ("first", 4, "last"):
        assert_same(read_state(xdmf_only, state), read_state(run_dir, state))
    assert read_state(xdmf_only, "last").field_data == read_state(run_dir, "last").field_data


def test_exported_vtu_is_the_series_file(run_dir, tmp_path):
    """A state exported to .vtu has the series' points, cells and every field (plus 'period')."""
    f = series_files(run_dir)[6]
    assert cli_main(["export", run_dir, "--state", "6", "-o", str(tmp_path / "s6.vtu")]) == 0
    a, b = meshio.read(f), meshio.read(tmp_path / "s6.vtu")
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.cells[0].data, b.cells[0].data)
    for k in a.point_data:
        np.testing.assert_array_equal(np.asarray(a.point_data[k]).ravel(), np.asarray(b.point_data[k]).ravel(), k)
    for k in a.cell_data:
        np.testing.assert_array_equal(np.asarray(a.cell_data[k][0]).ravel(), np.asarray(b.cell_data[k][0]).ravel(), k)
    assert set(b.cell_data) - set(a.cell_data) == {"period"}
    assert {k: float(v[0]) for k, v in b.field_data.items()} == {k: float(v[0]) for k, v in a.field_data.items()}


# -- (e) the CLI ----------------------------------------------------------------------------------------

def test_cli_export_msh_and_vtu(run_dir, tmp_path, capsys):
    msh, vtu = str(tmp_path / "s.msh"), str(tmp_path / "s.vtu")
    assert cli_main(["export", run_dir, "--state", "4", "-o", msh]) == 0
    assert cli_main(["export", run_dir, "--state", "4", "-o", vtu]) == 0
    assert capsys.readouterr().out.split() == [msh, vtu]
    with open(msh, "rb") as fh:
        assert fh.read(20).startswith(b"$MeshFormat\n2.2")
    src = read_network(series_files(run_dir)[4])
    a, b = read_network(msh), read_network(vtu)
    assert_same(a, src)
    assert_same(b, src)
    assert len(a) == read_records(run_dir)["bonds"][4]
    assert cli_main(["export", run_dir, "-o", str(tmp_path / "last.msh")]) == 0
    assert_same(read_network(tmp_path / "last.msh"), read_state(run_dir, "last"))


@pytest.mark.parametrize("argv,needle", [
    (["--state", "99999"], r"state 99999 is not in the series \(it has states 0-{last}\)"),
    (["--state", "middle"], r"state 'middle': expected 'last', 'first' or a state index"),
    (["-o", "{tmp}/x.foo"], r"x\.foo: unknown mesh file extension '\.foo'; meshio writes .*\.msh.*\.vtu"),
    (["--format", "nosuch", "-o", "{tmp}/x.vtu"], r"x\.vtu: file_format 'nosuch' is not a format meshio writes: Unknown format 'nosuch'\. Pick one of .*'gmsh22'.*'vtu'"),
    (["-o", "{tmp}/x.stl"], r"x\.stl: the format 'stl' cannot hold this network: .*write \.vtu, \.vtk, \.xdmf or \.msh"),
    (["run_dir={tmp}"], r"the run wrote no time series .*--write vtu"),
    (["run_dir={tmp}/absent"], r"absent: no such run directory"),
])
def test_cli_bad_input_is_one_line_and_exit_2(run_dir, tmp_path, capsys, argv, needle):
    import re

    args = {"run_dir": run_dir, "--state": "last", "-o": str(tmp_path / "out.msh")}
    extra = []
    for a in argv:
        a = a.replace("{tmp}", str(tmp_path))
        if a.startswith("run_dir="):
            args["run_dir"] = a[8:]
        else:
            extra.append(a)
    for k in range(0, len(extra), 2):
        args[extra[k]] = extra[k + 1]
    cmd = ["export", args.pop("run_dir")] + [t for kv in args.items() for t in kv]
    assert cli_main(cmd) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("ncdtruss: error: ")
    needle = needle.replace("{last}", str(int(read_records(run_dir)["state"][-1])))
    assert re.search(needle, err), err
    assert not os.path.exists(tmp_path / "out.msh") and not os.path.exists(tmp_path / "x.stl")


def test_series_collection_is_not_a_network_but_says_how(run_dir):
    for name in ("network.pvd", "network.xdmf"):
        with pytest.raises(InputError, match=r"read_state\(RUN_DIR, state\).*ncdtruss export RUN_DIR --state K"):
            read_network(os.path.join(run_dir, name))


# -- (d) bad files ----------------------------------------------------------------------------------------

P = [[0, 0, 0], [1, 0, 0], [0.5, 0.9, 0], [1.5, 0.9, 0]]
C = [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]]


def vtu(tmp_path, points=P, cells=C, point_data=None, cell_data=None, name="bad.vtu", types="line"):
    path = str(tmp_path / name)
    cd = {k: [np.asarray(v)] for k, v in (cell_data or {}).items()}
    meshio.write(path, meshio.Mesh(np.asarray(points, float), [(types, np.asarray(cells))],
                                   point_data={k: np.asarray(v) for k, v in (point_data or {}).items()},
                                   cell_data=cd))
    return path


def moved(k, xyz):
    p = [list(r) for r in P]
    p[k] = xyz
    return p


BAD = {
    "not meshio": (lambda t: _text(t, "bad.vtu", "hello"), {}, r"meshio could not read it as vtu"),
    "extension": (lambda t: _text(t, "bad.foo", "x"), {}, r"unknown extension '\.foo'\); meshio reads .*\.msh"),
    "absent": (lambda t: str(t / "absent.vtu"), {}, r"no such mesh file"),
    "no lines": (lambda t: vtu(t, cells=[[0, 1, 2]], types="triangle"), {},
                 r"no line cells \(bonds\): it has 1 triangle cells"),
    "missing point": (lambda t: vtu(t, cells=C + [[3, 9]]), {},
                      r"cell 5 joins points 3 and 9, but the file has points 0\.\.3 only \(a bond to a missing point\)"),
    "self": (lambda t: vtu(t, cells=C + [[2, 2]]), {}, r"cell 5 joins point 2 to itself"),
    "zero length": (lambda t: vtu(t, points=moved(3, [0.5, 0.9, 0])), {},
                    r"cell 4 joins points 2 and 3, which sit at the same place \(a zero-length bond\)"),
    "duplicate": (lambda t: vtu(t, cells=C + [[2, 1]]), {},
                  r"cells 2 and 5 are the same bond \(i, j, shift\) = \(1, 2, 0\) \(duplicate bonds\)"),
    "isolated": (lambda t: vtu(t, points=P + [[3, 3, 0]]), {}, r"point 4 is in no bond"),
    "z": (lambda t: vtu(t, points=moved(1, [1, 0, 0.5])), {}, r"point 1 has z = 0\.5; a network is 2D"),
    "non-finite": (lambda t: vtu(t, points=moved(2, [np.nan, 0.9, 0])), {},
                   r"point 2 has a non-finite coordinate"),
    "no period": (lambda t: vtu(t), {"period": None}, r"no period: .*read_network\(path, period=L\)"),
    "long bond": (lambda t: vtu(t, points=moved(2, [0.5, 2.5, 0])), {},
                  r"cell 1: bond \(0, 2, shift 0\) is 2\.5495\d* long, not below L/2 = 2 \(L = 4 from the period argument\)"),
    "no bottom": (lambda t: vtu(t, point_data={"boundary": np.array([0, 0, 2, 2], np.int32)}), {},
                  r"no bottom row: point data 'boundary' marks no particle 1"),
    "no top": (lambda t: vtu(t, point_data={"boundary": np.array([1, 1, 0, 0], np.int32)}), {},
               r"no top row: point data 'boundary' marks no particle 2"),
    "one row": (lambda t: vtu(t, points=[[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], cells=[[0, 1], [1, 2], [2, 3]]),
                {"period": 8.0}, r"no separate bottom and top rows"),
    "boundary value": (lambda t: vtu(t, point_data={"boundary": np.array([1, 1, 5, 2], np.int32)}), {},
                       r"point 2 has boundary = 5; allowed: 0 \(none\), 1 \(bottom"),
    "shift value": (lambda t: vtu(t, cell_data={"shift": np.array([0, 0, 2, 0, 0])}), {},
                    r"cell 2: bond \(1, 2\) would have shift 2; allowed: -1, 0, 1"),
    "ghost value": (lambda t: vtu(t, point_data={"ghost": np.array([0, 0, 2, 0])}), {},
                    r"point 2 has ghost = 2; allowed: 0"),
    "ghost of nothing": (lambda t: vtu(t, points=P + [[9, 9, 0]], cells=C + [[0, 4]],
                                       point_data={"ghost": np.array([0, 0, 0, 0, 1])}), {},
                         r"point 4 is a ghost \(ghost = 1\) but no particle sits at its image"),
    "d0": (lambda t: vtu(t, cell_data={"d0": np.array([1, 1, -1.0, 1, 1])}), {},
           r"cell 2 has d0 = -1\.0; a rest length must be a positive number"),
    "bond_i": (lambda t: vtu(t, cell_data={"bond_i": np.array([0, 0, 1, 1, 1]), "bond_j": np.array([1, 2, 2, 3, 3])}),
               {}, r"cell 4: cell data bond_i, bond_j = \(1, 3\) but the cell joins particles 2 and 3"),
}


def _text(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_file_one_clear_error(tmp_path, case, capsys):
    make, kw, needle = BAD[case]
    path = make(tmp_path)
    kw = {"period": 4.0, **kw}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(InputError, match=needle) as e:
            read_network(path, **kw)
    msg = str(e.value)
    assert msg.startswith(path + ": ") and "\n" not in msg
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""                    # meshio's own complaints are not printed


def test_good_base_file_reads(tmp_path):
    """The base of the bad-file cases is a valid network (each case breaks one thing)."""
    got = read_network(vtu(tmp_path), period=4.0)
    assert len(got) == 5 and got.n == 4
    assert got.bottom.tolist() == [0, 1] and got.top.tolist() == [2, 3]


# -- (f) random periodic networks -------------------------------------------------------------------------

@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2 ** 32 - 1), n=st.integers(4, 30), L=st.floats(3.0, 9.0), H=st.floats(1.0, 6.0),
       frac=st.floats(0.2, 0.95))
def test_random_networks_survive_write_read(tmp_path, seed, n, L, H, frac):
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(0, L, n), rng.uniform(0, H, n)])
    i, j, s, d = pairs_within(x, L, frac * L / 2)
    assume(len(i) > 0 and d.min() > 1e-9)
    d0 = d * rng.uniform(0.9, 1.1, len(d))
    order = np.argsort(x[:, 1], kind="stable")
    bottom, top = np.sort(order[:2]), np.sort(order[-2:])
    net = dict(positions=x, period=L, i=i, j=j, shift=s, d0=d0, point_data={"f": rng.normal(size=n)},
               cell_data={"g": rng.normal(size=(len(i), 3))}, bottom=bottom, top=top)
    for ext in ("vtu", "msh"):
        got = read_network(write(tmp_path / f"r.{ext}", net))
        for k in ("positions", "i", "j", "shift", "d0"):
            np.testing.assert_array_equal(getattr(got, k), net[k], err_msg=k)
        np.testing.assert_array_equal(np.sort(got.bottom), bottom)
        np.testing.assert_array_equal(np.sort(got.top), top)
        assert got.period == L
        np.testing.assert_array_equal(got.point_data["f"], net["point_data"]["f"])
        np.testing.assert_array_equal(got.cell_data["g"], net["cell_data"]["g"])


def test_network_from_mesh_in_memory_and_bonds():
    net = lattice()
    m = meshio.Mesh(np.column_stack([net["positions"], np.zeros(24)]), [("line", np.column_stack([net["i"], net["j"]]))],
                    cell_data={"shift": [net["shift"]], "d0": [net["d0"]]})
    got = network_from_mesh(m, 6.0, name="memory")
    bonds = got.bonds()
    np.testing.assert_array_equal(bonds.shift, net["shift"])
    np.testing.assert_array_equal(bonds.d0, net["d0"])
    assert (bonds.born == 0).all() and len(bonds) == len(net["i"])
