"""One specimen through a load history (the paper's sections 3.2 and 4).

A :class:`Run` is the set-up of one specimen (configuration, specimen, control
strategy, scheme, the live topology cache, observers) and its
:class:`~ncdtruss.state.RunState`; :meth:`Run.run` is the load loop: for every increment
of every branch it calls the scheme (:data:`ncdtruss.schemes.SCHEMES`), which records
every equilibrium on the way; a run that ends early raises
:class:`~ncdtruss.state.RunEnded` from where it ends, and the loop records the outcome.

Observers are objects with any of ``start(run)``, ``on_state(run, row)`` (after every
recorded state; ``run.state`` is that state), ``on_increment(run, done, total)`` (after
every completed increment, where a run may be checkpointed) and ``close(run)``.
"""
from __future__ import annotations

import time

import numpy as np

from ._petsc import event
from .budget import Budget
from .bonds import VerletList, check_radius, initial_bonds_and_near, interaction_radius, pairs_within
from .config import Config
from .control import make_control
from .moduli import initial_moduli, normalization
from .outcomes import COMPLETED, INTERRUPTED, MECHANISM, SOLVER_FAILURE
from .records import build_result, initial_bond_stats, record_state
from .schemes import SCHEMES
from .specimen import Specimen, from_network, generate, read_positions
from .stages import solve_at
from .state import RunEnded, RunState
from .topology import PATTERN_MARGIN, LiveTopology


def specimen_seed(seed: int, index: int = -1):
    """The seed of a lone specimen (``index = -1``) or of specimen ``index`` of an
    ensemble: the ``index``-th child of ``SeedSequence(seed).spawn``, so any specimen of
    an ensemble can be regenerated alone."""
    if index < 0:
        return seed
    return np.random.SeedSequence(seed, spawn_key=(index,))


def make_specimen(cfg: Config) -> Specimen:
    """The specimen of ``cfg.specimen``: generated, read from ``specimen.positions``, or
    the network of ``specimen.network``."""
    s = cfg.specimen
    dmin = s.min_distance * min(s.ax, s.ay)
    if s.network:
        from .io.mesh import read_network

        return from_network(read_network(s.network), s.ax, s.ay, dmin)
    if s.positions:
        return read_positions(s.positions, None, None, s.ax, s.ay, dmin)
    return generate(s.nx, s.ny, s.disorder, specimen_seed(s.seed, s.index), s.ax, s.ay, dmin)


class Run:
    """One specimen through its load history; see the module docstring.

    cfg       : a validated :class:`~ncdtruss.config.Config`
    specimen  : the :class:`~ncdtruss.specimen.Specimen` (default: made from ``cfg``)
    observers : see the module docstring
    comm      : a PETSc communicator with several processes: the equilibrium is
                distributed over them (:mod:`ncdtruss.distributed`)
    state     : a :class:`~ncdtruss.state.RunState` to continue from (a checkpoint);
                default: the stress-free start
    """

    def __init__(self, cfg: Config, specimen: Specimen | None = None, observers=(), comm=None, state=None):
        self.cfg = cfg
        self.comm = comm
        self.observers = list(observers)
        self.specimen = sp = specimen if specimen is not None else make_specimen(cfg)
        scale = self._model(cfg, sp.ax, sp.ay)
        if sp.bonds is not None:  # a network of one's own
            check_radius(self.radius, sp.period0)
            self.initial_bonds = sp.bonds
        else:
            self.initial_bonds, near = initial_bonds_and_near(sp.positions, sp.period0, self.radius,
                                                              1.0 + PATTERN_MARGIN)
        self.verlet = VerletList(self.radius)   # the attach test's candidate pairs
        self._rows_y = (2 * np.asarray(sp.top) + 1, 2 * np.asarray(sp.bottom) + 1)  # flat indices of their y
        self.h0 = self.height(sp.positions)
        self.control = make_control(cfg.load.control, sp, scale, cfg.solver.runaway_strain)
        self.topology = LiveTopology(sp, cfg.load.control, self.c0, cfg.solver, comm, radius=self.radius)
        if sp.bonds is None:     # the first pattern's pairs come from the same search as the bonds
            self.topology.first_pattern = (self.initial_bonds, near)
        # largest move of one descent step: a small fraction of the smallest rest length
        b = self.initial_bonds
        self.initial_stats = initial_bond_stats(sp, b)
        self.max_move = 0.05 * float(b.d0.min()) if len(b) else 0.05 * min(sp.ax, sp.ay)
        self.state = state if state is not None else RunState.initial(sp, self.initial_bonds)
        self.budget = Budget(cfg.scheme)
        self.topology.restore(self.state, self.control)

    def _model(self, cfg, ax, ay) -> float:
        """The material, the scheme, R and V_f E of ``cfg`` for cells ax x ay; returns the
        stress unit of the load parameter (c0/ax per unit)."""
        self.c0 = cfg.material.c0
        self.detach_strain = cfg.material.detach_strain
        self.reattach = cfg.scheme.reattach
        self.radius = interaction_radius(cfg.specimen.connectivity, ax, ay)
        self.vfe = normalization(cfg.specimen.connectivity, ax, ay, self.c0)
        self.advance, self.relax = SCHEMES[cfg.scheme.name]
        return self.vfe if cfg.load.stress_units == "normalized" else 1.0

    def height(self, x) -> float:
        """H = mean top y − mean bottom y of positions ``x`` (n, 2)."""
        xf = np.asarray(x).reshape(-1)
        top, bottom = self._rows_y
        return float(xf.take(top).sum() / len(top) - xf.take(bottom).sum() / len(bottom))

    # -- the answers a distributed run (ncdtruss.strip_run) gets from every process;
    # here from this one alone
    def allmax(self, value):
        return value

    def anyall(self, flag) -> bool:
        return bool(flag)

    def search(self, x, period, radius):
        """(i, j, shift, d) of the pairs within ``radius``."""
        return pairs_within(x, period, radius)

    def count_bonds(self, bonds) -> int:
        return len(bonds)

    @property
    def bond_count(self) -> int:
        """Initial bonds of the whole specimen (what the estimates before a run count)."""
        return self.initial_stats["count"]

    @property
    def particle_count(self) -> int:
        return self.specimen.n

    def first_particle(self, particles) -> int:
        """The first of ``particles`` (local indices) as a particle id, −1 if none."""
        return int(particles[0]) if len(particles) else -1

    def detached_energy(self, up) -> float:
        return up.detached_energy

    def bonds_updated(self, up):
        """The attach-detach update ``up`` was applied to the state's bonds."""

    def loggable(self, kind, bonds, values):
        """The bonds of an update (``kind`` 0 detached, 1 attached) that go to the event
        log, their ``values``, and further columns for the log's order (none here)."""
        return bonds, values, ()

    def direction_stats(self, events, records) -> dict:
        from .records import direction_stats

        return direction_stats(self.specimen, self.initial_stats["horizontal_fraction"], events, records)

    def _solver_keywords(self) -> dict:
        return dict(linear=self.cfg.solver.linear, direct_max_dofs=self.cfg.solver.direct_max_dofs, comm=self.comm)

    # -- observers ---------------------------------------------------------------------
    def notify(self, method, *args):
        if not self.observers:
            return
        with event("output"):
            for ob in self.observers:
                fn = getattr(ob, method, None)
                if fn is not None:
                    fn(self, *args)

    def notify_state(self, row):
        self.notify("on_state", row)

    def notify_increment(self, done, total):
        self.topology.save_jacobian(self.state)   # (a checkpoint may be taken here)
        self.notify("on_increment", done, total)

    # -- the load loop -------------------------------------------------------------------
    def _moduli(self, st):
        # under stress control the run's first topology is the moduli's (same bonds,
        # positions and boundary conditions): reuse it
        reuse = self.control.name == "stress" and st.bonds is self.initial_bonds and self.topology.problem is None
        st.moduli = initial_moduli(self.specimen, self.initial_bonds, self.c0,
                                   topology=self.topology.get(st) if reuse else None, **self._solver_keywords())

    def increments(self):
        """(branch, increment, start, target, (first, last load of the branch)) of every
        increment of the history, in order."""
        targets = self.cfg.load.resolved_targets()
        n = self.cfg.load.increments
        for b in range(len(targets) - 1):
            a, z = targets[b], targets[b + 1]
            for k in range(1, n + 1):
                # the branch ends exactly on its target
                yield b, k, a + (z - a) * (k - 1) / n, (z if k == n else a + (z - a) * k / n), (a, z)

    def _history(self, st):
        if not st.records:
            if not solve_at(self, st, 0.0):
                raise RunEnded(MECHANISM, "no equilibrium of the initial bond set at zero load")
            record_state(self, st, 0, 0, 0)
        total = (len(self.cfg.load.resolved_targets()) - 1) * self.cfg.load.increments
        done = 0
        for b, k, start, target, ends in self.increments():
            done += 1
            if (b, k) <= st.position:
                continue
            self.advance(self, st, start, target, b, k, ends)
            st.position = (b, k)
            self.notify_increment(done, total)

    def run(self, first=None, started=False):
        """Run the load history from the start, or from the state's position (a restart);
        returns the :class:`~ncdtruss.records.Result`. Every computed state is kept
        whatever ends the run; an unexpected exception (a bug) is re-raised after the
        observers were closed, with ``st.outcome`` set.

        ``first``: a callable ``first(run, state)`` run before the rest of the history (the
        batch engine hands over a specimen in the middle of an increment this way);
        ``started``: the observers have been told the run started."""
        t0 = time.perf_counter()
        st = self.state
        if not started:
            self.notify("start")
        try:
            if st.moduli is None:
                self._moduli(st)
            # the initial bonds are the state's until the first update (or the first
            # pattern's): not kept beside the state's after it (initial_stats has the rest)
            self.initial_bonds = None
            if first is not None:
                first(self, st)
            self._history(st)
            st.outcome = st.outcome or COMPLETED
        except RunEnded as e:
            st.outcome, st.reason = e.outcome, e.reason
        except KeyboardInterrupt:
            st.outcome, st.reason = INTERRUPTED, f"interrupted at load {st.load:.6g}; records up to the last state kept"
        except BaseException as e:
            st.outcome, st.reason = SOLVER_FAILURE, f"internal error at load {st.load:.6g}: {type(e).__name__}: {e}"
            self._close()
            raise
        self._close()
        return self.result(time.perf_counter() - t0)

    def _close(self):
        self.notify("close")
        self.topology.close(self.state)

    def result(self, wall: float = 0.0):
        """The :class:`~ncdtruss.records.Result` of the run so far."""
        return build_result(self, self.state, wall)

    def partial_result(self):
        """The result so far, for a periodic write (on strips collective: every
        process's events)."""
        return self.result()
