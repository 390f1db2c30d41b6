"""`ncdtruss run --write`, `ncdtruss render` and `ncdtruss plot` end to end.

Pictures are checked by pixel statistics: the requested size, many distinct colours,
a reasonable share of non-background pixels, and the highlight colours where the run
had events.
"""
import os
import subprocess
import sys

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")
iio = pytest.importorskip("imageio.v3")

from ncdtruss.cli import main  # noqa: E402
from ncdtruss.io.files import read_records, read_table  # noqa: E402
from ncdtruss.bonds import pair_keys  # noqa: E402
from ncdtruss.io import render as rendering  # noqa: E402
from ncdtruss.io.render import (ATTACHED_COLOR, BOUNDARY_COLOR, DETACHED_COLOR, bond_changes,  # noqa: E402
                                detached_segments, drawn_points, layout, scale_bar_length, select_states)
from ncdtruss.io.series import open_series  # noqa: E402
from ncdtruss.errors import InputError  # noqa: E402


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "ncdtruss", *args], capture_output=True, text=True)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "run"
    p = run_cli("run", "--set", "specimen.nx=6", "--set", "specimen.ny=6", "--set", "load.increments=20",
                "--write", "vtu,xdmf", "--every", "3", "--topology-changes", "-o", str(out), "-q")
    assert p.returncode == 0, p.stderr
    return out


def rgb(hexcolor):
    return np.array([int(hexcolor[k:k + 2], 16) for k in (1, 3, 5)])


def near(img, color, tol=40):
    return (np.abs(img[..., :3].astype(int) - rgb(color)).max(axis=-1) < tol).sum()


def picture_stats(path):
    img = iio.imread(path)[..., :3]
    flat = img.reshape(-1, 3)
    colours = len(np.unique(flat, axis=0))
    background = (flat == 255).all(axis=1).mean()
    return img, colours, 1.0 - background


def test_cli_run_writes_the_series_it_was_asked_for(run_dir):
    rec = read_records(str(run_dir))
    ev = read_table(str(run_dir / "events.csv"))
    last = int(rec["state"][-1])
    changed = set((np.unique(ev["state"]) + 1).tolist()) - {last + 1}
    expected = sorted({s for s in rec["state"] if s % 3 == 0} | {last} | changed)
    r = pv.PVDReader(str(run_dir / "network.pvd"))
    assert [int(t) for t in r.time_values] == expected
    x = pv.XdmfReader(str(run_dir / "network.xdmf"))
    assert [int(t) for t in x.time_values] == expected
    assert len(os.listdir(run_dir / "vtu")) == len(expected)


def test_render_pngs_have_the_size_and_show_the_network(run_dir, tmp_path):
    ev = read_table(str(run_dir / "events.csv"))
    rec = read_records(str(run_dir))
    # a written state right after an update with both kinds of event, if any, else any event
    both = [s for s in np.unique(ev["state"]) if {"attach", "detach"} <= set(ev["kind"][ev["state"] == s])
            and s + 1 <= rec["state"][-1]]
    s = int((both or list(np.unique(ev["state"])))[0]) + 1
    assert main(["render", str(run_dir), "--states", f"0,{s},last", "--size", "480x360", "-o", str(tmp_path)]) == 0
    files = sorted(os.listdir(tmp_path))
    assert files == sorted({f"state_{k:06d}_force.png" for k in (0, s, int(rec["state"][-1]))})
    for f in files:
        img, colours, ink = picture_stats(tmp_path / f)
        assert img.shape == (360, 480, 3)
        assert colours > 50
        assert 0.05 < ink < 0.8
    img = iio.imread(tmp_path / f"state_{s:06d}_force.png")
    kinds = set(ev["kind"][ev["state"] == s - 1])
    if "attach" in kinds:
        assert near(img, ATTACHED_COLOR) > 30
    if "detach" in kinds:
        assert near(img, DETACHED_COLOR) > 10
    # compressive bonds are blue, tensile ones red (coolwarm)
    px = img[..., :3].astype(int).reshape(-1, 3)
    assert ((px[:, 2] - px[:, 0]) > 80).sum() > 200
    assert ((px[:, 0] - px[:, 2]) > 60).sum() > 50


def test_render_gif_other_colours_and_xdmf(run_dir, tmp_path):
    os.rename(run_dir / "network.pvd", run_dir / "network.pvd.off")     # only the XDMF left
    try:
        assert main(["render", str(run_dir), "--states", "all:4", "--color", "age", "--gif",
                     "--size", "320x240", "-o", str(tmp_path)]) == 0
    finally:
        os.rename(run_dir / "network.pvd.off", run_dir / "network.pvd")
    pngs = [f for f in os.listdir(tmp_path) if f.endswith(".png")]
    frames = iio.imread(tmp_path / "network_age.gif")
    assert frames.shape[0] == len(pngs) >= 3 and frames.shape[1:3] == (240, 320)
    assert len(np.unique(frames[-1].reshape(-1, frames.shape[-1]), axis=0)) > 20
    assert main(["render", str(run_dir), "--color", "strain", "--size", "300x300", "-o", str(tmp_path)]) == 0
    img, colours, ink = picture_stats(next(tmp_path.glob("state_*_strain.png")))
    assert img.shape == (300, 300, 3) and colours > 30 and ink > 0.05


def test_render_and_plot_errors_are_one_clear_line(run_dir, tmp_path, capsys):
    assert main(["render", str(tmp_path)]) == 2
    assert "--write vtu" in capsys.readouterr().err
    assert main(["render", str(run_dir), "--states", "9999"]) == 2
    assert "not in the series" in capsys.readouterr().err
    assert main(["render", str(run_dir), "--size", "big"]) == 2
    assert "WIDTHxHEIGHT" in capsys.readouterr().err
    assert main(["plot", str(tmp_path)]) == 2
    assert "records.csv" in capsys.readouterr().err
    with pytest.raises(InputError):
        select_states("all:0", [0, 1])
    assert select_states("first,2-5,last", [0, 2, 4, 6]) == [0, 2, 4, 6]
    assert select_states("all:2", [0, 3, 6, 9, 12]) == [0, 6, 12]


def test_plot_writes_its_figures(run_dir, tmp_path):
    assert main(["plot", str(run_dir), "-o", str(tmp_path), "--dpi", "60"]) == 0
    assert sorted(os.listdir(tmp_path)) == ["bonds.png", "energy.png", "stress_strain.png"]
    for f in os.listdir(tmp_path):
        img, colours, _ = picture_stats(tmp_path / f)
        ink = (img.min(axis=-1) < 200).mean()          # lines and text, not the light branch shading
        assert colours > 20 and 0.02 < ink < 0.6
    assert iio.imread(tmp_path / "stress_strain.png").shape[:2] == (int(4.8 * 60), 11 * 60)


def test_help_names_every_option():
    for cmd, words in (("render", ("--states", "--color", "--gif", "--size", "--fps", "--magnify", "x0 + K", "-o")),
                       ("plot", ("-o", "--dpi"))):
        p = run_cli(cmd, "--help")
        assert p.returncode == 0
        for w in words:
            assert w in p.stdout


# -- what a frame shows: bond changes between rendered frames, magnified displacements -------

def ids(mesh, span):
    """(pair key, born) of every cell as one integer: a bond's identity."""
    n = int((np.asarray(mesh.point_data["ghost"]) == 0).sum())
    cd = mesh.cell_data
    return pair_keys(cd["bond_i"], cd["bond_j"], cd["bond_shift"], n) * span + np.asarray(cd["born"], np.int64)


def test_changes_between_frames_several_states_apart_are_set_differences(run_dir):
    series = open_series(str(run_dir))
    ev = read_table(str(run_dir / "events.csv"))
    st = series.states
    # two written states >= 3 apart with both kinds of event between them
    pairs = [(a, b) for a in st for b in st if b - a >= 3
             and {"attach", "detach"} <= set(ev["kind"][(ev["state"] >= a) & (ev["state"] < b)])]
    a, b = pairs[len(pairs) // 2]
    then, now = series.read(a), series.read(b)
    ch = bond_changes(now, then)
    span = int(max(now.cell_data["born"].max(), then.cell_data["born"].max())) + 1
    assert np.array_equal(ch.attached_keys, np.setdiff1d(ids(now, span), ids(then, span)))
    assert np.array_equal(ch.detached_keys, np.setdiff1d(ids(then, span), ids(now, span)))
    assert len(ch.attached_keys) and len(ch.detached_keys)
    assert np.array_equal(ch.attached_cells, np.isin(ids(now, span), ch.attached_keys))
    n = int((np.asarray(now.point_data["ghost"]) == 0).sum())
    assert np.array_equal(pair_keys(*ch.detached, n), ch.detached_keys // span)
    # born tells when: after an update between the two frames
    assert np.array_equal(ch.born, ch.attached_keys % span)
    assert np.all((ch.born >= a) & (ch.born < b))
    # the net change of the bond count; the events between the two states bound the changes
    assert len(ch.attached_keys) - len(ch.detached_keys) == (len(np.unique(ids(now, span)))
                                                              - len(np.unique(ids(then, span))))
    between = (ev["state"] >= a) & (ev["state"] < b)
    assert len(ch.attached_keys) <= ((ev["kind"] == "attach") & between).sum()
    assert len(ch.detached_keys) <= ((ev["kind"] == "detach") & between).sum()
    # a pair that detached and attached again in between is both (a new bond, a new born)
    again = np.intersect1d(ch.attached_keys // span, ch.detached_keys // span)
    assert ch.reattached == len(again)


def synthetic(points, bonds, period=4.0, born=None):
    """A series-like mesh: particles `points`, bonds (i, j, s); seam bonds as two segments."""
    pts = [list(p) + [0.0] for p in points]
    ghost = [0] * len(points)
    cells, bi, bj, bs = [], [], [], []
    seam = [(i, j, s) for i, j, s in bonds if s]
    for i, j, s in bonds:
        if s:
            pts.append([points[j][0] + s * period, points[j][1], 0.0])
            ghost.append(s)
            cells.append((i, len(pts) - 1))
        else:
            cells.append((i, j))
        bi.append(i), bj.append(j), bs.append(s)
    for i, j, s in seam:
        pts.append([points[i][0] - s * period, points[i][1], 0.0])
        ghost.append(-s)
        cells.append((j, len(pts) - 1))
        bi.append(i), bj.append(j), bs.append(s)
    m = pv.UnstructuredGrid(np.array([[2, a, b] for a, b in cells]).ravel(),
                            np.full(len(cells), pv.CellType.LINE), np.array(pts))
    m.point_data["ghost"] = np.array(ghost, np.int32)
    m.point_data["displacement"] = np.zeros((len(pts), 3))
    for k, v in (("bond_i", bi), ("bond_j", bj), ("bond_shift", bs)):
        m.cell_data[k] = np.array(v, np.int32)
    by_pair = dict(born or {})
    m.cell_data["born"] = np.array([by_pair.get((i, j, s), 0) for i, j, s in zip(bi, bj, bs)], np.int32)
    m.field_data["L"] = [period]
    m.field_data["eps11"] = [0.0]
    return m


def test_changes_on_synthetic_meshes_with_a_seam_bond():
    p = [(0.2, 0.0), (1.2, 0.0), (3.8, 0.0), (1.0, 1.0)]
    then = synthetic(p, [(0, 1, 0), (0, 2, -1), (1, 3, 0)])
    now = synthetic(p, [(0, 1, 0), (2, 3, 0), (0, 3, 0)])
    ch = bond_changes(now, then)
    k = lambda i, j, s: int(pair_keys(i, j, s, 4))  # noqa: E731
    assert sorted(ch.attached_keys.tolist()) == sorted([k(2, 3, 0), k(0, 3, 0)])
    assert sorted(ch.detached_keys.tolist()) == sorted([k(0, 2, -1), k(1, 3, 0)])
    assert ch.attached_cells.tolist() == [False, True, True]
    a, b = detached_segments(now, then)
    assert len(a) == 3                              # the seam bond as its two image segments
    seg = {(tuple(np.round(x[:2], 6)), tuple(np.round(y[:2], 6))) for x, y in zip(a, b)}
    assert ((0.2, 0.0), (-0.2, 0.0)) in seg and ((3.8, 0.0), (4.2, 0.0)) in seg
    assert ch.born.tolist() == [0, 0] and ch.reattached == 0
    # a seam bond attached: both of its cells flagged
    later = synthetic(p, [(0, 1, 0), (0, 2, -1)], born={(0, 2, -1): 7})
    assert bond_changes(later, now).attached_cells.tolist() == [False, True, True]
    # the same pair, detached and attached again (a later born): detached and attached
    again = synthetic(p, [(0, 1, 0), (2, 3, 0), (0, 3, 0)], born={(0, 1, 0): 5})
    ch = bond_changes(again, now)
    assert len(ch.attached_keys) == len(ch.detached_keys) == 1
    assert [int(v[0]) for v in ch.detached] == [0, 1, 0]
    assert ch.attached_cells.tolist() == [True, False, False] and ch.born.tolist() == [5] and ch.reattached == 1
    assert [len(v) for v in detached_segments(again, now)] == [1, 1]


def test_frames_compare_with_the_previous_rendered_frame(run_dir, tmp_path, monkeypatch):
    seen = []

    def fake(mesh, prev, *args, since=None, **kw):
        seen.append((int(mesh.field_data["state"][0]), None if prev is None else int(prev.field_data["state"][0]),
                     since))
        return np.zeros((8, 8, 3), np.uint8)

    monkeypatch.setattr(rendering, "draw_frame", fake)
    written = open_series(str(run_dir)).states
    chosen = select_states("2-last:3", written)
    rendering.render(str(run_dir), states="2-last:3", outdir=str(tmp_path))
    assert [s for s, _, _ in seen] == chosen
    first = written[written.index(chosen[0]) - 1]
    assert seen[0][1:] == (first, f"the previous written state, {first}")
    for (s, p, since), before in zip(seen[1:], chosen):
        assert p == before and since == f"the previous frame, state {before}"
    seen.clear()
    rendering.render(str(run_dir), states="0", outdir=str(tmp_path))
    assert seen == [(0, None, None)]


def test_magnify_moves_the_drawn_points_by_k_times_the_displacement(run_dir):
    mesh = open_series(str(run_dir)).read(open_series(str(run_dir)).states[-1])
    x = np.asarray(mesh.points)
    u = np.asarray(mesh.point_data["displacement"])
    ghost = np.asarray(mesh.point_data["ghost"])
    pid = np.asarray(mesh.point_data["particle_id"])
    n = int((ghost == 0).sum())
    L = float(mesh.field_data["L"][0])
    L0 = L * np.exp(-float(mesh.field_data["eps11"][0]))
    same, period = drawn_points(mesh, 1.0)
    assert np.array_equal(same, x) and period == L
    assert np.abs(u[:n, :2]).max() > 1e-3
    for k in (0.5, 10.0, 40.0):
        p, period = drawn_points(mesh, k)
        assert np.allclose(p[:n] - (x[:n] - u[:n]), k * u[:n], atol=1e-12)
        assert period == pytest.approx(L0 + k * (L - L0))
        # an image stays the image of its particle, at the drawn period
        assert np.allclose(p[n:, 0], p[pid[n:], 0] + ghost[n:] * period, atol=1e-12)
        assert np.allclose(p[n:, 1], p[pid[n:], 1], atol=1e-12)


def test_magnify_must_be_positive(run_dir, tmp_path, capsys):
    for k in ("0", "-2", "nan", "inf"):
        assert main(["render", str(run_dir), "--magnify", k, "-o", str(tmp_path)]) == 2
        assert "--magnify" in capsys.readouterr().err
    assert not os.listdir(tmp_path)
    with pytest.raises(InputError):
        drawn_points(open_series(str(run_dir)).read(0), -1.0)


def test_layout_scales_lines_and_marks_with_specimen_and_image():
    def lay(n, size=(1200, 900)):
        return layout((-1.0, n + 1.0, -0.1, n * 0.9 + 0.1), size)

    small, big = lay(10), lay(30)
    assert big.px < small.px / 2.5
    # thinner with more particles, but not in proportion: readable at 30 x 30
    assert 2.4 < big.lw < small.lw < 6.0
    assert 6.0 < big.dot < small.dot < 20.0
    assert big.halo >= 2.5 * big.lw and big.halo >= 0.01 * 900 and big.dash_lw >= 4.0
    # lines never wider than a fraction of the bond spacing
    assert small.lw < 0.1 * small.px and big.lw < 0.15 * big.px
    # with the image: twice the pixels, thicker lines
    assert lay(30, (2400, 1800)).lw > 1.3 * big.lw
    # text fits the width of a narrow image
    assert lay(10, (640, 480)).font * 1.05 * rendering.LEGEND_CHARS <= 0.37 * 640
    assert [scale_bar_length(v) for v in (10.09, 30.25, 3.0, 100.0, 4.0)] == [2.0, 5.0, 0.5, 20.0, 1.0]


@pytest.fixture(scope="module")
def runs_10_30(tmp_path_factory):
    out = {}
    for n in (10, 30):
        d = tmp_path_factory.mktemp(f"r{n}") / "run"
        assert main(["run", "--set", f"specimen.nx={n}", "--set", f"specimen.ny={n}", "--set", "load.increments=6",
                     "--write", "vtu", "--every", "1000", "-o", str(d), "-q"]) == 0
        out[n] = d
    return out


@pytest.mark.parametrize("n, magnify", [(10, "10"), (30, "1")])
def test_pictures_of_10x10_and_30x30(runs_10_30, tmp_path, n, magnify):
    d = runs_10_30[n]
    last = open_series(str(d)).states[-1]
    assert main(["render", str(d), "--size", "600x450", "--magnify", magnify, "-o", str(tmp_path)]) == 0
    img, colours, ink = picture_stats(tmp_path / f"state_{last:06d}_force.png")
    assert img.shape == (450, 600, 3) and colours > 50
    assert 0.1 < ink < 0.85
    # bonds: saturated blue (compression) over a good share of the specimen, at 30 x 30 too
    px = img.reshape(-1, 3).astype(int)
    assert ((px[:, 2] - px[:, 0]) > 60).mean() > 0.02
    # the load arrows and support hatching: one mark per boundary particle at least
    assert near(img, BOUNDARY_COLOR, tol=25) > 12 * n
