"""The equilibrium equations of one topology: residual, Jacobian and energy (eq 19–25).

A :class:`TrussProblem` is the frozen bond set (stage one of the paper's section 3.2)
with its DOF map: it knows which unknowns are free and computes, from numpy arrays, the
residual, the CSR values of the Jacobian and the energy. It holds no PETSc object; the
solver (:mod:`ncdtruss.newton`) owns those (DOLFINx's ``NonlinearProblem`` apart from
its ``NewtonSolver``).

Unknowns q = (free particle coordinates, L). The residual is

    R(q) = ∂U/∂q − f_ext,   f_ext on each top-row y = σ L / n_top   (stress control)

(the total vertical force F = σ L is shared equally by the top row, σ the macro true
stress). Its L-dependence gives the non-symmetric Jacobian entries ∂R_{y_top}/∂L =
−σ / n_top. Under strain control the top row's y is prescribed, there is no external
term, and σ22 = (Σ_top ∂U/∂y) / L is the reaction.

The problem computes the rows ``[lo, hi)`` of a :class:`~ncdtruss.distributed.Partition`
(the bonds that touch them); serially that is every row and every bond. The methods
that take a full unknown vector ``q`` return full vectors on every process.
"""
from __future__ import annotations

import numpy as np

from ._petsc import event
from .assembly import Pattern, index_dtype
from .bonds import decode_keys, pair_keys
from .dofs import build_dofmap
from .element import axial_force, element_forces, element_tangents, energy, geometry, stiffness_component_array

# Newton's absolute tolerance on |R|_2 (c0) at paper size; see TrussProblem.atol
SNES_ATOL = 1e-12
# A state whose residual 2-norm is below RESIDUAL_FLOOR * c0 is an equilibrium even when
# Newton stopped without meeting its tolerances (a line search that cannot go below the
# rounding floor next to a nearly floppy mode): three orders above SNES_ATOL, far below
# any bond force that matters (c0 S >= 1e-4 c0 in practice).
RESIDUAL_FLOOR = 1e-9


def newton_tolerances(x, d0, ndof, c0):
    """Newton's absolute tolerance and the accept-at-floor level (c0) of a system of
    ``ndof`` unknowns at positions x (n, 2) with bond rest lengths d0.

    The residual's rounding floor: each bond force carries an error of about
    c0 eps |x| / d0 (positions of magnitude |x| are subtracted), and the 2-norm sums
    ndof of them, so it grows like sqrt(ndof) |x|: ~1e-14 c0 at 10 x 10 particles,
    1.3e-10 c0 measured at 1000 x 1000. Newton's absolute tolerance stays above it
    (unchanged at paper size, where SNES_ATOL is larger), and so does the floor at
    which a stalled state is accepted.
    """
    extent = float(np.abs(x).max()) if np.size(x) else 0.0
    d0 = float(np.mean(d0)) if len(d0) else 1.0
    rounding = 2.0 * np.finfo(float).eps * np.sqrt(max(ndof, 1)) * extent / d0
    atol = c0 * max(SNES_ATOL, rounding)
    return atol, max(RESIDUAL_FLOOR * c0, 10.0 * atol)


class FullVectors:
    """Reductions over full vectors (the same on every process); a strip's problem
    (:mod:`ncdtruss.strip_problem`) sums its rows over the processes instead."""

    @staticmethod
    def dot(q, r) -> float:
        return float(q @ r)

    @staticmethod
    def amax(a) -> float:
        return float(np.abs(a).max()) if len(a) else 0.0

    @staticmethod
    def norm(r) -> float:
        return float(np.linalg.norm(r))

    @staticmethod
    def all_finite(a) -> bool:
        return bool(np.isfinite(a).all())

    def any_true(self, flag) -> bool:
        """``flag`` on any process (of a replicated problem's partition)."""
        return bool(flag) if self.partition is None else self.partition.allsum(int(bool(flag))) > 0


class BondRows:
    """What the problems of all processes share: the prescribed coordinates and the state
    of the bonds this process computes (``lbi``, ``lbj``, ``lbs``, ``lbd0``)."""

    @property
    def edof(self) -> np.ndarray:
        """The element DOFs (b, 5) of the bonds (``_edof_of``): kept only while the rows are
        set up, made again when asked for (kept, they cost 20–40 B per bond)."""
        return self._edof if self._edof is not None else self._edof_of(self.bi, self.bj, self.bs)

    def set_prescribed(self, flat_index, values):
        """Set fixed coordinates (``x.ravel()[flat_index]``, e.g. the top row's y under strain control)."""
        self.base_x.reshape(-1)[flat_index] = values

    def _local_bond_state(self, x, period):
        _, d, n = geometry(x, period, self.lbi, self.lbj, self.lbs)
        return d, n, axial_force(d, self.lbd0, self.c0)

    def _bond_forces_on_particles(self, x, period):
        """((n, 2) forces of the active bonds on the particles, the bonds' (b, 5) element forces)."""
        _, d, n = geometry(x, period, self.bi, self.bj, self.bs)
        fe = element_forces(n, axial_force(d, self.bd0, self.c0), self.bs)
        npart = self.specimen.n
        ends = np.concatenate([self.bi, self.bj])
        fx = np.bincount(ends, weights=np.concatenate([fe[:, 0], fe[:, 2]]), minlength=npart)
        fy = np.bincount(ends, weights=np.concatenate([fe[:, 1], fe[:, 3]]), minlength=npart)
        return np.column_stack([fx, fy]), fe


def residual_scatter(edof, lo: int, hi: int) -> np.ndarray:
    """Where each element force (the entries of ``edof`` (b, 5), flat) goes in the
    residual of rows [lo, hi), shifted by one: 0 for a fixed DOF or another process's
    row. ``np.bincount(idx, fe, minlength=hi - lo + 1)[1:]`` is the residual, each row the
    same sum in the same order as over the kept entries alone (bincount adds in order),
    with one index per entry instead of two (the kept entries and their rows)."""
    flat = edof.reshape(-1)
    own = (flat >= lo) & (flat < hi)
    return np.where(own, flat - (lo - 1), 0).astype(index_dtype(hi - lo + 1))


def pattern_fits(keys, dofs, active, free, dm, bonds, n) -> bool:
    """Whether a problem of ``bonds`` with DOF map ``dm`` can take the pattern of pair
    ``keys`` made for a DOF map of (ndof, ldof) = ``dofs``, ``active`` particles and
    ``free`` unknowns: the same DOF map, and its bonds in the solve among the keys."""
    if not (dm.ndof == dofs[0] and dm.ldof == dofs[1] and np.array_equal(dm.active, active)
            and np.array_equal(dm.free_flat, free)):
        return False
    ab = dm.active_bonds
    return bool(np.isin(pair_keys(bonds.i[ab], bonds.j[ab], bonds.shift[ab], n), keys).all())


def active_arrays(bonds, active):
    """(i, j, shift, d0) of the bonds in the solve: the bond set's own arrays when every
    bond is (no copy: ~100 B per particle less kept; nothing writes into a bond set's
    arrays), else copies of theirs."""
    if active.all():
        return bonds.i, bonds.j, bonds.shift, bonds.d0
    return bonds.i[active], bonds.j[active], bonds.shift[active], bonds.d0[active]


class TrussProblem(FullVectors, BondRows):
    """Residual, Jacobian and energy of one bond set.

    specimen  : :class:`~ncdtruss.specimen.Specimen` (the boundary rows)
    bonds     : :class:`~ncdtruss.bonds.Bonds`, all of them (the DOF map leaves out the
                bonds of rattlers)
    x         : (n, 2) positions (ax) the DOF map is built at, including the values of
                the fixed coordinates
    period    : L (ax)
    control   : "stress" or "strain"
    c0        : bond stiffness EA (force units)
    partition : a :class:`~ncdtruss.distributed.Partition` factory (called with this
                problem) when the rows are split over processes; None: serial
    """

    # (the solver reads back the full vector, not only the unknowns a strip's bonds need)
    distributed_local = False

    def __init__(self, specimen, bonds, x, period, control="stress", c0=1.0, partition=None, dm=None,
                 pattern_of=None, pattern_keys=None):
        self.specimen = specimen
        self.control = control
        self.c0 = float(c0)
        self.dm = dm = dm if dm is not None else build_dofmap(specimen, x, period, bonds, c0=c0, control=control)
        ab = dm.active_bonds
        self.bi, self.bj, self.bs, self.bd0 = active_arrays(bonds, ab)
        g = dm.gdof
        self._edof = self._edof_of(self.bi, self.bj, self.bs)     # (kept while the rows are set up)
        self.top = specimen.top
        self.ntop = len(self.top)
        self.top_ydof = g[self.top, 1]
        self.load_dofs = self.top_ydof[self.top_ydof >= 0]
        # rows of the load coupling dR_y,top/dL (stress control with L free)
        self.load_rows = self.load_dofs if control == "stress" and dm.ldof >= 0 else np.zeros(0, np.int64)
        self.nfree = len(dm.free_flat)
        self.base_x = np.array(x, dtype=float)
        self.base_period = float(period)
        self._tolerances()
        self.keys = pair_keys(self.bi, self.bj, self.bs, specimen.n)
        # the pair keys the matrix pattern is made of: this problem's bonds, a superset of
        # them between particles in the solve, or an earlier problem's
        if pattern_keys is not None:
            pattern_keys = np.asarray(pattern_keys, np.int64)
            if len(pattern_keys) > 1 and not (pattern_keys[1:] > pattern_keys[:-1]).all():
                raise ValueError("pattern_keys must be sorted and unique")
            pi, pj, _ = decode_keys(pattern_keys, specimen.n)
            self._pattern_keys = pattern_keys[dm.active[pi] & dm.active[pj]]
        elif pattern_of is not None:
            self._pattern_keys = pattern_of._pattern_keys
        else:
            self._pattern_keys = self.keys
        self.partition = pattern_of.partition if pattern_of is not None else \
            (partition(self) if partition is not None else None)
        self._setup_rows(pattern_of)
        self._edof = None

    def _edof_of(self, pi, pj, ps):
        """Element DOFs (b, 5) of the pairs (pi, pj, ps): x_I, y_I, x_J, y_J, L, −1 where fixed."""
        g, ldof = self.dm.gdof, self.dm.ldof
        return np.column_stack([g[pi, 0], g[pi, 1], g[pj, 0], g[pj, 1],
                                np.where(ps != 0, ldof, -1)]).astype(index_dtype(self.dm.ndof))

    def _tolerances(self):
        self.atol, self.floor = newton_tolerances(self.base_x, self.bd0, self.ndof, self.c0)

    def _setup_rows(self, pattern_of=None):
        """The bonds, CSR pattern and residual scatter map of the rows this process owns.

        The pattern is that of ``_pattern_keys``: this problem's bonds, or (``pattern_of``,
        a restart's keys) a superset of them from an earlier bond set with the same DOF
        map, whose PETSc matrix and factorization's symbolic part then go on being used
        (the bonds that are no longer there add zeros)."""
        dm = self.dm
        part = self.partition
        self.lo, self.hi = (0, self.ndof) if part is None else (part.lo, part.hi)
        self.local = slice(None) if part is None else part.local_bonds(self._edof, dm.ldof)
        lb = self.local
        self.lbi, self.lbj, self.lbs, self.lbd0 = self.bi[lb], self.bj[lb], self.bs[lb], self.bd0[lb]
        if pattern_of is not None:
            self.pattern, self._take, self._coef = pattern_of.pattern, pattern_of._take, pattern_of._coef
            self._pattern_local_keys, self.needed = pattern_of._pattern_local_keys, pattern_of.needed
        else:
            self._build_pattern()
        # the pattern's rows of this process's bonds (None: the pattern is theirs, in order);
        # a pattern of other pairs has them sorted (np.union1d, or a subset of such keys)
        self._pattern_rows = None
        if self._pattern_keys is not self.keys:
            self._pattern_rows = np.searchsorted(self._pattern_local_keys, self.keys[lb]).astype(
                index_dtype(len(self._pattern_local_keys)))
        self._fidx = residual_scatter(self._edof[lb], self.lo, self.hi)
        ty = self.load_dofs
        self._lty = ty[(ty >= self.lo) & (ty < self.hi)] - self.lo
        if part is not None and self.needed is not None:
            self._need_free = self.needed[self.needed < self.nfree]
            self._need_flat = dm.free_flat[self._need_free]

    def _build_pattern(self):
        """The CSR pattern of the pairs ``_pattern_keys`` (this process's rows), its component map
        and, under MPI, the unknowns this process reads."""
        dm = self.dm
        pkeys = self._pattern_keys
        g = dm.gdof
        if pkeys is self.keys:
            pi, pj, ps, edof = self.bi, self.bj, self.bs, self._edof
        else:
            pi, pj, ps = decode_keys(pkeys, self.specimen.n)
            edof = self._edof_of(pi, pj, ps)
        extra = None
        if len(self.load_rows):
            extra = np.column_stack([self.load_rows, np.full(len(self.load_rows), dm.ldof)])
        part = self.partition
        if part is None:
            self.pattern = Pattern.from_bonds(pi, pj, edof, g, dm.ldof, dm.ndof, extra, nodes=True)
            self._pattern_local_keys = pkeys
            self.needed = None
            local_shift = ps
        else:
            loc = part.local_bonds(edof, dm.ldof)
            if extra is not None:
                extra = extra[(extra[:, 0] >= self.lo) & (extra[:, 0] < self.hi)]
            full = Pattern.from_bonds(pi[loc], pj[loc], edof[loc], g, dm.ldof, dm.ndof, extra, nodes=True)
            self.pattern = full.restrict(self.lo, self.hi)
            self._pattern_local_keys = pkeys[loc]
            local_shift = ps[loc]
            # the unknowns this process reads: its own, its bonds' ghosts and L
            flat = edof[loc].reshape(-1)
            need = [np.arange(self.lo, self.hi), flat[flat >= 0]]
            if dm.ldof >= 0:
                need.append([dm.ldof])
            self.needed = np.unique(np.concatenate(need)).astype(np.int64)
        self._take, self._coef = self.pattern.component_map(local_shift, nodes=True)
        self.pattern.drop_element_map()

    def strip(self):
        """Free the per-bond arrays of a problem kept only for its pattern (a spare that
        the next bond set may take over: :meth:`can_share_pattern` and the pattern stay)."""
        for name in ("bi", "bj", "bs", "bd0", "_edof", "lbi", "lbj", "lbs", "lbd0", "_fidx",
                     "_pattern_rows", "base_x"):
            setattr(self, name, None)

    @property
    def pattern_keys(self):
        """The pair keys (:func:`~ncdtruss.bonds.pair_keys`) the pattern was made of, in
        its order, when they are not this problem's own bonds (None then)."""
        return None if self._pattern_keys is self.keys else self._pattern_keys

    def can_share_pattern(self, dm, bonds) -> bool:
        """Whether a problem of ``bonds`` with DOF map ``dm`` can take this one's pattern
        (and its PETSc objects): the same DOF map, and its bonds in the solve among the
        pattern's pairs."""
        mine = self.dm
        return pattern_fits(self._pattern_keys, (mine.ndof, mine.ldof), mine.active, mine.free_flat, dm, bonds,
                            self.specimen.n)

    # -- state <-> unknowns -------------------------------------------------
    @property
    def ndof(self) -> int:
        return self.dm.ndof

    @property
    def top_loaded(self) -> bool:
        """Every top-row particle is in the solve (else the load has no path)."""
        return bool(self.dm.active[self.top].all())

    def pack(self, x, period) -> np.ndarray:
        """Positions (n, 2) and L -> the unknown vector (ndof,)."""
        q = np.empty(self.ndof)
        q[: self.nfree] = np.asarray(x).reshape(-1)[self.dm.free_flat]
        if self.dm.ldof >= 0:
            q[self.dm.ldof] = period
        return q

    def unpack(self, q):
        """The unknown vector -> (positions (n, 2), L); fixed coordinates from ``base_x``."""
        x = self.base_x.copy()
        x.reshape(-1)[self.dm.free_flat] = q[: self.nfree]
        period = q[self.dm.ldof] if self.dm.ldof >= 0 else self.base_period
        return x, float(period)

    @property
    def centre(self):
        """The particles' mean position (the centre of GAMG's rotation mode)."""
        return self.base_x.mean(axis=0)

    def owned_modes(self, mode, n):
        """This process's rows of a rigid-body mode (2 n,) as a vector of the first ``n``
        unknowns (GAMG's near-null space)."""
        full = np.zeros(n)
        full[: self.nfree] = mode[self.dm.free_flat]
        return full[min(self.lo, n):min(self.hi, n)]

    def owned_of(self, q) -> np.ndarray:
        """This process's rows of a full vector (what it sets in a PETSc vector)."""
        return q if self.partition is None else q[self.lo:self.hi]

    rows_of = owned_of     # (a residual is a full vector too)

    def state_from_needed(self, qn):
        """Positions and L from the unknowns this process reads (``needed``; serial: all)."""
        if self.needed is None:
            return self.unpack(qn)
        x = self.base_x.copy()
        x.reshape(-1)[self._need_flat] = qn[: len(self._need_free)]
        period = float(qn[-1]) if self.dm.ldof >= 0 else self.base_period
        return x, period

    # -- the rows of this process --------------------------------------------------
    def residual_rows(self, x, period, sigma) -> np.ndarray:
        """R on the rows [lo, hi) at positions x (n, 2), period L and load σ (c0/ax)."""
        with event("kernels"):
            d, n, f = self._local_bond_state(x, period)
            fe = element_forces(n, f, self.lbs).reshape(-1)
            R = np.bincount(self._fidx, weights=fe, minlength=self.hi - self.lo + 1)[1:]
            if self.control == "stress":
                R[self._lty] -= sigma * period / self.ntop
        return R

    def _tangents(self, x, period, sigma, frozen_load=False):
        d, n, f = self._local_bond_state(x, period)
        return element_tangents(n, d, self.lbd0, f, self.lbs, self.c0), self._extra(sigma, frozen_load)

    def _extra(self, sigma, frozen_load):
        if not len(self.pattern.extra_slot):
            return None
        return np.full(len(self.pattern.extra_slot), 0.0 if frozen_load else -sigma / self.ntop)

    def tangents(self, q, sigma, frozen_load=False):
        """Element tangents (b, 5, 5) of this process's bonds at q and the values of the
        load coupling entries (``pattern.extra_slot``; None when there are none)."""
        x, period = self.unpack(q)
        return self._tangents(x, period, sigma, frozen_load)

    def jacobian_rows(self, x, period, sigma, frozen_load=False, diag_shift=0.0, out=None) -> np.ndarray:
        """CSR values (``pattern``) of the Jacobian's rows [lo, hi) (in the layout the
        pattern writes: under GAMG on one process the nest's, ``assembly.BorderedMatrix``).

        frozen_load : leave out the load coupling dR/dL = −σ/n_top (F = σL held fixed)
        diag_shift  : added to every diagonal entry
        out         : the array to assemble into (the matrix's own values), returned
        """
        with event("kernels"):   # each bond's three stiffness components, not its (5, 5) tangent
            d, n, f = self._local_bond_state(x, period)
            k = stiffness_component_array(n[:, 0], n[:, 1], d, self.lbd0, f, self.c0)
            del d, n, f                          # (not held while the matrix is assembled)
            if self._pattern_rows is not None:   # a shared pattern: its pairs that are not bonds add zeros
                kp = np.zeros((len(self._pattern_local_keys), 3))
                kp[self._pattern_rows] = k
                k = kp
        with event("assembly"):
            return self.pattern.assemble_components(k, self._take, self._coef, self._extra(sigma, frozen_load),
                                                    diag_shift, out)

    # -- full vectors (the same on every process) ----------------------------------------
    def residual(self, q, sigma) -> np.ndarray:
        """R(q) at load σ, the full vector (ndof,)."""
        x, period = self.unpack(q)
        r = self.residual_rows(x, period, sigma)
        return r if self.partition is None else self.partition.allgather(r)

    def jacobian_values(self, q, sigma, frozen_load=False, diag_shift=0.0, out=None) -> np.ndarray:
        """CSR values of this process's rows of the Jacobian at q (see :meth:`jacobian_rows`)."""
        x, period = self.unpack(q)
        return self.jacobian_rows(x, period, sigma, frozen_load, diag_shift, out)

    def diag_mean(self, data) -> float:
        """Mean |diagonal| of the matrix with CSR values ``data`` (over every process)."""
        d = data[self.pattern.diag_slot]
        if self.partition is None:
            return float(np.mean(np.abs(d))) if len(d) else 0.0
        return self.partition.allsum(float(np.abs(d).sum())) / self.ndof if self.ndof else 0.0

    def energy(self, q) -> float:
        """Elastic energy U (c0 ax) of the state q."""
        x, period = self.unpack(q)
        _, d, _ = geometry(x, period, self.bi, self.bj, self.bs)
        return float(energy(d, self.bd0, self.c0).sum())

    def potential(self, q, force) -> float:
        """Dead-load potential U − F ȳ_top (F frozen), the merit of the descent path."""
        x, _ = self.unpack(q)
        pot = self.energy(q)
        if self.control == "stress":
            pot -= force * float(x[self.top, 1].mean())
        return pot

    def particle_forces(self, x, period):
        """Internal forces on every particle (n, 2) (c0) and ∂U/∂L, for the active bonds."""
        forces, fe = self._bond_forces_on_particles(x, period)
        return forces, float(fe[:, 4].sum())
