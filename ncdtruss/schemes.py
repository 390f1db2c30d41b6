"""Load schemes: functions that advance a run state over one increment of the history.

Each scheme is ``advance(run, st, start, target, branch, increment, ends)``: from the
equilibrium at load ``start`` to the one at ``target`` (``ends`` = the branch's first and
last load), recording every equilibrium on the way. They are registered in
:data:`SCHEMES` under their ``scheme.name``:

* ``staggered`` (the paper's): the equilibrium at the target, then one attach–detach
  update;
* ``relaxed``: after an update that detached a bond, re-solve at the same load and
  update again until nothing detaches (an avalanche), then go on;
* ``event``: steps of at most ``scheme.max_step`` (of the branch) along the path; when
  the event functions (bond strain − S, (R − d)/R of the nearest non-bonded pairs) change
  sign within a step, the load of the first event is found by a safeguarded secant
  (Anderson–Björck) iteration to ``scheme.load_tol``, the event applied there and relaxed at
  that load, and the path goes on. Its answer does not depend on a step size.

When Newton fails, :func:`ncdtruss.ladder.reach` halves the step or follows the descent
path; a run that ends raises :class:`~ncdtruss.state.RunEnded`.
"""
from __future__ import annotations

import math

import numpy as np

from ._petsc import event
from .bonds import pair_keys
from .element import geometry
from .ladder import DESCENDED, HALVE, reach
from .outcomes import SOLVER_FAILURE
from .records import record_state
from .stages import solve_at, update_bonds
from .state import RunEnded
from .descent import descend


def settle(run, st, load, branch, increment, elastic=False) -> None:
    """Record the equilibrium just found and run the scheme's updates at this load (the
    avalanche; one update for the staggered scheme). ``elastic``: see
    :func:`~ncdtruss.records.record_state`."""
    record_state(run, st, branch, increment, 0, elastic)
    st.new_avalanche = True
    changed = update_bonds(run, st)
    if run.relax:
        avalanche(run, st, load, branch, increment, changed)


def avalanche(run, st, load, branch, increment, changed, rnd=0) -> None:
    """Re-solve at ``load`` and update again while the last update detached a bond (after
    round ``rnd``): an update that only attached bonds (at zero strain) leaves the
    equilibrium and every event test as they were, so no re-solve is needed."""
    while changed and st.last_detached:
        rnd += 1
        if rnd > run.cfg.scheme.max_rounds:
            raise RunEnded(SOLVER_FAILURE, f"avalanche at load {load:.6g} did not stop within "
                                           f"scheme.max_rounds = {run.cfg.scheme.max_rounds}")
        st.rung = 0
        if not solve_at(run, st, load):
            descend(run, st, load)
            st.rung = 2
        record_state(run, st, branch, increment, rnd)
        changed = update_bonds(run, st)


def advance_fixed(run, st, start, target, branch, increment, ends=None) -> None:
    """``staggered`` and ``relaxed``: one increment, halving the step on failure."""
    cur, step, halvings = start, target - start, 0
    while True:
        nxt = target if abs(target - cur) <= abs(step) * (1 + 1e-9) else cur + step
        if reach(run, st, nxt, halvings) == HALVE:
            step *= 0.5
            halvings += 1
            continue
        settle(run, st, nxt, branch, increment)
        if nxt == target:
            return
        cur = nxt


# -- the event scheme --------------------------------------------------------------------

def event_value(run, st, cand) -> float:
    """max over the pending-event functions at the current state: the largest bond strain
    minus S (active bonds, tension), and (R − d)/R over the non-bonded candidate pairs
    ``cand`` = (i, j, shift). Negative: no event is due; the first to reach zero is the
    next event."""
    with event("events"):
        problem, _ = run.topology.get(st)
        b = st.bonds
        ab = problem.dm.active_bonds
        g = -math.inf
        if ab.any():
            _, d, _ = geometry(st.x, st.period, b.i[ab], b.j[ab], b.shift[ab])
            g = float(np.max((d - b.d0[ab]) / b.d0[ab])) - run.detach_strain
        if len(cand[0]):
            _, d, _ = geometry(st.x, st.period, *cand)
            g = max(g, float(np.max((run.radius - d) / run.radius)))
        return run.allmax(g)


def candidates(run, st):
    """Non-bonded pairs that may come within R during the next step: within 1.2 R now
    (the step's largest displacement is checked against the 0.2 R skin)."""
    with event("search"):
        n = run.specimen.n
        ci, cj, cs, _ = run.search(st.x, st.period, 1.2 * run.radius)
        keys = pair_keys(ci, cj, cs, n)
        new = ~np.isin(keys, st.bonds.keys(n))
        if run.reattach == "after_leaving" and len(st.blocked):
            new &= ~np.isin(keys, st.blocked)
        return ci[new], cj[new], cs[new]


def advance_event(run, st, start, target, branch, increment, ends, elastic=False) -> None:
    """``event``: from the equilibrium at ``start`` to ``target`` (see the module docstring);
    each root-finding evaluation is one Newton solve warm-started from the nearer end of
    the bracket. ``elastic``: the states since the last record are joined by an elastic
    path (a run that comes here in the middle of an increment)."""
    sc = run.cfg.scheme
    span = abs(ends[1] - ends[0])
    hmax, tol = sc.max_step * span, sc.load_tol * span
    sgn = 1.0 if target > start else -1.0
    cur, step, halvings = start, hmax, 0
    while True:
        remaining = abs(target - cur)
        if remaining <= 1e-15 * max(span, 1.0):
            return
        nxt = target if remaining <= step * (1 + 1e-9) else cur + sgn * step
        lo = (st.x.copy(), st.period, cur)
        cand = candidates(run, st)
        g_lo = event_value(run, st, cand)
        if g_lo > 0.0:  # an event is due here already (e.g. after the descent path)
            settle(run, st, cur, branch, increment, elastic)
            elastic = False
            if event_value(run, st, candidates(run, st)) > 0.0:
                raise RunEnded(SOLVER_FAILURE, f"events still pending after relaxing at load {cur:.6g}")
            continue
        how = reach(run, st, nxt, halvings)
        if how == HALVE:
            step *= 0.5
            halvings += 1
            continue
        if how == DESCENDED:
            settle(run, st, nxt, branch, increment)
            cur, step, halvings, elastic = nxt, hmax, 0, False
            continue
        moved = 2.0 * run.allmax(float(np.hypot(*(st.x - lo[0]).T).max())) + abs(st.period - lo[1])
        if moved > 0.2 * run.radius:  # two particles may have closed the skin: rebuild the list
            cand = candidates(run, st)
        g_hi = event_value(run, st, cand)
        if g_hi <= 0.0:  # no event in this step
            elastic = True
            cur = nxt
            if nxt == target:
                settle(run, st, nxt, branch, increment, elastic)
                return
            continue
        hi = bracket_event(run, st, lo, (st.x.copy(), st.period, nxt), g_lo, g_hi, cand, tol)
        settle(run, st, hi, branch, increment, elastic=True)
        cur, elastic = hi, False
        if hi == target:
            return


def root_fraction(g_lo, g_hi, width, tol) -> float:
    """Where in a bracket of ``width`` (g_lo <= 0 < g_hi at its ends) to try next, as a
    fraction from the left end: the secant's root, kept tol/2 inside both ends. Once the
    secant is accurate to tol/2 the next trial lands across the root from the end just
    moved, and the bracket closes to tol with one more evaluation; a fixed margin (2% of
    the bracket, as before) shrank it by that factor per evaluation instead: 6.9 trials
    per event on the default specimen, 3.1 now."""
    t = g_lo / (g_lo - g_hi) if g_hi != g_lo else 0.5
    m = min(0.5 * tol / width, 0.5) if width > 0 else 0.5
    return min(max(t, m), 1.0 - m)


def bracket_update(lo, hi, g_lo, g_hi, side, trial, g):
    """The bracket after a trial: ``trial`` (any state) with event value g replaces the
    end on its side of the root. An end kept twice in a row has its g scaled down so
    that the secant does not stall on one side: by m = 1 − g/g_replaced (Anderson and
    Björck's rule: the less the moving end gained, the harder the kept end is pulled in),
    or by 1/2 (Illinois) where that is not in (0, 1). ``side``: +1 if the last trial
    replaced the right end, −1 the left, 0 at the start. Returns (lo, hi, g_lo, g_hi, side)."""
    if g > 0.0:
        return lo, trial, (_pull(g, g_hi) * g_lo if side == 1 else g_lo), g, 1
    return trial, hi, g, (_pull(g, g_lo) * g_hi if side == -1 else g_hi), -1


def _pull(g, g_replaced):
    m = 1.0 - g / g_replaced if g_replaced != 0.0 else 0.0
    return m if 0.0 < m < 1.0 else 0.5


def bracket_event(run, st, lo, hi, g_lo, g_hi, cand, tol) -> float:
    """Shrink the bracket [lo, hi] ((x, L, load) with g_lo <= 0 < g_hi) to width <= tol;
    leave ``st`` in the equilibrium at the right end (the event just happened) and
    return its load."""
    side = 0
    for _ in range(200):
        if abs(hi[2] - lo[2]) <= tol:
            break
        if hi[0] is None:  # the right end has no equilibrium: bisect from the left end
            t = 0.5
        else:  # secant on the two ends (their g scaled down when kept twice: bracket_update)
            t = root_fraction(g_lo, g_hi, abs(hi[2] - lo[2]), tol)
        lam = lo[2] + t * (hi[2] - lo[2])
        near = lo if (t < 0.5 or hi[0] is None) else hi
        st.x, st.period = near[0].copy(), near[1]
        if not solve_at(run, st, lam):
            hi = (None, None, lam)  # no equilibrium there: the event (or a limit point) is before
            g_hi = abs(g_lo) + 1.0
            side = 0
            continue
        g = event_value(run, st, cand)
        lo, hi, g_lo, g_hi, side = bracket_update(lo, hi, g_lo, g_hi, side, (st.x.copy(), st.period, lam), g)
    if hi[0] is None:  # the right end has no state: solve there from the left end
        st.x, st.period = lo[0].copy(), lo[1]
        if not solve_at(run, st, hi[2]):
            descend(run, st, hi[2])
        return hi[2]
    st.x, st.period = hi[0].copy(), hi[1]
    run.control.apply(st, run.topology.problem, hi[2])
    return hi[2]


# scheme.name -> (advance function, relax after an update)
SCHEMES = {
    "staggered": (advance_fixed, False),
    "relaxed": (advance_fixed, True),
    "event": (advance_event, True),
}
