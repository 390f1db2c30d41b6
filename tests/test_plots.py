"""`ncdtruss plot`: what the figures show, read from the matplotlib Figures themselves.

The figures of :func:`ncdtruss.io.plots.figures` are inspected (artists, labels, legend
boxes), for a stress-controlled and a strain-controlled run of a small specimen.
"""
import os
import shutil

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from ncdtruss.cli import main  # noqa: E402
from ncdtruss.io.files import read_records  # noqa: E402
from ncdtruss.io.plots import FIGURES, figures, reversals, run_info, title  # noqa: E402

SMALL = ["--set", "specimen.nx=6", "--set", "specimen.ny=6", "--set", "load.increments=20", "-q"]


@pytest.fixture(scope="module", params=["stress", "strain"])
def run(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(request.param) / "run"
    assert main(["run", *SMALL, "--set", f"load.control={request.param}", "-o", str(out)]) == 0
    return request.param, out


def _draw(fig):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).draw()
    return fig.canvas.get_renderer()


def _reversal_row(rec):
    b = np.asarray(rec["branch"])
    return int(np.flatnonzero(b == 0)[-1])


def test_stress_strain_marks_the_reversal_where_branch_0_ends(run):
    control, out = run
    rec = read_records(str(out))
    k = _reversal_row(rec)
    assert list(reversals(rec)) == [k]
    fig = figures(str(out))["stress_strain.png"]
    axial, lateral = fig.axes[:2]
    for ax, key in ((axial, "eps22"), (lateral, "eps11")):
        (marker,) = [ln for ln in ax.get_lines() if ln.get_gid() == "reversal"]
        assert marker.get_xdata()[0] == pytest.approx(rec[key][k], abs=1e-12)
        assert marker.get_ydata()[0] == pytest.approx(rec["sigma22"][k], abs=1e-12)
        assert f"state {int(rec['state'][k])}" in marker.get_label()
        # the branches in two colours, joined at the reversal
        load, unload = (next(ln for ln in ax.get_lines() if ln.get_gid() == f"branch{b}") for b in (0, 1))
        assert load.get_label() == "loading (branch 0)" and unload.get_label() == "unloading (branch 1)"
        assert load.get_color() != unload.get_color()
        assert load.get_xdata()[-1] == unload.get_xdata()[0] == pytest.approx(rec[key][k], abs=1e-12)
        assert len(load.get_xdata()) + len(unload.get_xdata()) == len(rec["state"]) + 1
    if control == "strain":         # the strain target of the default history
        assert axial.get_lines()[-1].get_xdata()[0] == pytest.approx(-0.03, abs=1e-9)


def test_title_names_the_run_and_axes_carry_quantities_and_units(run):
    control, out = run
    figs = figures(str(out))
    for name, fig in figs.items():
        head = fig.get_suptitle()
        for words in ("6 \u00d7 6 particles", "\u03bb = 0.5", "seed 0", "event scheme", f"{control} control"):
            assert words in head, (name, head)
    ss = figs["stress_strain.png"]
    axial, lateral = ss.axes[:2]
    assert "[c0/ax]" in axial.get_ylabel() and "sigma_{22}" in axial.get_ylabel()
    assert "varepsilon_{22}" in axial.get_xlabel() and "ln(H/H_0)" in axial.get_xlabel()
    assert "varepsilon_{11}" in lateral.get_xlabel() and "ln(L/L_0)" in lateral.get_xlabel()
    (sec,) = lateral.child_axes
    assert "V_f E" in sec.get_ylabel()
    # the right axis is sigma22 / (V_f E): its ticks map through the records' ratio
    rec = read_records(str(out))
    m = rec["sigma22"] != 0
    ratio = np.median(rec["sigma22"][m] / rec["sigma22_norm"][m])
    _draw(ss)
    assert np.allclose(np.array(sec.get_ylim()) * ratio, axial.get_ylim(), rtol=1e-9)
    for t in (axial.get_title(), lateral.get_title()):
        assert "raw" not in t
    assert figs["energy.png"].axes[0].get_ylabel() == "energy [c0 ax]"
    assert all("[" in ax.get_ylabel() for ax in figs["bonds.png"].axes)


def test_legends_never_cover_the_axes(run):
    _, out = run
    rec = read_records(str(out))
    state = rec["state"][_reversal_row(rec)]
    for name, fig in figures(str(out)).items():
        r = _draw(fig)
        assert fig.legends and not any(ax.get_legend() for ax in fig.axes)
        for leg in fig.legends:
            box = leg.get_window_extent(r)
            assert box.x0 >= 0 and box.y0 >= 0 and box.x1 <= fig.bbox.width + 1
            for ax in fig.axes:
                assert not box.overlaps(ax.get_window_extent(r)), (name, ax.get_title())
        if name != "stress_strain.png":   # the reversal as a dotted line in every panel
            for ax in fig.axes:
                assert any(ln.get_linestyle() == ":" and np.allclose(ln.get_xdata(), state) for ln in ax.get_lines())


def test_a_run_dir_with_only_records_still_plots(run, tmp_path):
    _, out = run
    shutil.copy(out / "records.csv", tmp_path / "records.csv")
    assert run_info(str(tmp_path)) == {}
    figs = figures(str(tmp_path))
    assert all(fig.get_suptitle() == "" for fig in figs.values())
    assert main(["plot", str(tmp_path), "-o", str(tmp_path / "p"), "--dpi", "40"]) == 0
    assert sorted(os.listdir(tmp_path / "p")) == sorted(FIGURES)
    # summary.json alone gives the scheme and the control
    shutil.copy(out / "summary.json", tmp_path / "summary.json")
    info = run_info(str(tmp_path))
    assert set(info) == {"scheme", "control"}
    assert "event scheme" in title(info)


def test_an_interrupted_run_plots_without_a_reversal(run, tmp_path):
    _, out = run
    lines = (out / "records.csv").read_text().splitlines()
    head = [ln for ln in lines if ln.startswith("#")]
    rows = [ln for ln in lines if not ln.startswith("#")]
    for keep in (1, 12):                              # state 0 alone; part of branch 0
        (tmp_path / "records.csv").write_text("\n".join(head + rows[:1 + keep]) + "\n")
        fig = figures(str(tmp_path))["stress_strain.png"]
        gids = [ln.get_gid() for ln in fig.axes[0].get_lines()]
        assert "reversal" not in gids and "branch0" in gids and "branch1" not in gids
        assert fig.axes[0].get_legend_handles_labels()[1] == ["loading (branch 0)"]
        _draw(fig)


def test_title_from_parameters():
    base = dict(nx=10, ny=10, disorder=0.5, seed=3, scheme="staggered", control="stress",
                targets=[0.0, -0.015, 0.0], stress_units="raw")
    t = title(dict(base, index=-1))
    assert "seed 3" in t and "index" not in t
    assert "\u03c322: 0 \u2192 \u22120.015 \u2192 0 c0/ax" in t and "staggered scheme" in t
    assert "seed 3, index 7" in title(dict(base, index=7))
    assert "V_f E" in title(dict(base, stress_units="normalized"))
    assert "\u03b522: 0 \u2192 \u22120.03 \u2192 0" in title(dict(base, control="strain", targets=[0, -0.03, 0]))
    assert title({}) == ""
