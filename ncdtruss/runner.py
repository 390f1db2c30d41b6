"""One specimen through a load history (paper section 3.2 and 4; MODEL §4–6).

Each increment: (1) the elastic equilibrium of the frozen bond set at the new load
(stage one), (2) the attach–detach update with positions held (stage two). Schemes:

* ``staggered`` (the paper): one update per increment;
* ``relaxed``: after an update that changed anything, re-solve at the same load and
  update again until nothing changes (an avalanche), then go on.

When Newton finds no equilibrium at the next load, the increment is halved (up to
``solver.max_halvings`` times). If the smallest step still fails, the frozen bond set
has passed a limit point: we follow a path that lowers the dead-load potential
U − F ȳ_top at that load (F = σL frozen at the start of each damped step; under strain
control just U), applying the attach/detach rules along it. It ends at an equilibrium
with no pending event (the run goes on), or the strain passes
``solver.runaway_strain`` (outcome ``runaway``, a result of the model), or the step
budget runs out (``solver_failure``). A load with no path to the bottom is a
``mechanism``.

Every converged equilibrium is one record (MODEL §6).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .attach_detach import update as ad_update
from .bonds import Bonds, VerletList, initial_bonds, interaction_radius, pair_keys, pairs_within
from .config import Config
from .element import geometry
from .solver import RESIDUAL_FLOOR, Equilibrium, initial_moduli, make_equilibrium
from .specimen import Specimen, generate, read_positions

OUTCOMES = ("completed", "runaway", "mechanism", "solver_failure", "interrupted")

# (name, unit, description) of every record column, in order
COLUMNS = [
    ("state", "-", "index of the equilibrium state"),
    ("branch", "-", "branch of the load history (0 = first)"),
    ("increment", "-", "increment within the branch"),
    ("round", "-", "update round at this load (relaxed scheme; 0 = first solve)"),
    ("load", "c0/ax or -", "load parameter: sigma22 target (stress control) or eps22 target (strain control)"),
    ("sigma22", "c0/ax", "macro true stress F/L"),
    ("sigma22_norm", "V_f E", "sigma22 normalized by V_f E (MODEL 7)"),
    ("F", "c0", "total vertical force on the top row"),
    ("L", "ax", "period"),
    ("H", "ay", "mean top y - mean bottom y"),
    ("eps11", "-", "ln(L/L0)"),
    ("eps22", "-", "ln(H/H0)"),
    ("eps11_eng", "-", "L/L0 - 1"),
    ("eps22_eng", "-", "H/H0 - 1"),
    ("bonds", "-", "number of bonds M in this equilibrium"),
    ("rattlers", "-", "particles out of the solve"),
    ("detachments", "-", "cumulative detachments before this state"),
    ("attachments", "-", "cumulative attachments before this state"),
    ("U", "c0 ax", "elastic energy"),
    ("W", "c0 ax", "external work, trapezoid of F dH over the states"),
    ("E_det", "c0 ax", "cumulative energy of bonds at their detachment"),
    ("D", "c0 ax", "dissipation W - U"),
    ("newton_its", "-", "Newton iterations of this solve"),
    ("rung", "-", "how this equilibrium was found: 0 Newton, 1 Newton after load-step halving, "
                  "2 energy-descent continuation (docs/stability.md)"),
]
COLUMN_NAMES = [c[0] for c in COLUMNS]
EVENT_COLUMNS = ["state", "load", "kind", "i", "j", "shift", "d", "d0", "avalanche"]


def normalization(connectivity: float, ax: float, ay: float, c0: float = 1.0) -> float:
    """V_f E (MODEL §7): c0 × (rest lengths of the λ = 0 bonds of one cell) / (ax ay),
    each bond of the infinite λ = 0 lattice counted once."""
    radius = connectivity * math.hypot(ax, ay)
    k = int(math.ceil(radius / min(ax, ay))) + 1
    total = 0.0
    for di in range(-k, k + 1):
        for dj in range(-k, k + 1):
            if (di, dj) == (0, 0):
                continue
            d = math.hypot(di * ax, dj * ay)
            if d <= radius * (1 + 1e-12):
                total += d
    return c0 * 0.5 * total / (ax * ay)


def make_specimen(cfg: Config) -> Specimen:
    s = cfg.specimen
    dmin = s.min_distance * min(s.ax, s.ay)
    if s.positions:
        return read_positions(s.positions, None, None, s.ax, s.ay, dmin)
    return generate(s.nx, s.ny, s.disorder, specimen_seed(s.seed, s.index), s.ax, s.ay, dmin)


def specimen_seed(seed: int, index: int = -1):
    """The seed of a lone specimen (``index = -1``) or of specimen ``index`` of an
    ensemble: the ``index``-th child of ``SeedSequence(seed).spawn`` (MODEL §1), so any
    specimen of an ensemble can be regenerated alone."""
    if index < 0:
        return seed
    return np.random.SeedSequence(seed, spawn_key=(index,))


@dataclass
class Result:
    """What a run returns: records as arrays, the event log, and a summary."""
    records: dict
    events: dict
    summary: dict
    specimen: Specimen = None
    bonds: Bonds = None
    positions: np.ndarray = None
    period: float = None

    @property
    def outcome(self) -> str:
        return self.summary["outcome"]

    def __getitem__(self, name):
        return self.records[name]


class Runner:
    """State of one specimen through its history. Use :func:`run`."""

    def __init__(self, cfg: Config, specimen: Specimen | None = None, progress=None, observers=(),
                 hooks=(), comm=None):
        self.cfg = cfg
        # a PETSc communicator with several processes: the equilibrium is distributed
        # over them (ncdtruss.distributed); everything else is replicated
        self.comm = comm
        self._solver_kw = dict(linear=cfg.solver.linear, direct_max_dofs=cfg.solver.direct_max_dofs,
                               comm=comm)
        self.linear_fallbacks = 0
        # callables ``hook(runner, done, total)`` after every completed increment (where a
        # run may be checkpointed: see :mod:`ncdtruss.checkpoint`)
        self.hooks = list(hooks)
        self.position = (0, 0)  # (branch, increment) of the last completed increment
        # objects with ``on_state(runner, row)``, called after every recorded state
        # (``runner.x``, ``runner.period``, ``runner.bonds`` are that state's), and an
        # optional ``close(runner)`` at the end of the run
        self.observers = list(observers)
        # bonds detached / attached by the updates since the last recorded state
        self.detached_since = []
        self.attached_since = []
        self.specimen = sp = specimen if specimen is not None else make_specimen(cfg)
        self.c0 = cfg.material.c0
        self.control = cfg.load.control
        self.radius = interaction_radius(cfg.specimen.connectivity, sp.ax, sp.ay)
        self.bonds = initial_bonds(sp.positions, sp.period0, self.radius)
        self.initial_bonds = self.bonds
        self.verlet = VerletList(self.radius)   # the attach test's candidate pairs
        self.x = sp.positions.copy()
        self.period = sp.period0
        self.h0 = self._height(self.x)
        self.vfe = normalization(cfg.specimen.connectivity, sp.ax, sp.ay, self.c0)
        self.scale = self.vfe if cfg.load.stress_units == "normalized" else 1.0
        self.blocked = np.zeros(0, np.int64)
        self.eq = None
        self.rows = []
        self.events = []
        self.n_det = 0
        self.n_att = 0
        self.e_det = 0.0
        self.work = 0.0
        self.outcome = None
        self.reason = ""
        self.load = 0.0
        self.where = (0, 0, 0)
        self.newton_total = 0
        self._last_detached = False
        self._its = 0
        self._rung = 0
        self._elastic_since_record = False
        self.avalanche = 0          # id of the current avalanche (events at one load)
        self._new_avalanche = True
        self.rungs = {"halvings": 0, "continuations": 0, "descent_steps": 0}
        self.progress = progress
        self._top_y0 = sp.positions[sp.top, 1].copy()
        # largest move of one descent step: a small fraction of the smallest rest length
        self.max_move = 0.05 * float(self.bonds.d0.min()) if len(self.bonds) else 0.05 * min(sp.ax, sp.ay)
        self._top_flat = 2 * sp.top + 1

    # -- helpers ------------------------------------------------------------
    def _height(self, x):
        sp = self.specimen
        return float(x[sp.top, 1].mean() - x[sp.bottom, 1].mean())

    def equilibrium(self) -> Equilibrium:
        if self.eq is None:
            # the DOF map depends on the positions it was built at (rigidity of each
            # particle); a checkpoint keeps them so that a restart rebuilds the same map
            self._eq_built = (self.x.copy(), self.period)
            self.eq = make_equilibrium(self.specimen, self.bonds, self.x, self.period, self.control, self.c0,
                                       **self._solver_kw)
        return self.eq

    def _drop_eq(self):
        if self.eq is not None:
            self.linear_fallbacks += int(self.eq.fell_back)
            self.eq.destroy()
            self.eq = None

    def _apply_load(self, load):
        """Set the load parameter; under strain control move the top row's y."""
        self.load = load
        if self.control == "strain":
            y = self._top_y0 + self.h0 * (math.exp(load) - 1.0)
            self.x[self.specimen.top, 1] = y
            if self.eq is not None:
                self.eq.set_prescribed(self._top_flat, y)

    def _sigma(self, load):
        return load * self.scale

    def _finish(self, outcome, reason=""):
        if self.outcome is None:
            self.outcome, self.reason = outcome, reason

    # -- stage one: equilibrium -------------------------------------------------
    def try_solve(self, load) -> bool:
        """Equilibrium of the frozen bond set at ``load``; keeps the old state on failure."""
        saved = self.x.copy(), self.period, self.load
        self._apply_load(load)
        eq = self.equilibrium()
        if self.control == "stress" and not eq.top_loaded:
            self._no_load_path(load)
            return False
        q0 = eq.pack(self.x, self.period)
        q, ok, reason, its = eq.solve(q0, self._sigma(load))
        self._its = its
        self.newton_total += its
        if ok:
            self.x, self.period = eq.unpack(q)
            return True
        self.x, self.period = saved[0], saved[1]
        self._apply_load(saved[2])
        self.load = saved[2]
        self._last_reason = reason
        if reason == -4 and not np.isfinite(eq.residual(q0, self._sigma(load))).all():
            self._finish("solver_failure", f"non-finite residual (NaN/Inf) in the state at load {load:.6g}"
                                           f"{self._nonfinite_where()}")
        return False

    def _no_load_path(self, load):
        """A top-row particle with no bond path to the bottom cannot carry its share of
        the load: at the start that is a mechanism; once loaded, the specimen has come
        apart (the dead load accelerates it away), so the flow does not stop: runaway."""
        lost = self.specimen.top[~self.eq.dm.active[self.specimen.top]]
        if not self.rows:
            self._finish("mechanism", f"top-row particle {lost[0]} has no load path to the bottom "
                                      f"(load {load:.6g})")
        else:
            self._finish("runaway", f"separation at sigma22 = {self._sigma(load):.6g}: top-row particle "
                                    f"{lost[0]} lost its load path to the bottom")

    def _nonfinite_where(self):
        """Where a non-finite value comes from, for the failure message."""
        bad = np.flatnonzero(~np.isfinite(self.x).all(axis=1))
        if len(bad):
            return f": particle {bad[0]} has a non-finite position"
        b = self.bonds
        _, d, _ = geometry(self.x, self.period, b.i, b.j, b.shift)
        z = np.flatnonzero(~(d > 0) | ~(b.d0 > 0))
        if len(z):
            k = z[0]
            return f": bond ({b.i[k]}, {b.j[k]}, shift {b.shift[k]}) has length {d[k]:.3g}, rest length {b.d0[k]:.3g}"
        return ""

    # -- stage two: attach/detach ------------------------------------------------
    def apply_rules(self) -> bool:
        eq = self.equilibrium()
        state = len(self.rows) - 1
        up = ad_update(self.x, self.period, self.bonds, eq.dm.active_bonds, self.radius,
                       self.cfg.material.detach_strain, self.c0, max(state, 0), self.blocked,
                       self.cfg.scheme.reattach, candidates=self.verlet)
        self.blocked = up.blocked
        self._last_detached = len(up.detached) > 0
        if up.changed:
            if self._new_avalanche:
                self.avalanche += 1
                self._new_avalanche = False
            self.n_det += len(up.detached)
            self.n_att += len(up.attached)
            self.e_det += up.detached_energy
            if len(up.detached):
                self.detached_since.append(up.detached)
            if len(up.attached):
                self.attached_since.append(up.attached)
            if len(up.detached):
                dt = up.detached
                self.events.append((np.full(len(dt), state), np.full(len(dt), self.load), np.zeros(len(dt), int),
                                    dt.i, dt.j, dt.shift, up.detached_length, dt.d0,
                                    np.full(len(dt), self.avalanche)))
            if len(up.attached):
                at = up.attached
                self.events.append((np.full(len(at), state), np.full(len(at), self.load), np.ones(len(at), int),
                                    at.i, at.j, at.shift, at.d0, at.d0, np.full(len(at), self.avalanche)))
            self.bonds = up.bonds
            self._drop_eq()
        else:
            self.bonds = up.bonds  # rattler rest lengths may have followed
        return up.changed

    # -- records --------------------------------------------------------------
    def record(self, branch, increment, rnd):
        eq = self.equilibrium()
        sp = self.specimen
        if self.control == "stress":
            sigma = self._sigma(self.load)
            force = sigma * self.period
        else:
            forces, _ = eq.particle_forces(self.x, self.period)
            force = float(forces[sp.top, 1].sum())
            sigma = force / self.period
        h = self._height(self.x)
        u = eq.energy(eq.pack(self.x, self.period))
        if self.rows:
            prev = self.rows[-1]
            if self._elastic_since_record:
                # along an equilibrium path with a frozen bond set dU = F dH exactly (the
                # bottom is fixed in y and the seam carries no net force): the event scheme
                # gets W without quadrature error between events
                self.work += u - prev["U"]
            else:
                self.work += 0.5 * (prev["F"] + force) * (h - prev["H"])
        self._elastic_since_record = False
        l0 = sp.period0
        row = dict(state=len(self.rows), branch=branch, increment=increment, round=rnd, load=self.load,
                   sigma22=sigma, sigma22_norm=sigma / self.vfe if self.vfe > 0 else math.nan, F=force, L=self.period, H=h,
                   eps11=math.log(self.period / l0), eps22=math.log(h / self.h0),
                   eps11_eng=self.period / l0 - 1.0, eps22_eng=h / self.h0 - 1.0,
                   bonds=len(self.bonds), rattlers=eq.dm.n_rattlers, detachments=self.n_det,
                   attachments=self.n_att, U=u, W=self.work, E_det=self.e_det, D=self.work - u,
                   newton_its=getattr(self, "_its", 0), rung=self._rung)
        # (sigma22_norm is NaN by definition when the lambda = 0 lattice has no bonds: V_f E = 0)
        if not all(math.isfinite(v) for k, v in row.items() if isinstance(v, float)
                   and not (k == "sigma22_norm" and self.vfe == 0)):
            self._finish("solver_failure", f"non-finite value in the state at load {self.load:.6g}")
            return False
        self.rows.append(row)
        for ob in self.observers:
            ob.on_state(self, row)
        self.detached_since, self.attached_since = [], []
        if self.control == "stress" and abs(row["eps22"]) > self.cfg.solver.runaway_strain:
            self._finish("runaway", f"runaway at sigma22 = {sigma:.6g}: |eps22| = {abs(row['eps22']):.4g} "
                                    f"passed solver.runaway_strain = {self.cfg.solver.runaway_strain}")
            return False
        return True

    # -- continuation past a limit point -------------------------------------------
    def _strain_now(self):
        return math.log(self._height(self.x) / self.h0)

    def continuation(self, load) -> bool:
        """Damped descent at fixed load with the rules applied along the path."""
        self.rungs["continuations"] += 1
        self._elastic_since_record = False  # a jump with events: W by the trapezoid
        so = self.cfg.solver
        self._apply_load(load)
        sigma = self._sigma(load)
        mu = 1e-2
        tol = 1e-7 * self.c0
        since_try = 0
        wait = 0  # descent steps before the next Newton try (doubles after each failed try)
        for step in range(so.continuation_steps):
            eq = self.equilibrium()
            if self.control == "stress" and not eq.top_loaded:
                self._no_load_path(load)
                return False
            if eq.ndof == 0:
                self._finish("mechanism", "no particle is left in the solve")
                return False
            q = eq.pack(self.x, self.period)
            q1, accepted, rnorm = eq.descent_step(q, sigma, mu, self.max_move)
            self.rungs["descent_steps"] += 1
            since_try += 1
            if accepted:
                self.x, self.period = eq.unpack(q1)
                mu = max(mu / 3.0, 1e-8)
                changed = self.apply_rules()
                if self.control == "stress" and abs(self._strain_now()) > so.runaway_strain:
                    self._finish("runaway", f"runaway at sigma22 = {sigma:.6g}: the flow at fixed load carried "
                                            f"|eps22| past solver.runaway_strain = {so.runaway_strain}")
                    return False
            else:
                mu *= 4.0
                changed = False
                if not math.isfinite(rnorm):
                    self._finish("solver_failure", f"non-finite residual (NaN/Inf) in the descent at load "
                                                   f"{load:.6g}{self._nonfinite_where()}")
                    return False
                if rnorm <= RESIDUAL_FLOOR * self.c0:  # no step lowers the energy: at the floor
                    mu = 1e-2
                    if not self.apply_rules():
                        self._its = 0
                        return True
                    continue
                if mu > 1e12:
                    self._finish("solver_failure", f"the descent at load {load:.6g} stalled "
                                                   f"(|R| = {rnorm:.3g})")
                    return False
            if accepted and not changed and rnorm <= RESIDUAL_FLOOR * self.c0:
                return True  # the descent itself reached an equilibrium (to the floor)
            if not changed and (rnorm < tol or since_try >= 25) and since_try >= wait:
                since_try = 0
                if self.try_solve(load):
                    wait = 0
                    if not self.apply_rules():
                        return True
                else:  # Newton cannot finish here (a floppy mode): descend longer before trying again
                    wait = max(1, 2 * wait)
        self._finish("solver_failure", f"no equilibrium at load {load:.6g} after "
                                       f"{so.continuation_steps} descent steps")
        return False

    def settle(self, load, branch, increment) -> bool:
        """Record the equilibrium just found and run the scheme's updates at this load."""
        if not self.record(branch, increment, 0):
            return False
        self._new_avalanche = True
        changed = self.apply_rules()
        if self.cfg.scheme.name == "staggered":
            return True
        rnd = 0
        # an update that only attached bonds (at zero strain) leaves the equilibrium and
        # every event test as they were: no re-solve is needed
        while changed and self._last_detached:
            rnd += 1
            if rnd > self.cfg.scheme.max_rounds:
                self._finish("solver_failure", f"avalanche at load {load:.6g} did not stop within "
                                               f"scheme.max_rounds = {self.cfg.scheme.max_rounds}")
                return False
            self._rung = 0
            if not self.try_solve(load):
                if self.outcome is not None or not self.continuation(load):
                    return False
                self._rung = 2
            if not self.record(branch, increment, rnd):
                return False
            changed = self.apply_rules()
        return True

    def advance(self, start, target, branch, increment) -> bool:
        """Go from ``start`` to ``target`` (one increment), halving the step on failure."""
        cur, step, halvings = start, target - start, 0
        while True:
            remaining = target - cur
            nxt = target if abs(remaining) <= abs(step) * (1 + 1e-9) else cur + step
            self._rung = 1 if halvings else 0
            if self.try_solve(nxt):
                if not self.settle(nxt, branch, increment):
                    return False
                if nxt == target:
                    return True
                cur = nxt
                continue
            what = self._after_failed_solve(nxt, branch, increment, halvings)
            if what == "stop":
                return False
            if what == "halve":
                step *= 0.5
                halvings += 1
                continue
            if nxt == target:
                return True
            cur = nxt

    def _after_failed_solve(self, load, branch, increment, halvings) -> str:
        """The ladder after Newton failed at ``load``: halve the step while halvings are
        left ("halve"), else the descent path, then record and settle there ("settled");
        "stop" when the run has ended."""
        if self.outcome is not None:
            return "stop"
        if halvings < self.cfg.solver.max_halvings:
            self.rungs["halvings"] += 1
            return "halve"
        if not self.continuation(load):
            return "stop"
        self._rung = 2
        return "settled" if self.settle(load, branch, increment) else "stop"

    # -- the event scheme (MODEL §5) ------------------------------------------------
    def event_value(self, cand) -> float:
        """max over the pending-event functions at the current state: the largest bond
        strain minus S (active bonds, tension), and (R − d)/R over the non-bonded candidate
        pairs. Negative: no event is due; the first to reach zero is the next event."""
        eq = self.equilibrium()
        b = self.bonds
        ab = eq.dm.active_bonds
        g = -math.inf
        if ab.any():
            _, d, _ = geometry(self.x, self.period, b.i[ab], b.j[ab], b.shift[ab])
            g = float(np.max((d - b.d0[ab]) / b.d0[ab])) - self.cfg.material.detach_strain
        if len(cand[0]):
            _, d, _ = geometry(self.x, self.period, *cand)
            g = max(g, float(np.max((self.radius - d) / self.radius)))
        return g

    def _candidates(self):
        """Non-bonded pairs that may come within R during the next step (a Verlet list
        with a skin of 0.2 R, checked against the largest displacement of the step)."""
        n = self.specimen.n
        ci, cj, cs, _ = pairs_within(self.x, self.period, 1.2 * self.radius)
        keys = pair_keys(ci, cj, cs, n)
        new = ~np.isin(keys, self.bonds.keys(n))
        if self.cfg.scheme.reattach == "after_leaving" and len(self.blocked):
            new &= ~np.isin(keys, self.blocked)
        return ci[new], cj[new], cs[new]

    def advance_event(self, start, target, branch, increment) -> bool:
        """From the equilibrium at ``start`` to ``target``: steps of at most
        ``scheme.max_step`` (of the branch); when the event functions change sign within a
        step, the load of the first event is found by a safeguarded secant (Illinois)
        iteration to ``scheme.load_tol``, each evaluation one Newton solve warm-started from
        the nearer end of the bracket; the event is applied there and relaxed at that load
        (an avalanche), and the path goes on."""
        sc = self.cfg.scheme
        a, z = self._branch_ends
        span = abs(z - a)
        hmax = sc.max_step * span
        tol = sc.load_tol * span
        sgn = 1.0 if target > start else -1.0
        cur = start
        step = hmax
        halvings = 0
        while True:
            if self.outcome is not None:
                return False
            remaining = abs(target - cur)
            if remaining <= 1e-15 * max(span, 1.0):
                return True
            nxt = target if remaining <= step * (1 + 1e-9) else cur + sgn * step
            lo_state = (self.x.copy(), self.period, cur)
            cand = self._candidates()
            g_lo = self.event_value(cand)
            if g_lo > 0.0:  # an event is due here already (e.g. after the descent path)
                if not self.settle(cur, branch, increment):
                    return False
                if self.event_value(self._candidates()) > 0.0:
                    self._finish("solver_failure", f"events still pending after relaxing at load {cur:.6g}")
                    return False
                continue
            self._rung = 1 if halvings else 0
            if not self.try_solve(nxt):
                what = self._after_failed_solve(nxt, branch, increment, halvings)
                if what == "stop":
                    return False
                if what == "halve":
                    step *= 0.5
                    halvings += 1
                else:
                    cur, step, halvings = nxt, hmax, 0
                continue
            moved = 2.0 * float(np.hypot(*(self.x - lo_state[0]).T).max()) + abs(self.period - lo_state[1])
            if moved > 0.2 * self.radius:  # two particles may have closed the skin: rebuild the list
                cand = self._candidates()
            g_hi = self.event_value(cand)
            if g_hi <= 0.0:  # no event in this step
                self._elastic_since_record = True
                cur = nxt
                if nxt == target:
                    return self.settle(nxt, branch, increment)
                continue
            hi = self._bracket_event(lo_state, (self.x.copy(), self.period, nxt), g_lo, g_hi, cand, tol)
            if hi is None:
                return False
            self._elastic_since_record = True
            if not self.settle(hi, branch, increment):
                return False
            cur = hi
            if hi == target:
                return True

    def _bracket_event(self, lo, hi, g_lo, g_hi, cand, tol):
        """Shrink [lo, hi] (g_lo <= 0 < g_hi) to width <= tol; leave the runner in the
        equilibrium at the right end (the event just happened) and return its load."""
        side = 0
        for _ in range(200):
            if abs(hi[2] - lo[2]) <= tol:
                break
            if hi[0] is None:  # the right end has no equilibrium: bisect from the left end
                t = 0.5
            else:  # Illinois: secant on the two ends, halving the weight of an end kept twice
                t = g_lo / (g_lo - g_hi) if g_hi != g_lo else 0.5
                t = min(max(t, 0.02), 0.98)
            lam = lo[2] + t * (hi[2] - lo[2])
            near = lo if (t < 0.5 or hi[0] is None) else hi
            self.x, self.period = near[0].copy(), near[1]
            if not self.try_solve(lam):
                if self.outcome is not None:
                    return None
                hi = (None, None, lam)  # no equilibrium there: the event (or a limit point) is before
                g_hi = abs(g_lo) + 1.0
                side = 0
                continue
            g = self.event_value(cand)
            state = (self.x.copy(), self.period, lam)
            if g > 0.0:
                hi, g_hi = state, g
                if side == 1:
                    g_lo *= 0.5
                side = 1
            else:
                lo, g_lo = state, g
                if side == -1 and hi[0] is not None:
                    g_hi *= 0.5
                side = -1
        if hi[0] is None:  # the right end has no state: solve there from the left end
            self.x, self.period = lo[0].copy(), lo[1]
            if not self.try_solve(hi[2]):
                if self.outcome is not None or not self.continuation(hi[2]):
                    return None
            return hi[2]
        self.x, self.period = hi[0].copy(), hi[1]
        self._apply_load(hi[2])
        return hi[2]

    def run(self) -> Result:
        """Run the load history from the start, or from ``self.position`` after
        :func:`ncdtruss.checkpoint.restore`."""
        t0 = time.perf_counter()
        cfg = self.cfg
        sp = self.specimen
        if not hasattr(self, "moduli"):
            # under stress control the run's first topology is the moduli's (same bonds,
            # positions and boundary conditions): reuse it
            reuse = self.control == "stress" and self.bonds is self.initial_bonds and self.eq is None
            self.moduli = initial_moduli(sp, self.initial_bonds, self.c0,
                                         eq=self.equilibrium() if reuse else None, **self._solver_kw)
        e22, nu = self.moduli
        targets = cfg.load.resolved_targets()
        nb = len(targets) - 1
        n = cfg.load.increments
        total = nb * n
        b0, k0 = self.position
        done = b0 * n + k0
        try:
            if not self.rows:
                if not self.try_solve(0.0):
                    self._finish("mechanism", "no equilibrium of the initial bond set at zero load")
                else:
                    self.record(0, 0, 0)
            for b in range(nb):
                if self.outcome is not None:
                    break
                a, z = targets[b], targets[b + 1]
                for k in range(1, n + 1):
                    if (b, k) <= (b0, k0):
                        continue
                    start = a + (z - a) * (k - 1) / n
                    target = z if k == n else a + (z - a) * k / n  # the branch ends exactly on its target
                    self._branch_ends = (a, z)
                    step_fn = self.advance_event if cfg.scheme.name == "event" else self.advance
                    if not step_fn(start, target, b, k):
                        break
                    done += 1
                    self.position = (b, k)
                    if self.progress is not None:
                        self.progress(done, total)
                    for hook in self.hooks:
                        hook(self, done, total)
        except KeyboardInterrupt:
            self._finish("interrupted", f"interrupted at load {self.load:.6g}; records up to the last state kept")
        except Exception as e:  # a PETSc error or the like: keep what was computed
            self._finish("solver_failure", f"{type(e).__name__} at load {self.load:.6g}: {e}")
        self._finish("completed")
        wall = time.perf_counter() - t0
        for ob in self.observers:
            if hasattr(ob, "close"):
                ob.close(self)
        self._drop_eq()
        return self._result(e22, nu, wall)

    def _direction_stats(self, events, records):
        """Loading-direction dependence of the events (paper 4.2, item 5): the share of
        "horizontal" bonds (|cos| > 1/sqrt 2 in the initial geometry) among all initial
        bonds, among detached and among attached bonds; and the stress of the first
        detachment (the onset of plasticity)."""
        sp = self.specimen
        x0 = sp.positions

        def horizontal(i, j, s):
            r = x0[j] - x0[i]
            r[:, 0] += s * sp.period0
            return np.abs(r[:, 0]) > np.abs(r[:, 1])

        b = self.initial_bonds
        out = {"horizontal_bond_fraction": float(horizontal(b.i, b.j, b.shift).mean()) if len(b) else None}
        for kind in ("detach", "attach"):
            m = events["kind"] == kind if len(events["state"]) else np.zeros(0, bool)
            out[f"{kind}ed_horizontal_fraction"] = (
                float(horizontal(events["i"][m], events["j"][m], events["shift"][m]).mean()) if m.any() else None)
        det = records["detachments"] if len(records["state"]) else np.zeros(0)
        first = np.flatnonzero(det > 0)
        # the state before the first one that counts a detachment is where it happened
        out["first_detachment_sigma22"] = float(records["sigma22"][first[0] - 1]) if len(first) else None
        return out

    def partial_result(self) -> Result:
        """The records so far (for writing a run that is still going)."""
        e22, nu = self.moduli
        return self._result(e22, nu, 0.0)

    def _result(self, e22, nu, wall):
        records = {c: np.array([r[c] for r in self.rows]) for c in COLUMN_NAMES}
        for c in ("state", "branch", "increment", "round", "bonds", "rattlers", "detachments",
                  "attachments", "newton_its", "rung"):
            records[c] = records[c].astype(np.int64)
        if self.events:
            cols = [np.concatenate([e[k] for e in self.events]) for k in range(len(EVENT_COLUMNS))]
        else:
            cols = [np.zeros(0)] * len(EVENT_COLUMNS)
        events = dict(zip(EVENT_COLUMNS, cols))
        events["kind"] = np.where(np.asarray(events["kind"]) == 0, "detach", "attach") if len(cols[0]) else np.zeros(0, str)
        for c in ("state", "i", "j", "shift", "avalanche"):
            events[c] = np.asarray(events[c], dtype=np.int64)
        last = self.rows[-1] if self.rows else None
        s = self.cfg
        summary = {
            "outcome": self.outcome or "running",
            "reason": self.reason,
            "scheme": s.scheme.name,
            "control": s.load.control,
            "particles": self.specimen.n,
            "initial_bonds": int(self.rows[0]["bonds"]) if self.rows else len(self.bonds),
            "final_bonds": len(self.bonds),
            "E22": e22,
            "E22_norm": e22 / self.vfe if self.vfe > 0 else math.nan,
            "nu": nu,
            "VfE": self.vfe,
            # conditioning: the stiffest bond is c0/d0_min, the softest c0/d0_max
            "min_rest_length": float(self.initial_bonds.d0.min()) if len(self.initial_bonds) else None,
            "stiffness_contrast": float(self.initial_bonds.d0.max() / self.initial_bonds.d0.min())
            if len(self.initial_bonds) else None,
            "detachments": self.n_det,
            "attachments": self.n_att,
            "states": len(self.rows),
            "newton_iterations": self.newton_total,
            "rungs": dict(self.rungs),
            # topologies whose iterative linear solve failed and went on with MUMPS
            "linear_fallbacks": self.linear_fallbacks + int(self.eq is not None and self.eq.fell_back),
            "processes": 1 if self.comm is None else self.comm.getSize(),
            "wall_time_s": wall,
        }
        if last is not None:
            summary.update({
                "final_load": last["load"],
                "final_sigma22": last["sigma22"],
                "residual_eps11": last["eps11"],
                "residual_eps22": last["eps22"],
                "plastic_energy": last["W"] - last["U"],
                "E_det": last["E_det"],
                "plastic_poisson": (-last["eps11"] / last["eps22"]) if last["eps22"] != 0 else float("nan"),
            })
        if self.outcome == "runaway":
            summary["runaway_sigma22"] = self._sigma(self.load)
        summary.update(self._direction_stats(events, records))
        return Result(records, events, summary, self.specimen, self.bonds, self.x.copy(), self.period)


def run(cfg: Config | None = None, specimen: Specimen | None = None, progress=None, observers=()) -> Result:
    """Run one specimen through ``cfg``'s load history; returns a :class:`Result`.

    >>> from ncdtruss import Config, run
    >>> res = run(Config())                    # the paper's defaults
    >>> res.summary["outcome"], res["sigma22"][-1]
    """
    from .config import Config as _C

    cfg = (cfg or _C()).validate()
    return Runner(cfg, specimen, progress, observers).run()
