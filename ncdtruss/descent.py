"""The energy-descent path at a fixed load: the last rung of the failure ladder.

When Newton finds no equilibrium of the frozen bond set at a load even after the load
step was halved, the bond set has passed a limit point. The run then follows a path that
lowers the dead-load potential U − F ȳ_top at that load (F = σL frozen at the start of
each damped step; under strain control just U), applying the attach/detach rules along
it. The path ends at an equilibrium with no pending event (the run goes on), or the
strain passes ``solver.runaway_strain`` (outcome ``runaway``, a result of the model),
or the step budget ``solver.continuation_steps`` runs out (``solver_failure``).
docs/stability.md has the measured behaviour.
"""
from __future__ import annotations

import math

import numpy as np

from ._petsc import event
from .outcomes import MECHANISM, RUNAWAY, SOLVER_FAILURE
from .problem import RESIDUAL_FLOOR
from .stages import no_load_path, nonfinite_where, solve_at, update_bonds
from .state import RunEnded


def descent_step(problem, solver, q, sigma, mu, max_move=None):
    """One damped step on the dead-load potential at load σ.

    F = σ L is frozen at q; the step solves (K_U + μ s I) Δ = −R, K_U the stiffness of U
    (no load coupling, F being frozen), s the mean |diagonal|, the step scaled so that no
    unknown moves more than ``max_move`` (so that the attach and detach tests along the
    path do not step over an event). Returns (q_new, accepted, |R|_inf at q).
    """
    x, period = problem.unpack(q)
    force = solver_force(problem, sigma, period)
    R = problem.residual(q, sigma)
    data = problem.jacobian_values(q, sigma, frozen_load=True)
    scale = problem.diag_mean(data) or problem.c0
    data[problem.pattern.diag_slot] += mu * scale
    dq = solver.linear_solve(data, -R)
    rnorm = problem.amax(R)
    if dq is None or not (problem.dot(dq, R) < 0):
        return q, False, rnorm
    if max_move is not None:
        big = problem.amax(dq)
        if big > max_move:
            dq *= max_move / big
    q1 = q + dq
    with np.errstate(all="ignore"):
        ok = problem.potential(q1, force) < problem.potential(q, force)
    return (q1, True, rnorm) if ok else (q, False, rnorm)


def solver_force(problem, sigma, period) -> float:
    """The dead load F = σ L of the descent's merit (0 under strain control)."""
    return sigma * period if problem.control == "stress" else 0.0


def _height_strain(run, st) -> float:
    return math.log(run.height(st.x) / run.h0)


def descend(run, st, load) -> None:
    """Damped descent at fixed ``load`` with the rules applied along the path, to an
    equilibrium with no pending event; raises :class:`~ncdtruss.state.RunEnded` when the
    flow runs away, the specimen falls apart or the budget runs out."""
    with event("descent"):
        _descend(run, st, load)


def _descend(run, st, load):
    st.continuations += 1
    so = run.cfg.solver
    control = run.control
    control.apply(st, run.topology.problem, load)
    sigma = control.sigma(load)
    floor = RESIDUAL_FLOOR * run.c0
    mu, tol, since_try, wait = 1e-2, 1e-7 * run.c0, 0, 0  # wait: descent steps before the next Newton try
    for _ in range(so.continuation_steps):
        problem, solver = run.topology.get(st)
        if control.needs_load_path and not problem.top_loaded:
            no_load_path(run, st, problem, load)
        if problem.ndof == 0:
            raise RunEnded(MECHANISM, "no particle is left in the solve")
        q1, accepted, rnorm = descent_step(problem, solver, problem.pack(st.x, st.period), sigma, mu, run.max_move)
        st.descent_steps += 1
        since_try += 1
        changed = False
        if accepted:
            st.x, st.period = problem.unpack(q1)
            mu = max(mu / 3.0, 1e-8)
            changed = update_bonds(run, st)
            if control.runs_away(_height_strain(run, st)):
                raise RunEnded(RUNAWAY, f"runaway at sigma22 = {sigma:.6g}: the flow at fixed load carried "
                                        f"|eps22| past solver.runaway_strain = {so.runaway_strain}")
        else:
            mu *= 4.0
            if not math.isfinite(rnorm):
                raise RunEnded(SOLVER_FAILURE, f"non-finite residual (NaN/Inf) in the descent at load {load:.6g}"
                                               f"{nonfinite_where(st, run)}")
            if rnorm <= floor:  # no step lowers the energy: at the floor
                mu = 1e-2
                if not update_bonds(run, st):
                    st.newton_its = 0
                    return
                continue
            if mu > 1e12:
                raise RunEnded(SOLVER_FAILURE, f"the descent at load {load:.6g} stalled (|R| = {rnorm:.3g})")
        if accepted and not changed and rnorm <= floor:
            return  # the descent itself reached an equilibrium (to the floor)
        if not changed and (rnorm < tol or since_try >= 25) and since_try >= wait:
            since_try = 0
            if solve_at(run, st, load):
                wait = 0
                if not update_bonds(run, st):
                    return
            else:  # Newton cannot finish here (a floppy mode): descend longer before trying again
                wait = max(1, 2 * wait)
    raise RunEnded(SOLVER_FAILURE, f"no equilibrium at load {load:.6g} after {so.continuation_steps} descent steps")
