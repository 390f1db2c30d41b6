"""`ncdtruss paper --quick` produces every figure, table and the results page."""
import os

import numpy as np
import pytest

from ncdtruss.io.files import read_table

FIGS = ("fig5.png", "fig6.png", "fig7.png", "fig8.png", "calibration.png")
CSVS = ("fig5.csv", "fig7.csv", "fig8.csv", "calibration.csv")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    from ncdtruss.studies.paper import run_paper

    out = str(tmp_path_factory.mktemp("paper"))
    page, wall = run_paper(out, quick=True, jobs=2, log=None)
    return out, page


def test_every_figure_and_table_is_written(quick):
    import matplotlib.image as mpimg

    out, page = quick
    for f in FIGS:
        img = mpimg.imread(os.path.join(out, f))
        assert img.shape[0] > 300 and img.shape[1] > 600, f
        assert len(np.unique(img.reshape(-1, img.shape[-1])[:, :3], axis=0)) > 50, f  # not blank
    for f in CSVS:
        assert len(read_table(os.path.join(out, f))[next(iter(read_table(os.path.join(out, f))))]) > 0, f
    assert any(f.startswith("fig6_stress_lambda") for f in os.listdir(out))
    assert any(f.startswith("fig6_strain_lambda") for f in os.listdir(out))
    assert os.listdir(os.path.join(out, "fig5_stages"))  # configuration pictures


def test_results_page_has_the_claims_and_the_numbers(quick):
    out, page = quick
    text = open(page).read()
    for claim in ("(a) the macro response", "(b) plastic energy", "(c) residual strain", "(d) volume",
                  "4.2-1", "4.2-2", "4.2-3", "4.2-4", "4.2-5", "nu ~ 0.36"):
        assert claim in text, claim
    assert text.count("**agrees**") + text.count("**disagrees**") + text.count("not decided") >= 10
    for f in FIGS:
        assert f"]({f})" in text
    mod = read_table(os.path.join(out, "fig7.csv"))
    # lambda = 0 is the ordered lattice: the closed form of docs/model.md §18, whatever the seed
    assert mod["E22_mean"][0] == pytest.approx(1.43211, abs=1e-5)
    assert mod["nu_mean"][0] == pytest.approx(0.38890, abs=1e-5)
    assert f"{mod['E22_mean'][5]:.4f}" in text  # the page shows the table's numbers
    cal = read_table(os.path.join(out, "calibration.csv"))
    assert set(cal["reading"]) == {"raw", "normalized"} and set(cal["reattach"]) == {"immediate", "after_leaving"}
