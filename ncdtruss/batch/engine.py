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

import math
import time

import numpy as np

from .._petsc import event
from ..moduli import initial_moduli
from ..newton import CHORD_RATE, SNES_MAX_IT, SNES_RTOL, SNES_STOL  # (a slower chord step: refactor at the next)
from ..outcomes import INTERRUPTED
from ..state import RunEnded
from .arrays import BatchArrays
from .scheme import Lane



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
        if lane.qi is None or len(lane.qi) != len(q0):
            lane.qi = np.array(q0, float)      # a new layout: the next epoch shares it
            self.dirty = True
        else:
            lane.qi[:] = q0                    # in the batch's arrays
        lane.its, lane.r0, lane.rprev, lane.small_step = 0, np.inf, np.inf, False
        lane.sigma = lane.control.sigma(load)
        A = self.arrays
        if A is not None and getattr(lane, "epoch", None) is A:
            k = lane.slot
            A.sigma[k], A.its[k], A.r0[k], A.rprev[k], A.small[k] = lane.sigma, 0, np.inf, np.inf, False

    def progress(self, lane):
        """(increments done, increments in all) of ``lane``, for its observers."""
        n = lane.run.cfg.load.increments
        return lane.b * n + lane.k, (len(lane.run.cfg.load.resolved_targets()) - 1) * n

    # -- the loop ----------------------------------------------------------------------------
    def run(self):
        """Every lane to its end; the results in the order of the runs. Ctrl-C ends every
        lane with the outcome ``interrupted`` (the states recorded so far kept)."""
        t0 = time.perf_counter()
        try:
            for lane in self.lanes:
                lane.run.notify("start")
                self._guard(lane, lane.start)
            while True:
                live = [ln for ln in self.lanes if not ln.done]
                if not live:
                    break
                if self.dirty or self.arrays is None or len(self.arrays.lanes) != len(live):
                    self._epoch(live)
                self._iterate(live)
        except KeyboardInterrupt:
            for lane in self.lanes:
                if not lane.done:
                    lane.finish(INTERRUPTED, f"interrupted at load {lane.st.load:.6g}; records up to the last "
                                             "state kept")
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
        self.dirty = False
        if self.arrays is not None:
            self.arrays.save_lanes()
        self.arrays = BatchArrays(live)
        for k, ln in enumerate(live):
            ln.slot, ln.epoch = k, self.arrays

    def _iterate(self, live):
        """One Newton iteration of every lane: the residuals of all in one go (and the event
        values, if a lane has its answer), then the converged lanes go on with their schemes
        and the others take a step."""
        A = self.arrays
        x, period = A.positions(A.q, A.base_x, A.base_period)
        with event("kernels"):
            d, nx, ny = A.geometry(x, period)
        R = A.residual(d, nx, ny, A.d0, A.solve, period, A.sigma)
        r = np.sqrt(A.dof_sum(R * R))
        its, r0, conv, slow, stepping, answering = (self._verdict_one if len(live) == 1 else self._verdicts)(A, r)
        g = stale = None          # (what only the answers read)
        if len(answering):
            g = A.event_values(d, A.d0, A.solve, A.bond, A.blocked)
            stale = A.stale(x, period)
        cache = (x, period, d, nx, ny, g, r, stale)
        for k in answering:
            lane = live[k]
            if not lane.done:
                self._guard(lane, lambda: self._answer(lane, k, bool(conv[k]), int(its[k]), cache))
        if len(stepping):
            self._steps(live, stepping, R, r, r0, slow, cache)

    @staticmethod
    def _verdicts(A, r):
        """SNES's tests on every lane's residual norm r: (iterations so far, |R0|,
        converged, chord too slow, the lanes to step, the lanes with an answer)."""
        its = A.its.copy()
        started = its > 0
        r0 = np.where(started, A.r0, r)
        conv = (r <= A.atol) | (started & ((r <= SNES_RTOL * r0) | A.small))
        bad = ~conv & (~np.isfinite(r) | (its >= SNES_MAX_IT) | (started & (r > 1e3 * r0)))
        return its, r0, conv, r > CHORD_RATE * A.rprev, np.flatnonzero(~conv & ~bad), np.flatnonzero(conv | bad)

    @staticmethod
    def _verdict_one(A, r):
        """:meth:`_verdicts` of a batch of one lane, on Python floats (the same tests: a
        lone specimen's Newton iterations cost a few µs less each)."""
        its, rk = int(A.its[0]), float(r[0])
        started = its > 0
        r0k = float(A.r0[0]) if started else rk
        conv = rk <= A.atol[0] or (started and (rk <= SNES_RTOL * r0k or bool(A.small[0])))
        bad = not conv and (not math.isfinite(rk) or its >= SNES_MAX_IT or (started and rk > 1e3 * r0k))
        done = conv or bad
        return [its], (A.r0 if started else r), [conv], [rk > CHORD_RATE * A.rprev[0]], [] if done else [0], \
            [0] if done else []

    def _answer(self, lane, k, converged, its, cache):
        x, period, d, nx, ny, g, r, stale = cache
        A = self.arrays
        if not converged:
            if np.isfinite(r[k]) and r[k] <= A.floor[k]:
                return lane.solved(lane.qi, its)   # at the rounding floor: accepted
            return self.handover(lane)
        pa, pz = A.pa[k], A.pa[k + 1]
        lane.solved(lane.qi, its, (x[A.po[k]:A.po[k + 1]], float(period[k]), d[pa:pz], nx[pa:pz], ny[pa:pz],
                                   float(g[k]), bool(stale[k])))

    def _steps(self, live, stepping, R, r, r0, slow, cache):
        """One Newton (or chord) step of each lane in ``stepping``: a new factorization of
        a lane whose bond set changed or whose chord's rate is slower than CHORD_RATE, one
        triangular solve each (into the batch's ``sol``), then the updates of all at once."""
        d, nx, ny = cache[2:5]
        A = self.arrays
        A.rhs[:] = R
        ok = np.zeros(len(live), bool)
        for k in stepping:
            lane = live[k]
            if lane.refresh or slow[k]:
                with event("assembly"):
                    lane.solver.set_jacobian(A.jacobian(k, lane.solver, d, nx, ny, A.d0, A.solve, lane.sigma))
                lane.refresh = False
            with event("batch_solve"):
                solved = lane.solver.solve()
            if solved:
                ok[k] = True
            else:
                self._guard(lane, lambda: self.handover(lane))
        if len(live) == 1 and ok[0] and len(A.dof_nonempty_at):    # (one lane: the same updates on scalars)
            A.q -= A.sol
            z = A.dof_nonempty_at
            A.small[0] = np.add.reduceat(A.sol * A.sol, z)[0] <= SNES_STOL ** 2 * np.add.reduceat(A.q * A.q, z)[0]
            A.its[0] += 1
            A.rprev[0], A.r0[0] = r[0], r0[0]
            return
        if len(stepping) == len(live) and ok.all():
            A.q -= A.sol
        else:
            on = ok[A.dof_lane]
            A.q[on] -= A.sol[on]
        dq2 = A.dof_sum(A.sol * A.sol)
        q2 = A.dof_sum(A.q * A.q)
        A.small[ok] = (dq2 <= SNES_STOL ** 2 * q2)[ok]
        A.its[ok] += 1
        A.rprev[ok] = r[ok]
        A.r0[ok] = r0[ok]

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
        if lane.result.outcome == INTERRUPTED:   # Ctrl-C in the scalar path: stop the batch
            raise KeyboardInterrupt
