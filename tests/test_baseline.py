"""The plain numpy/scipy baseline (benchmarks/baseline_scipy.py) against ncdtruss and
against the analytic lambda = 0 moduli (docs/model.md §18).

The baseline is an independent implementation of the same model and rules (it imports
nothing of the model from ncdtruss), so agreement to 1e-8 on a run with dozens of
detachments and attachments is a real check of both.
"""
import importlib.util
import math
import os

import numpy as np
import pytest

from ncdtruss import Config, run

_PATH = os.path.join(os.path.dirname(__file__), os.pardir, "benchmarks", "baseline_scipy.py")


@pytest.fixture(scope="module")
def baseline():
    spec = importlib.util.spec_from_file_location("baseline_scipy", _PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def ncd_relaxed(nx, ny, k):
    cfg = Config()
    cfg.scheme.name = "relaxed"
    cfg.specimen.nx, cfg.specimen.ny = nx, ny
    cfg.specimen.index = k
    cfg.load.increments = 100
    return run(cfg)


@pytest.mark.parametrize("nx, ny, k", [(6, 6, 1), (10, 10, 0)])
def test_baseline_agrees_with_ncdtruss_relaxed(baseline, nx, ny, k):
    pos = baseline.generate(nx, ny, 0.5, np.random.SeedSequence(0, spawn_key=(k,)))
    b = baseline.run_relaxed(pos, nx, ny, increments=100)
    res = ncd_relaxed(nx, ny, k)
    sb, sn = b["summary"], res.summary
    # the same specimen (positions drawn the same way, the exclusion's redraws included)
    np.testing.assert_array_equal(pos, res.specimen.positions)
    assert sb["outcome"] == sn["outcome"] == "completed"
    assert int(res["rattlers"].max()) == 0 and sb["states_with_weak"] == 0  # no rattler: exact comparison
    assert sb["detachments"] == sn["detachments"] > 10
    assert sb["attachments"] == sn["attachments"] > 10
    assert sb["states"] == sn["states"]
    for q in ("residual_eps11", "residual_eps22", "plastic_energy", "E_det", "E22", "nu"):
        assert sb[q] == pytest.approx(sn[q], rel=1e-8, abs=0), q
    # state by state
    rb = b["records"]
    np.testing.assert_array_equal(rb["detachments"], res["detachments"])
    np.testing.assert_array_equal(rb["attachments"], res["attachments"])
    np.testing.assert_array_equal(rb["bonds"], res["bonds"])
    for c in ("eps11", "eps22", "W", "U"):
        np.testing.assert_allclose(rb[c], res[c], rtol=0, atol=1e-8 * np.abs(res[c]).max(), err_msg=c)


def test_baseline_lambda0_elastic_modulus(baseline):
    """lambda = 0, no events (S huge): the first increment's strain gives the analytic
    E22 = (c0/ax)(1 + (1 - nu)/sqrt 2), nu = (ny - 1)/((sqrt 2 + 1) ny - 1)."""
    nx, ny = 8, 10
    pos = baseline.generate(nx, ny, 0.0, 0)
    sigma = -1e-6
    b = baseline.run_relaxed(pos, nx, ny, detach_strain=1e3, targets=[0.0, sigma, 0.0], increments=10)
    s, r = b["summary"], b["records"]
    assert s["outcome"] == "completed" and s["detachments"] == 0 and s["attachments"] == 0
    nu = (ny - 1) / ((math.sqrt(2) + 1) * ny - 1)
    e22 = 1.0 + (1.0 - nu) / math.sqrt(2)
    assert r["sigma22"][1] == pytest.approx(sigma / 10)
    eps22, eps11 = r["eps22"][1], r["eps11"][1]
    assert r["sigma22"][1] / eps22 == pytest.approx(e22, rel=1e-6)
    assert -eps11 / eps22 == pytest.approx(nu, rel=1e-5)
    # the tangent moduli at t = 0 are the same, to rounding
    assert s["E22"] == pytest.approx(e22, rel=1e-10)
    assert s["nu"] == pytest.approx(nu, rel=1e-10)
    # the path with no event is elastic: the work returns to the energy (both ~0 at the end)
    assert abs(s["plastic_energy"]) < 1e-8 * r["U"].max()
