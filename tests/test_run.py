"""Whole runs: energy balance, the two controls, the schemes' convergence."""

import numpy as np
import pytest

from ncdtruss import Config, run
from conftest import small_config


def elastic_config(n, lam=0.0, peak=-0.06):
    # the relaxed scheme: W by the trapezoid (the event scheme's is exact between events)
    cfg = small_config(specimen__disorder=lam, material__detach_strain=10.0, scheme__name="relaxed")
    cfg.load.targets = [0.0, peak, 0.0]
    cfg.load.increments = n
    return cfg


def test_energy_balance_without_events_is_second_order():
    """No event (S huge, no pair comes within R): W - U = 0 along the path up to the
    trapezoid rule's error, O(Delta^2); over the closed cycle it returns to 0."""
    errs, steps = [], []
    for n in (5, 10, 20, 40):
        res = run(elastic_config(n))
        assert res.outcome == "completed"
        assert res.summary["detachments"] == 0 and res.summary["attachments"] == 0
        peak = int(np.argmin(res["load"]))
        errs.append(abs(res["D"][peak]))
        steps.append(0.06 / n)
        assert abs(res["D"][-1]) < 1e-12            # the same states going down: exact cancellation
        assert res["U"][peak] > 1e-3                 # the check is not vacuous
    order = np.polyfit(np.log(steps), np.log(errs), 1)[0]
    assert 1.9 <= order <= 2.1, order


def test_dissipation_never_negative_across_events():
    res = run(Config())
    assert res.outcome == "completed" and res.summary["detachments"] > 10
    dW = np.diff(res["W"])
    dU = np.diff(res["U"])
    # across every step (event or not) dW - dU >= 0 up to the quadrature error, which
    # is O(Delta^3) per step: measured 2e-11 at 100 increments
    assert (dW - dU).min() > -1e-9
    events = np.diff(res["detachments"]) > 0
    assert (dW - dU)[events].min() > 0              # a detachment dissipates
    # D exceeds the energy released by the detached bonds themselves (docs/model.md §14)
    assert res["D"][-1] >= res["E_det"][-1] > 0
    assert res.summary["plastic_energy"] == pytest.approx(res["W"][-1] - res["U"][-1])


def test_strain_and_stress_control_agree_in_the_elastic_range():
    """Equal forces on the top row (stress control) and a rigid top row (strain control)
    are the same boundary condition only when the response is uniform: the lambda = 0
    lattice, whose affine state is exact. There, at the same eps22, both give the same
    sigma22, eps11 and positions (here at 4% strain, well into geometric nonlinearity).
    On a disordered specimen they differ (measured 1.5% in sigma22 at lambda = 0.5)."""
    cfg = elastic_config(10, lam=0.0)
    cfg.load.targets = [0.0, -0.05]
    stress = run(cfg)
    assert stress.summary["attachments"] == 0
    cfg = elastic_config(10, lam=0.0)
    cfg.load.control = "strain"
    cfg.load.targets = [0.0, float(stress["eps22"][-1])]
    strain = run(cfg)
    assert strain.outcome == "completed"
    assert strain["sigma22"][-1] == pytest.approx(-0.05, rel=1e-9)
    assert strain["eps11"][-1] == pytest.approx(stress["eps11"][-1], rel=1e-9)
    assert strain.period == pytest.approx(stress.period, rel=1e-12)
    assert np.allclose(strain.positions, stress.positions, atol=1e-10)


def test_staggered_and_relaxed_agree_exactly_without_events():
    a = run(elastic_config(10, lam=0.1, peak=-0.01))
    cfg = elastic_config(10, lam=0.1, peak=-0.01)
    cfg.scheme.name = "staggered"
    b = run(cfg)
    assert a.summary["attachments"] == 0
    for col in ("sigma22", "eps11", "eps22", "U", "W"):
        assert np.array_equal(a[col], b[col])


def test_default_run_matches_the_papers_description():
    """The defaults (lambda = 0.5, S = 0.005, sigma_c = -0.015): elastic start, yield by
    detachments partly restored by attachments, elastic unloading, a residual strain."""
    res = run(Config())
    s = res.summary
    assert s["outcome"] == "completed"
    first = int(np.argmax(res["detachments"] > 0))
    # first detachment near |sigma| = 2 S c0/ax (docs/model.md §8)
    assert 0.3 * 0.01 < abs(res["sigma22"][first]) < 3 * 0.01
    assert s["attachments"] > 0 and s["detachments"] > 0
    assert s["residual_eps22"] < -1e-3 and s["residual_eps11"] > 1e-3
    assert s["plastic_energy"] > 0
    # unloading starts elastically with about the initial modulus
    peak = int(np.argmin(res["load"]))
    k = peak + 5
    e_unload = (res["sigma22"][k] - res["sigma22"][peak]) / (res["eps22"][k] - res["eps22"][peak])
    assert 0.5 * s["E22"] < e_unload < 1.5 * s["E22"]


def relaxed_answer(n):
    cfg = Config()
    cfg.scheme.name = "relaxed"
    cfg.load.increments = n
    s = run(cfg).summary
    assert s["outcome"] == "completed"
    return np.array([s["residual_eps11"], s["residual_eps22"], s["plastic_energy"]])


def test_relaxed_converges_as_increments_shrink():
    """`relaxed` fires an event at the first load check past its exact load, so each
    event load is late by < one increment and the answer is O(Delta) off *for a given
    event order*; the order itself can change while two events are closer than one
    increment, which shows as a jump of a few percent. Measured on the default specimen
    (200/400/800 increments per branch): at most 3% apart; 800 vs 1600: 1e-4. We assert
    5% for 200/400/800 and 1e-3 for 800/1600 (relative)."""
    r = {n: relaxed_answer(n) for n in (200, 400, 800, 1600)}
    for n in (200, 400):
        assert np.all(np.abs(r[n] - r[800]) <= 0.05 * np.abs(r[800])), (n, r[n], r[800])
    assert np.all(np.abs(r[1600] - r[800]) <= 1e-3 * np.abs(r[1600]))


def test_runaway_is_an_outcome_not_a_crash():
    cfg = Config()
    cfg.specimen.disorder = 0.8
    cfg.load.targets = [0.0, -0.05, 0.0]
    res = run(cfg)
    assert res.outcome in ("runaway", "mechanism")
    assert len(res["sigma22"]) > 1 and np.isfinite(res["eps22"]).all()
    if res.outcome == "runaway":
        assert res.summary["runaway_sigma22"] < 0
        assert "runaway" in res.summary["reason"]


def test_strain_control_follows_past_the_peak():
    cfg = Config()
    cfg.load.control = "strain"
    cfg.load.targets = [0.0, -0.04]
    cfg.load.increments = 200
    res = run(cfg)
    assert res.outcome == "completed"
    s = res["sigma22"]
    peak = int(np.argmin(s))
    assert 0 < peak < len(s) - 1
    assert s[-1] > s[peak]                            # softening after the peak
    assert np.isclose(res["eps22"][-1], -0.04, rtol=1e-12)


def test_the_initial_bonds_are_not_kept_beside_the_state():
    """A run drops its initial bonds once it has started (the state's bonds are the only
    bond set kept after the first update, 40 B per bond less); what the summary says of
    them (count, rest lengths, horizontal share) is the bonds' own."""
    import gc
    import weakref

    from ncdtruss.bonds import initial_bonds
    from ncdtruss.driver import Run
    from ncdtruss.execute import make_run
    from ncdtruss.records import horizontal

    cfg = small_config(nx=8, ny=8, load__increments=20, scheme__name="relaxed").validate()
    r = make_run(cfg)
    assert isinstance(r, Run)
    first = weakref.ref(r.initial_bonds)
    res = r.run()
    gc.collect()
    assert r.initial_bonds is None and res.summary["detachments"] > 0
    assert first() is None                                 # freed once the state moved on
    sp = r.specimen
    b = initial_bonds(sp.positions, sp.period0, r.radius)
    s = res.summary
    assert s["initial_bonds"] == len(b) and s["min_rest_length"] == b.d0.min()
    assert s["stiffness_contrast"] == b.d0.max() / b.d0.min()
    assert s["horizontal_bond_fraction"] == horizontal(sp, b.i, b.j, b.shift).mean()
