"""The live topology of a run: the problem and the PETSc solver of the current bond set.

Built on first use after the bond set changed, at the positions of that moment (the DOF
map's rigidity test depends on them; the state records where, so that a restarted run
rebuilds the same map). When the next update changes the bond set it is kept as a spare:
a bond set with the same DOF map whose bonds are among the pairs of its matrix pattern
(the bonds, and the pairs within 1.02 R when it was made) takes over the pattern, the
PETSc matrix, the solver and the symbolic factorization; otherwise it is destroyed.
"""
from __future__ import annotations

import math

import numpy as np

from ._petsc import event
from .bonds import pair_keys, pairs_within
from .dofs import build_dofmap
from .newton import PREFIX, NewtonSolver
from .problem import TrussProblem, pattern_fits


# a new pattern also holds the pairs within (1 + PATTERN_MARGIN) R: 1078 more pairs (3 % more
# matrix entries) at 100 x 100, at no measurable cost in the factorization
PATTERN_MARGIN = 0.02


def build(specimen, bonds, x, period, control="stress", c0=1.0, prefix=PREFIX, linear="auto",
          direct_max_dofs=30000, comm=None, dm=None, pattern_keys=None, spare=None):
    """(problem, solver) of ``bonds`` at positions ``x`` (n, 2) and period L; the problem's
    rows are split over ``comm`` when it has several processes.

    dm           : the DOF map, if already built (at x)
    pattern_keys : the pairs the matrix pattern is made of, if not ``bonds`` (a restart)
    spare        : an earlier (problem, solver) whose pattern, PETSc matrix, solver and
                   symbolic factorization this one takes over (:meth:`TrussProblem.can_share_pattern`)
    """
    partition = None
    distributed = comm is not None and comm.getSize() > 1
    if distributed:
        from .distributed import Partition

        partition = Partition.factory(comm)
    with event("topology"):
        if spare is not None:
            problem = TrussProblem(specimen, bonds, x, period, control, c0, dm=dm, pattern_of=spare[0])
            solver = spare[1]
            solver.adopt(problem)
        else:
            problem = TrussProblem(specimen, bonds, x, period, control, c0, partition, dm=dm,
                                   pattern_keys=pattern_keys)
            solver = NewtonSolver(problem, prefix, linear, direct_max_dofs, comm if distributed else None)
    if distributed:
        from .distributed import check_replicated

        check_replicated(comm, bonds, specimen.n, problem.ndof)
    return problem, solver


class LiveTopology:
    """The cache of one run's current (problem, solver); see the module docstring.

    specimen, control (name), c0 : of the run
    solver_cfg : the run's ``[solver]`` configuration (linear, direct_max_dofs)
    comm       : PETSc communicator of a distributed specimen, or None
    """

    def __init__(self, specimen, control, c0, solver_cfg, comm=None, radius=None):
        self.specimen = specimen
        self.control = control
        self.c0 = c0
        self.linear = solver_cfg.linear
        self.direct_max_dofs = solver_cfg.direct_max_dofs
        self.comm = comm
        self.problem = self.solver = None
        self._spare = None      # the last (problem, solver), kept for the next bond set to take over
        self.radius = radius    # R: the pairs about to come within it join a new pattern
        self.first_pattern = None   # (the initial bonds, the keys of the pairs within the margin)
        self._pending = None    # after a restart: the spare's pattern and DOF map (RunState.spare_*)

    def get(self, st):
        """(problem, solver) of ``st``'s bond set, built at ``st.x`` if there is none.

        When the DOF map is the previous bond set's and every bond in the solve is among
        the pairs of its matrix pattern (detachments, and attachments of pairs that were
        bonds then), the new problem takes over that pattern with its PETSc matrix,
        solver and symbolic factorization; else all is built anew."""
        if self.problem is None:
            st.topology_x, st.topology_period = st.x.copy(), st.period
            spare, self._spare = self._spare, None
            pending, self._pending = self._pending, None
            dm = self._dofmap(st)
            if spare is not None and not (spare[0].ndof > 0 and spare[0].can_share_pattern(dm, st.bonds)):
                self._destroy(st, spare)
                spare = None
            if spare is not None:
                st.linear_fallbacks += int(spare[1].fell_back)
                self._build(st.bonds, st.x, st.period, dm=dm, spare=spare)
            elif pending is not None and pattern_fits(*pending, dm, st.bonds, self.specimen.n):
                # (a restart where the run would have taken the spare's pattern over: the
                # same pattern, built anew; its fallback counted as the spare's would be)
                st.linear_fallbacks += int(pending[1][2])
                self._build(st.bonds, st.x, st.period, dm=dm, pattern_keys=pending[0])
            else:
                if pending is not None:
                    st.linear_fallbacks += int(pending[1][2])
                self._build(st.bonds, st.x, st.period, dm=dm, pattern_keys=self._pattern_pairs(st))
            st.pattern_keys = self.problem.pattern_keys
            # the run's first topology starts from the stress-free equilibrium of its bonds
            self.solver.newton_first = st.position != (0, 0) or st.detachments + st.attachments > 0
        return self.problem, self.solver

    def _pattern_pairs(self, st):
        """The pairs of a new pattern: the bonds and every other pair within
        (1 + PATTERN_MARGIN) R, so that the next attachments (pairs that come within R)
        find their entries there; None without R (the bonds alone). (Taking them from the
        run's Verlet list instead, built here then, raised the peak memory at 10^5
        particles by 120 B per particle more than this search.)"""
        if self.radius is None:
            return None
        first, self.first_pattern = self.first_pattern, None
        if first is not None and st.bonds is first[0] and np.array_equal(st.x, self.specimen.positions):
            return first[1]         # (the run's first topology: the search that made the bonds)
        vi, vj, vs, _ = self._pairs_within(st.x, st.period, self.radius * (1.0 + PATTERN_MARGIN))
        n = self.specimen.n
        b = st.bonds
        return np.union1d(pair_keys(b.i, b.j, b.shift, n), pair_keys(vi, vj, vs, n))

    def _dofmap(self, st):
        return build_dofmap(self.specimen, st.x, st.period, st.bonds, c0=self.c0, control=self.control)

    @staticmethod
    def _pairs_within(x, period, radius):
        return pairs_within(x, period, radius)

    def _build(self, bonds, x, period, **kw):
        self.problem, self.solver = build(self.specimen, bonds, x, period, self.control, self.c0,
                                          linear=self.linear, direct_max_dofs=self.direct_max_dofs, comm=self.comm,
                                          **kw)

    def restore(self, st, control):
        """Rebuild the topology ``st`` had (at ``st.topology_x``) after a restart; or, if
        its bond set had changed since, note the spare's pattern for the next build."""
        if st.topology_x is None:
            if st.spare_keys is not None:
                self._pending = (st.spare_keys, st.spare_dofs, st.spare_active, st.spare_free)
            return
        self._build(st.bonds, st.topology_x, st.topology_period, pattern_keys=st.pattern_keys)
        self.solver.solves = 1       # (a live topology at a checkpoint has been solved on)
        control.sync(st, self.problem)
        if st.jacobian_x is not None and self.problem.ndof > 0:
            self.solver.keep_jacobian(st.jacobian_x, st.jacobian_period, st.jacobian_sigma)

    def save_jacobian(self, st):
        """Note in ``st`` where Newton's kept Jacobian was assembled, and the spare's
        pattern if no topology is built (for a checkpoint; references, no copies)."""
        kept = self.solver.checkpoint_jacobian() if self.solver is not None else None
        st.jacobian_x, st.jacobian_period, st.jacobian_sigma = kept or (None, math.nan, math.nan)
        spare = self._spare if self.problem is None else None
        if spare is not None and spare[0].ndof > 0:
            p, dm = spare[0], spare[0].dm
            st.spare_keys, st.spare_active, st.spare_free = p._pattern_keys, dm.active, dm.free_flat
            st.spare_dofs = np.array([dm.ndof, dm.ldof, int(spare[1].fell_back)], np.int64)
        elif self._pending is None or self.problem is not None:
            # (else restored and not built yet: st keeps the checkpoint's)
            st.spare_keys = st.spare_dofs = st.spare_active = st.spare_free = None

    def drop(self, st):
        """The bond set changed: the topology is kept only for the next one to take over
        (:meth:`get`)."""
        if self._spare is not None:
            self._destroy(st, self._spare)
        self._spare = (self.problem, self.solver) if self.solver is not None else None
        if self._spare is not None:
            self.problem.strip()      # (only its pattern and DOF map are read again)
        self.problem = self.solver = None
        st.topology_x = None
        st.pattern_keys = None

    def close(self, st):
        """The run ends: destroy every PETSc object (counting a MUMPS fallback)."""
        self.drop(st)
        if self._spare is not None:
            self._destroy(st, self._spare)
            self._spare = None

    @staticmethod
    def _destroy(st, pair):
        st.linear_fallbacks += int(pair[1].fell_back)
        st.spare_keys = st.spare_dofs = st.spare_active = st.spare_free = None
        pair[1].destroy()

    def fell_back(self) -> int:
        return int(self.solver is not None and self.solver.fell_back)

