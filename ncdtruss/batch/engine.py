"""The batch engine: many specimens through the event scheme, one Newton iteration at a time.

Each lane (:class:`~ncdtruss.batch.scheme.Lane`) asks for an equilibrium at a load; an
iteration evaluates the residual of every lane's iterate in one set of numpy calls
(:class:`~ncdtruss.batch.arrays.BatchArrays`) and takes each unconverged lane one Newton
step with its own PETSc LU. A lane's factorization is kept as a chord while its residual
falls at least tenfold per step, and refreshed when the bond set changed or the rate is
slower, so most iterations are one residual and one triangular solve. A lane that has
converged goes on with its scheme within the same iteration (its next request joins the
next one), so lanes never wait for each other.

The convergence test is SNES's: |R| <= atol, |R| <= rtol |R0| or |dq| <= stol |q|, with
the scalar path's tolerances; a lane that does not converge (no line search here) leaves
the batch and goes on in the scalar path (:func:`handover`), whose failure ladder takes it
from its last equilibrium. The answers equal the scalar path's to those tolerances.
"""
from __future__ import annotations

import time

import numpy as np

from .._petsc import event
from ..moduli import initial_moduli
from ..newton import SNES_MAX_IT, SNES_RTOL, SNES_STOL
from ..state import RunEnded
from .arrays import BatchArrays
from .scheme import INIT, RELAX, Lane

CHORD_RATE = 0.1     # a chord step that does not cut |R| tenfold: refactor at the next one


class Engine:
    """Drives the lanes of ``runs`` (:class:`~ncdtruss.driver.Run` objects at their
    stress-free start) to their ends; :meth:`run` returns their results."""

    def __init__(self, runs):
        self.dirty = True
        self.arrays = None
        self.lanes = []
        self.handed = []
        for run in runs:
            st = run.state
            st.moduli = initial_moduli(run.specimen, run.initial_bonds, run.c0, linear="lu",
                                       direct_max_dofs=run.cfg.solver.direct_max_dofs)
            self.lanes.append(Lane(self, run))

    # -- requests ------------------------------------------------------------------------
    def ask(self, lane, load, q0):
        lane.qi = np.array(q0, float)
        lane.its = 0
        lane.r0 = lane.rprev = None
        lane.small_step = False
        lane.sigma = lane.control.sigma(load)

    def progress(self, lane):
        """(increments done, increments in all) of ``lane``, for its observers."""
        n = lane.run.cfg.load.increments
        return lane.b * n + lane.k, (len(lane.run.cfg.load.resolved_targets()) - 1) * n

    # -- the loop ----------------------------------------------------------------------------
    def run(self):
        t0 = time.perf_counter()
        for lane in self.lanes:
            lane.run.notify("start")
            self._guard(lane, lane.start)
        while True:
            live = [ln for ln in self.lanes if not ln.done and ln.load_target is not None]
            if not live:
                break
            if self.dirty or self.arrays is None or self.arrays.lanes != live:
                self._epoch(live)
            self._iterate(live)
        wall = time.perf_counter() - t0
        out = []
        for lane in self.lanes:
            if lane in self.handed:
                out.append(lane.result)
            else:
                lane.run.notify("close")
                out.append(lane.run.result(wall / len(self.lanes)))
        return out

    def _epoch(self, live):
        for k, ln in enumerate(live):
            ln.slot = k
        self.arrays = BatchArrays(live)
        self.dirty = False

    def _iterate(self, live):
        A = self.arrays
        q = np.concatenate([ln.qi for ln in live])
        sigma = np.array([ln.sigma for ln in live])
        x, period = A.positions(q, np.concatenate([ln.solver_base_x for ln in live]),
                                np.array([ln.solver_base_period for ln in live]))
        d, n = A.geometry(x, period)
        d0 = np.concatenate([ln.pairs.d0 for ln in live])
        solve = np.concatenate([ln.solve_mask for ln in live])
        R = A.residual(d, n, d0, solve, period, sigma)
        norm = np.sqrt(A.lane_sum(R * R, A.do))
        bond = np.concatenate([ln.pairs.bond for ln in live])
        blocked = np.concatenate([ln.blocked_mask for ln in live])
        g = A.event_values(d, d0, solve, bond, blocked, np.array([ln.run.detach_strain for ln in live]))
        cache = (x, period, d, n, d0, solve, g)
        for k, lane in enumerate(live):
            if lane.done or lane.load_target is None:
                continue
            self._guard(lane, lambda: self._newton_step(lane, k, norm[k], R[A.do[k]:A.do[k + 1]], cache))

    def _newton_step(self, lane, k, r, R, cache):
        """One Newton (or chord) step of ``lane``, or its answer if it has converged."""
        x, period, d, n, d0, solve, g = cache
        if lane.r0 is None:
            lane.r0 = r
        if r <= lane.atol or (lane.its > 0 and (r <= SNES_RTOL * lane.r0 or lane.small_step)):
            A = self.arrays
            pa, pz = A.pa[k], A.pa[k + 1]
            geo = (x[A.po[k]:A.po[k + 1]], float(period[k]), d[pa:pz], n[pa:pz], float(g[k]))
            return lane.solved(lane.qi, lane.its, geo)
        if not np.isfinite(r) or lane.its >= SNES_MAX_IT or (lane.rprev is not None and r > 1e3 * lane.r0):
            if np.isfinite(r) and r <= lane.floor:
                return lane.solved(lane.qi, lane.its)   # at the rounding floor: accepted (geometry recomputed)
            return self.handover(lane)
        if lane.refresh or (lane.rprev is not None and r > CHORD_RATE * lane.rprev):
            with event("assembly"):
                lane.solver.set_jacobian(self.arrays.jacobian(k, lane.solver, d, n, d0, solve, lane.sigma))
            lane.refresh = False
        with event("batch_solve"):
            dq = lane.solver.solve(R)
        if dq is None:
            return self.handover(lane)
        lane.qi -= dq
        lane.small_step = float(np.linalg.norm(dq)) <= SNES_STOL * float(np.linalg.norm(lane.qi))
        lane.its += 1
        lane.rprev = r

    def _guard(self, lane, fn):
        """Run a step of ``lane``'s scheme; a lane whose run ends is finished there."""
        try:
            fn()
        except RunEnded as e:
            lane.fail(e)

    # -- leaving the batch ----------------------------------------------------------------
    def handover(self, lane):
        """``lane``'s Newton failed: it leaves the batch and goes on in the scalar path from
        its last equilibrium (the failure ladder takes it from there)."""
        from .handover import continue_in_scalar_path

        self.handed.append(lane)
        lane.done = True
        self.dirty = True
        lane.result = continue_in_scalar_path(lane)
