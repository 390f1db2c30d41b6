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
from ncdtruss.io.render import ATTACHED_COLOR, DETACHED_COLOR, select_states  # noqa: E402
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
        img, colours, ink = picture_stats(tmp_path / f)
        assert colours > 20 and 0.02 < ink < 0.6
    assert iio.imread(tmp_path / "stress_strain.png").shape[:2] == (int(4.4 * 60), 11 * 60)


def test_help_names_every_option():
    for cmd, words in (("render", ("--states", "--color", "--gif", "--size", "--fps", "-o")),
                       ("plot", ("-o", "--dpi"))):
        p = run_cli(cmd, "--help")
        assert p.returncode == 0
        for w in words:
            assert w in p.stdout
