"""Accuracy: the event scheme is step independent; relaxed converges to it at first order;
the staggered scheme converges too, but only at many increments; Newton tolerances.

Why first order (docs/accuracy.md): with fixed increments Δ an event is applied at the
first load of the grid past its true load, late by a fraction of Δ that is uniform on
[0, 1) for a generic specimen; the state after the avalanche, and everything after it,
is off by O(Δ). Single specimens converge irregularly (nested grids can detect an event at
the same load for several Δ); the mean error over a few specimens shows the order.
"""
import numpy as np
import pytest

from conftest import small_config
from ncdtruss import run


def _event(seed=1, **kw):
    kw.setdefault("load__increments", 1)
    return small_config(specimen__seed=seed, scheme__name="event", **kw).validate()


def _rel(a, b):
    return abs(a / b - 1.0)


@pytest.mark.parametrize("seed", [1, 2])
def test_event_scheme_does_not_depend_on_the_step(seed):
    ref = run(_event(seed, scheme__max_step=0.05))
    half = run(_event(seed, scheme__max_step=0.025))
    assert ref.summary["detachments"] > 5
    for key in ("residual_eps11", "residual_eps22", "plastic_energy", "E_det"):
        assert _rel(half.summary[key], ref.summary[key]) < 1e-8, key
    # the same events, in the same order, at the same loads (to the load tolerance)
    for c in ("kind", "i", "j", "shift", "avalanche"):
        assert np.array_equal(ref.events[c], half.events[c]), c
    assert np.abs(ref.events["load"] - half.events["load"]).max() < 1e-8 * 0.015
    # and the records: one state per event round and per branch end, whatever the step
    assert len(ref.records["state"]) == len(half.records["state"])
    assert np.allclose(ref.records["eps22"], half.records["eps22"], rtol=1e-7, atol=1e-12)
    # output points (load.increments) add states but do not move the events
    grid = run(_event(seed, load__increments=40))
    assert _rel(grid.summary["residual_eps22"], ref.summary["residual_eps22"]) < 1e-8
    assert len(grid.records["state"]) > len(ref.records["state"])


def test_event_energy_balance_is_exact_between_events():
    """W from dU = F dH along equilibrium paths: over a cycle with no event W returns to
    0 to rounding (the trapezoid leaves O(Δ²))."""
    res = run(_event(1, material__detach_strain=1.0, load__increments=7))
    assert res.summary["detachments"] == 0
    assert abs(res["W"][-1]) < 1e-15 and np.abs(res["W"] - res["U"]).max() < 1e-15


def test_relaxed_converges_to_event_at_first_order():
    seeds = (1, 2, 3)
    incs = np.array([200, 400, 800, 1600])
    err = np.zeros((len(seeds), len(incs)))
    for a, seed in enumerate(seeds):
        ref = run(_event(seed, scheme__load_tol=1e-11)).summary
        for b, n in enumerate(incs):
            r = run(small_config(specimen__seed=seed, scheme__name="relaxed", load__increments=int(n)).validate()).summary
            err[a, b] = _rel(r["residual_eps22"], ref["residual_eps22"])
    mean = err.mean(axis=0)
    order = -np.polyfit(np.log(incs), np.log(mean), 1)[0]
    assert 0.6 < order < 1.6, (order, mean)  # derived: 1
    assert mean[-1] < 2e-3


def test_staggered_converges_only_at_many_increments():
    """Measured (docs/accuracy.md): one round per increment spreads an avalanche over the
    following increments, so the staggered answer wanders at the increment counts of the
    paper and converges to the event answer only when an avalanche takes a small part of
    the load; at 3200 increments per branch it is within 1% of it on these specimens."""
    for seed in (1, 2):
        ref = run(_event(seed, scheme__load_tol=1e-11)).summary
        r = run(small_config(specimen__seed=seed, scheme__name="staggered", load__increments=3200).validate()).summary
        assert _rel(r["residual_eps22"], ref["residual_eps22"]) < 1e-2


def test_newton_tolerance_moves_the_answer_by_less_than_the_tolerance():
    from ncdtruss import init_petsc as get_petsc

    opts = get_petsc().Options()

    def go(rtol):
        opts["ncd_snes_rtol"] = rtol
        try:
            return run(_event(1)).summary
        finally:
            del opts["ncd_snes_rtol"]

    ref = go(1e-12)
    moved = []
    for rtol in (1e-3, 1e-6, 1e-8):
        s = go(rtol)
        d = max(_rel(s["residual_eps22"], ref["residual_eps22"]), _rel(s["plastic_energy"], ref["plastic_energy"]))
        assert d < rtol, (rtol, d)
        moved.append(d)
    assert moved[0] > moved[-1]


def _close_bracket(g, lo, hi, tol):
    """The event scheme's root iteration (schemes.root_fraction + bracket_update) on a
    scalar function g of the load: (lo, hi, evaluations)."""
    from ncdtruss.schemes import bracket_update, root_fraction

    g_lo, g_hi, side, n = g(lo), g(hi), 0, 0
    while abs(hi - lo) > tol and n < 200:
        t = root_fraction(g_lo, g_hi, abs(hi - lo), tol)
        lam = lo + t * (hi - lo)
        n += 1
        lo, hi, g_lo, g_hi, side = bracket_update(lo, hi, g_lo, g_hi, side, lam, g(lam))
    return lo, hi, n


@pytest.mark.parametrize("name, g, root, most", [
    # (most: the evaluations allowed; a fixed 2% margin with Illinois' halving, the rule
    # before, took 6, 8, 9, 11, 5 and 10)
    ("linear", lambda x: x - 0.0123456789, 0.0123456789, 2),
    # a bond's strain along the path: smooth, curved a little, or strongly
    ("gentle", lambda x: np.expm1(2 * x) - 0.03, np.log1p(0.03) / 2, 4),
    ("curved", lambda x: np.expm1(40 * x) - 0.5, np.log1p(0.5) / 40, 7),
    # the largest of two event functions, the critical bond changing inside the bracket
    ("kink", lambda x: max(3 * (x - 0.03), 0.2 * (x - 0.02)), 0.02, 7),
    # a root at the very end of the step, and a function flat on one side
    ("end", lambda x: x - 0.05 * (1 - 1e-10), 0.05 * (1 - 1e-10), 2),
    ("flat", lambda x: (x - 0.01) ** 3 + 1e-3 * (x - 0.01), 0.01, 7),
])
def test_event_load_bracket_closes_around_the_root_in_few_evaluations(name, g, root, most):
    # a step of 0.05 of the branch and the default tolerance, 1e-9 of it
    lo, hi, n = _close_bracket(g, 0.0, 0.05, 1e-9)
    assert abs(hi - lo) <= 1e-9
    assert g(lo) <= 0.0 < g(hi) and lo <= root <= hi, name
    # the secant's estimate is kept tol/2 inside the ends: once it is accurate the next
    # trial lands across the root and the bracket closes
    assert n <= most, (name, n)
