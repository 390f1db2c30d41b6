"""The two stages of an increment (the paper's section 3.2), as functions of a run state.

* :func:`solve_at` — stage one: the elastic equilibrium of the frozen bond set at a load
  (Newton through the live topology's PETSc solver);
* :func:`update_bonds` — stage two: the attach–detach update with the positions held.

``run`` is the :class:`~ncdtruss.driver.Run` (the specimen, the configuration, the control
strategy, the live topology); ``st`` its :class:`~ncdtruss.state.RunState`.
"""
from __future__ import annotations

import numpy as np

from ._petsc import event
from .attach_detach import update
from .element import geometry
from .outcomes import MECHANISM, RUNAWAY, SOLVER_FAILURE
from .state import RunEnded

SNES_DIVERGED_FNORM_NAN = -4


def solve_at(run, st, load) -> bool:
    """Equilibrium of the frozen bond set at ``load``; True when found. On failure the
    state is as it was; a state with no load path or a non-finite residual ends the run."""
    saved = st.x.copy(), st.period, st.load
    control = run.control
    control.apply(st, run.topology.problem, load)
    problem, solver = run.topology.get(st)
    if control.needs_load_path and not problem.top_loaded:
        no_load_path(run, st, problem, load)
    q0 = problem.pack(st.x, st.period)
    control.predict(problem, q0, saved[2], load)
    q, ok, reason, its = solver.solve(q0, control.sigma(load))
    st.newton_its = its
    st.newton_total += its
    if ok:
        st.x, st.period = problem.unpack(q)
        return True
    st.x, st.period = saved[0], saved[1]
    control.apply(st, problem, saved[2])
    st.load = saved[2]
    if reason == SNES_DIVERGED_FNORM_NAN and not problem.all_finite(problem.residual(q0, control.sigma(load))):
        raise RunEnded(SOLVER_FAILURE, f"non-finite residual (NaN/Inf) in the state at load {load:.6g}"
                                       f"{nonfinite_where(st, run)}")
    return False


def no_load_path(run, st, problem, load):
    """A top-row particle with no bond path to the bottom cannot carry its share of the
    load: at the start that is a mechanism; once loaded, the specimen has come apart (the
    dead load accelerates it away), so the flow does not stop: runaway."""
    top = run.specimen.top
    lost = run.first_particle(top[~problem.dm.active[top]])   # (on strips: over the processes)
    if not st.records:
        raise RunEnded(MECHANISM, f"top-row particle {lost} has no load path to the bottom (load {load:.6g})")
    raise RunEnded(RUNAWAY, f"separation at sigma22 = {run.control.sigma(load):.6g}: top-row particle "
                            f"{lost} lost its load path to the bottom")


def nonfinite_where(st, run=None) -> str:
    """Where a non-finite value comes from, for the failure message. With ``run`` (on
    strips: collective) the first over every process, named by its global ids."""
    first = getattr(run, "first_nonfinite", None)
    bad, bond = first(st) if first is not None else first_nonfinite_of(st)
    if bad is not None:
        return f": particle {bad} has a non-finite position"
    if bond is not None:
        i, j, s, d, d0 = bond
        return f": bond ({i}, {j}, shift {s}) has length {d:.3g}, rest length {d0:.3g}"
    return ""


def first_nonfinite_of(st, particles=None, bonds=None):
    """(the first particle with a non-finite position, else None; else the first bond of
    non-positive or non-finite length or rest length as (i, j, shift, d, d0), else None),
    among ``particles`` / ``bonds`` (masks; None: all)."""
    ok = np.isfinite(st.x).all(axis=1)
    bad = np.flatnonzero(~ok if particles is None else ~ok & particles)
    if len(bad):
        return int(bad[0]), None
    b = st.bonds
    _, d, _ = geometry(st.x, st.period, b.i, b.j, b.shift)
    wrong = ~(d > 0) | ~(b.d0 > 0)
    z = np.flatnonzero(wrong if bonds is None else wrong & bonds)
    if len(z):
        k = z[0]
        return None, (int(b.i[k]), int(b.j[k]), int(b.shift[k]), float(d[k]), float(b.d0[k]))
    return None, None


def update_bonds(run, st) -> bool:
    """Apply the attach and detach rules at the current positions; True if the bond set
    changed (the live topology is then dropped). Events go to the log with the index of
    the last recorded state and the current avalanche id."""
    problem, _ = run.topology.get(st)
    state = len(st.records) - 1
    with event("rules"):
        up = update(st.x, st.period, st.bonds, problem.dm.active_bonds, run.radius, run.detach_strain, run.c0,
                    max(state, 0), st.blocked, run.reattach, candidates=run.verlet)
    st.blocked = up.blocked
    # (on strips, run.anyall and the counts are over every process: all take the same branch)
    st.last_detached = run.anyall(len(up.detached) > 0)
    st.bonds = up.bonds  # (unchanged: rattler rest lengths may have followed)
    run.bonds_updated(up)
    if not run.anyall(up.changed):
        return False
    if st.new_avalanche:
        st.avalanche += 1
        st.new_avalanche = False
    st.detachments += run.count_bonds(up.detached)
    st.attachments += run.count_bonds(up.attached)
    st.e_det += run.detached_energy(up)
    for kind, b, d in ((0, up.detached, up.detached_length), (1, up.attached, up.attached.d0)):
        if len(b):
            (st.detached_since if kind == 0 else st.attached_since).append(b)
            b, d, order = run.loggable(kind, b, d)
            m = len(b)
            st.events.append((np.full(m, state), np.full(m, st.load), np.full(m, kind, int), b.i, b.j, b.shift,
                              d, b.d0, np.full(m, st.avalanche)) + order)
    run.topology.drop(st)
    run.budget.check(st)
    return True
