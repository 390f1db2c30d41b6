"""The event scheme of one lane, as a state machine driven by the batch engine.

The logic is :func:`ncdtruss.schemes.advance_event` and :func:`~ncdtruss.schemes.settle`
(steps of at most ``scheme.max_step`` along the path, the first event's load by a
safeguarded secant (Anderson–Björck) iteration to ``scheme.load_tol``, the event applied and
relaxed there), cut where the scalar code solves: the lane asks the engine for an
equilibrium at a load (:meth:`Lane.ask`) and goes on in :meth:`Lane.solved` when the
engine has it. The engine solves every lane's request in one batched Newton iteration at
a time; a lane whose Newton fails leaves the batch and goes on in the scalar path, whose
failure ladder (halving, the descent path) takes it from its last equilibrium.
"""
from __future__ import annotations

import numpy as np

from ..outcomes import COMPLETED, SOLVER_FAILURE
from ..state import RunEnded
from ..element import geometry_components
from ..problem import newton_tolerances
from ..schemes import bracket_update, root_fraction
from .book import LaneBook
from .lane import LaneSolver, PairSet
from .rules import event_values

STEP, ROOT, RELAX, INIT = "step", "root", "relax", "init"
PATH_POINTS = 4     # states of the elastic path the step predictor extrapolates (a cubic: 1.10 Newton
                    # iterations per step on the default specimen; 3 points, a parabola: 1.75)


class Lane(LaneBook):
    """One specimen of the batch: its :class:`~ncdtruss.driver.Run` (set-up, observers)
    and state, its pair set and solver, and where it is in the event scheme."""

    def __init__(self, engine, run):
        self.engine, self.run, self.st = engine, run, run.state
        self.specimen, self.control, self.c0 = run.specimen, run.control, run.c0
        self.radius = run.radius
        self.rows = (self.specimen.top, self.specimen.bottom)
        self.fix_y = np.zeros(self.specimen.n, bool)
        self.fix_y[self.specimen.bottom] = True
        if self.control.name == "strain":
            self.fix_y[self.specimen.top] = True
        self.pairs = PairSet(self.st.x, self.st.period, self.st.bonds, self.radius, self.specimen.n, self.rows)
        self.build()
        self.increments = run.increments()
        self.mode = INIT
        self.load_target = None      # the load of the pending request (None: no request)
        self.done = False

    # -- structure ---------------------------------------------------------------------
    def build(self, dm=None):
        """DOF map, pattern and PETSc objects at the current positions (and the masks);
        ``dm``: the DOF map to keep (the bonds are the same: only the pair set is new)."""
        if getattr(self, "solver", None) is not None:
            self.solver.destroy()
        st = self.st
        self.solver = LaneSolver(self.specimen, self.pairs, st.x, st.period, self.control.name, self.c0, dm)
        self.solve_mask = self.blocked_mask = self.qi = None   # new arrays (the batch shares them again)
        self.solver_base_x = st.x.copy()
        self.solver_base_period = st.period
        self.atol, self.floor = newton_tolerances(self.solver_base_x, self.pairs.d0[self.pairs.bond],
                                                  self.solver.ndof, self.c0)
        self.refresh = True
        self.prev = None
        self._masks()
        self.engine.dirty = True

    def _masks(self):
        """The pairs in the solve and the blocked ones (written in place when the batch
        shares the arrays)."""
        solve = self.pairs.bond & self.solver.in_pattern
        blocked = np.isin(self.pairs.key, self.st.blocked) if len(self.st.blocked) else np.zeros(len(self.pairs), bool)
        if self.solve_mask is None:
            self.solve_mask, self.blocked_mask = solve, blocked
        else:
            self.solve_mask[:] = solve
            self.blocked_mask[:] = blocked
        self.solve_idx = np.flatnonzero(solve)       # (what the records sum over)
        self.nbonds = int(np.count_nonzero(self.pairs.bond))
        # a bond out of the solve (a rattler's) follows its length at every update
        self.rattler_bonds = self.nbonds > len(self.solve_idx)

    def evaluate(self, q):
        """Positions, period and the pair geometry (d, nx, ny) of the lane's unknowns q."""
        dm = self.solver.dm
        x = self.solver_base_x.copy()
        x.reshape(-1)[dm.free_flat] = q[: len(dm.free_flat)]
        period = float(q[dm.ldof]) if dm.ldof >= 0 else self.solver_base_period
        return (x, period) + geometry_components(x, period, self.pairs.i, self.pairs.j, self.pairs.s)

    def unknowns(self):
        """The unknowns of the current state (the layout of the current DOF map)."""
        dm = self.solver.dm
        q = np.empty(dm.ndof)
        q[: len(dm.free_flat)] = self.st.x.reshape(-1)[dm.free_flat]
        if dm.ldof >= 0:
            q[dm.ldof] = self.st.period
        return q

    # -- requests and answers ---------------------------------------------------------
    def ask(self, load, q0):
        """Ask the engine for the equilibrium at ``load`` from the iterate ``q0``."""
        self.load_target = load
        self.control.apply(self.st, None, load)
        if self.control.name == "strain":
            self.solver_base_x[self.specimen.top, 1] = self.st.x[self.specimen.top, 1]
        self.engine.ask(self, load, q0)

    def solved(self, q, its, geo=None):
        """The engine found the equilibrium of the pending request: unknowns q, and (from
        the engine's arrays) ``geo`` = (x, L, d, nx, ny, g, whether the pair set is stale)
        of that state, if it has them."""
        st = self.st
        st.newton_its = its
        st.newton_total += its
        self.load_target = None
        self.q = q.copy()
        if geo is None:
            st.x, st.period, self.d, self.nx, self.ny = self.evaluate(self.q)
            self.g = None
            stale = self.pairs.stale(st.x, st.period)
        else:
            x, st.period, self.d, self.nx, self.ny, self.g, stale = geo
            st.x = x.copy()
        if stale:        # a pair outside the set may come within R
            self.pairs = PairSet(st.x, st.period, self.pairs.bonds(), self.radius, self.specimen.n, self.rows,
                                 self.pairs.order())
            # the same bonds: the same DOF map (as the scalar path, which builds it when the
            # bonds change): the unknowns keep their layout in the middle of a step or a
            # root bracket (a map rebuilt at the new positions could differ there)
            self.build(self.solver.dm)
            self.q = self.unknowns()
            _, _, self.d, self.nx, self.ny = self.evaluate(self.q)
            self.g = None
        if self.g is None:
            self.g = self.event_value()
        getattr(self, "_after_" + self.mode)()

    def event_value(self):
        return event_values(self.pairs, self.solve_mask, self.d, self.radius, self.run.detach_strain,
                            self.blocked_mask)

    # -- the load loop ------------------------------------------------------------------
    def start(self):
        self.st.rung = 0
        self.mode = INIT
        dm = self.solver.dm
        if dm.ndof == 0 or (self.control.needs_load_path and not dm.active[self.specimen.top].all()):
            return self.engine.handover(self)   # no load path: the scalar path says what it is
        self.ask(0.0, self.unknowns())

    def _after_init(self):
        self.record(0, 0, 0, False)
        self.next_increment()

    def next_increment(self):
        for b, k, start, target, ends in self.increments:   # (a generator: it goes on where it stopped)
            if (b, k) <= self.st.position:
                continue
            self.b, self.k, self.target, self.ends = b, k, target, ends
            sc = self.run.cfg.scheme
            self.span = abs(ends[1] - ends[0])
            self.hmax, self.tol = sc.max_step * self.span, sc.load_tol * self.span
            self.sgn = 1.0 if target > start else -1.0
            self.cur, self.step, self.elastic = start, self.hmax, False
            self.plan()
            return
        self.finish(COMPLETED, "")

    def increment_done(self):
        self.st.position = (self.b, self.k)
        self.run.notify_increment(*self.engine.progress(self))
        self.next_increment()

    def plan(self):
        """The top of the scalar scheme's loop: the next step, or the end of the increment."""
        remaining = abs(self.target - self.cur)
        if remaining <= 1e-15 * max(self.span, 1.0):
            return self.increment_done()
        nxt = self.target if remaining <= self.step * (1 + 1e-9) else self.cur + self.sgn * self.step
        if self.g > 0.0:  # an event is due here already
            return self.settle(self.cur, self.elastic, self._after_pending)
        self.lo = (self.q.copy(), self.cur, self.g)
        self.nxt = nxt
        self.mode = STEP
        self.ask(nxt, self.predict(nxt))

    def predict(self, load):
        """The iterate to start from at ``load``: the polynomial through the current state
        and up to PATH_POINTS − 1 earlier states of the current elastic path (same bonds,
        same unknowns), extrapolated (Lagrange); the current state if there are none. The
        elastic path is reversible, so states from before a load reversal count too, but a
        state closer than a quarter of the step to one already used ends the list."""
        pts = [(self.cur, self.q)]
        reach = abs(load - self.cur)
        for lam, q in reversed(self.prev or ()):
            # a state too close to one used (a short step that ended just past an event, or
            # the same load on the way back after a reversal, equal but for rounding) would
            # make the extrapolation wild: weights ~ (reach / gap)^degree
            if any(abs(lam - seen) < 0.25 * reach for seen, _ in pts):
                break
            pts.append((lam, q))
        if len(pts) == 1:
            return self.q.copy()
        out = None
        for a, (la, qa) in enumerate(pts):
            w = 1.0
            for b, (lb, _) in enumerate(pts):
                if b != a:
                    w *= (load - lb) / (la - lb)
            if out is None:
                out = w * qa
            else:
                out += w * qa
        return out

    def _after_pending(self):
        if self.g > 0.0:
            raise RunEnded(SOLVER_FAILURE, f"events still pending after relaxing at load {self.cur:.6g}")
        self.plan()

    def _after_step(self):
        if self.g <= 0.0:  # no event in this step
            self.prev = ((self.prev or [])[2 - PATH_POINTS:]) + [(self.cur, self.lo[0])]
            self.elastic, self.cur = True, self.nxt
            if self.nxt == self.target:
                return self.settle(self.nxt, True, self.increment_done)
            return self.plan()
        # the step's start is on the elastic path (the predictor's, after the event too)
        self.prev = ((self.prev or [])[2 - PATH_POINTS:]) + [(self.cur, self.lo[0])]
        self.hi, self.side, self.rounds = (self.q.copy(), self.nxt, self.g), 0, 0
        self.root_next()

    # -- the first event's load: schemes.root_fraction and bracket_update, as bracket_event -----
    def root_next(self):
        (q_lo, l_lo, g_lo), (q_hi, l_hi, g_hi) = self.lo, self.hi
        if abs(l_hi - l_lo) <= self.tol or self.rounds >= 200:
            return self.finish_root()
        t = root_fraction(g_lo, g_hi, abs(l_hi - l_lo), self.tol)
        self.lam = l_lo + t * (l_hi - l_lo)
        self.mode = ROOT
        self.ask(self.lam, q_lo + t * (q_hi - q_lo))   # on the path between the ends

    def _after_root(self):
        self.rounds += 1
        lo, hi, g_lo, g_hi, self.side = bracket_update(self.lo[:2], self.hi[:2], self.lo[2], self.hi[2], self.side,
                                                       (self.q.copy(), self.lam), self.g)
        self.lo, self.hi = lo + (g_lo,), hi + (g_hi,)
        self.root_next()

    def finish_root(self):
        q_hi, l_hi, _ = self.hi
        self.q = q_hi.copy()
        self.control.apply(self.st, None, l_hi)
        if self.control.name == "strain":
            self.solver_base_x[self.specimen.top, 1] = self.st.x[self.specimen.top, 1]
        self.st.x, self.st.period, self.d, self.nx, self.ny = self.evaluate(self.q)
        self.g = self.event_value()
        self.settle(l_hi, True, self._after_event)

    def _after_event(self):
        self.cur, self.elastic = self.hi[1], False
        if self.cur == self.target:
            return self.increment_done()
        self.plan()

    # -- settle: record, update, relax (an avalanche) ---------------------------------------
    def settle(self, load, elastic, then):
        self.then, self.load_here, self.rnd = then, load, 0
        self.q_before = self.q.copy()
        self.record(self.b, self.k, 0, elastic)
        self.st.new_avalanche = True
        self._relax_or_go_on(self.update())

    def _relax_or_go_on(self, changed):
        if not (changed and self.st.last_detached):
            if changed:
                self.g = self.event_value()
            self._shift_path()
            return self.then()
        self.rnd += 1
        if self.rnd > self.run.cfg.scheme.max_rounds:
            raise RunEnded(SOLVER_FAILURE, f"avalanche at load {self.load_here:.6g} did not stop within "
                                           f"scheme.max_rounds = {self.run.cfg.scheme.max_rounds}")
        self.mode = RELAX
        self.ask(self.load_here, self.q.copy())

    def _shift_path(self):
        """After the events at one load, the elastic path goes on from the state they
        left: the states of the path before them, moved by the change the events made
        (q after − q before), predict the next step: the events change the path's
        shape little (under strain control the prediction is ~700 × closer to the
        step's equilibrium than the state alone; tests/test_batch.py). Not across a
        change of the unknowns' layout."""
        if self.prev and len(self.q) == len(self.q_before) and len(self.prev[-1][1]) == len(self.q):
            dq = self.q - self.q_before
            if dq.any():
                self.prev = [(lam, q + dq) for lam, q in self.prev]
        else:
            self.prev = None

    def _after_relax(self):
        self.record(self.b, self.k, self.rnd, False)
        self._relax_or_go_on(self.update())
