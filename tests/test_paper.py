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


def test_the_peak_scan_reads_fig6s_runs_at_fig6s_peak(quick):
    """Fig. 8's peak of Fig. 6's own cycle (-0.015) is Fig. 6's stress ensemble: its first
    specimens are read, not run again, and the means in fig8.csv are theirs; the other
    peaks run their own ensembles."""
    from ncdtruss.studies.paper import F8_MEAN_KEYS, STRESS_LAMBDAS, Plan
    from ncdtruss.studies.store import read_specimen

    out, _ = quick
    plan = Plan(True)
    assert sorted(os.listdir(os.path.join(out, "peaks"))) == [f"peak_{-p:g}" for p in plan.peaks if p != -0.015]
    f8 = read_table(os.path.join(out, "fig8.csv"))
    for lam in STRESS_LAMBDAS:
        done = [s for s, _ in (read_specimen(os.path.join(out, "ens_stress"), lam, k) for k in range(plan.n_peaks))
                if s["outcome"] == "completed"]
        row = [r for r in range(len(f8["peak"])) if f8["peak"][r] == -0.015 and f8["lambda"][r] == lam]
        assert len(row) == 1 and f8["completed"][row[0]] == len(done)
        for key, src in F8_MEAN_KEYS:
            want = np.mean([d[src] for d in done]) if done else np.nan
            assert f8[key][row[0]] == pytest.approx(want, rel=1e-12, nan_ok=True), key
