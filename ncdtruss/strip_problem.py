"""The equilibrium equations of one bond set on one strip of a distributed specimen.

:class:`StripProblem` is :class:`~ncdtruss.problem.TrussProblem` for a process that holds
only its strip (:mod:`ncdtruss.strips`): the owned particles, the ghost rows and the
bonds with an owned end, in local numbering, with the DOF map of
:mod:`ncdtruss.strip_dofs` (global DOF numbers). It computes the rows of the unknowns it
owns, and reads the ones its bonds need (its own, its ghosts' and L: a contiguous range of
global DOFs plus L) with one PETSc scatter.

The period's row is the only one that is not local: ∂U/∂L sums the bonds across the seam,
which run through every strip. Each process computes the part of its *own* seam bonds (a
bond is owned by the owner of its first particle I, so a bond held by two processes counts
once) and the last process, which owns L, sums them (one reduction of a number per
residual; a gather of the row's few values, about 2 per seam bond, per Jacobian).

Unknown vectors in this class's methods are "needed" vectors: the process's contiguous
range of particle DOFs, then L (see :meth:`pack`); residuals are the owned rows.
"""
from __future__ import annotations

import numpy as np

from ._petsc import event
from .assembly import _CSR, Pattern, index_dtype
from .bonds import decode_keys, pair_keys
from .element import element_forces, energy, geometry, stiffness_component_array
from .problem import BondRows, active_arrays, newton_tolerances, residual_scatter


class _Rows(_CSR):
    """The CSR pattern handed to PETSc: this process's owned rows (and L's on the last)."""

    def __init__(self, indptr, cols, diag_slot, extra_slot, ndof):
        super().__init__(indptr, cols, ndof)
        self.diag_slot, self.extra_slot = diag_slot, extra_slot


class _StripSums:
    """The sums over the specimen of a :class:`StripProblem` (every process's share)."""

    def dot(self, q, r) -> float:
        """Global q · r for a needed vector q and owned rows r."""
        return self.view.allsum(float(self.owned_of(q) @ r))

    def amax(self, a) -> float:
        return self.view.allmax(float(np.abs(a).max()) if len(a) else 0.0)

    def norm(self, r) -> float:
        return float(np.sqrt(self.view.allsum(float(r @ r))))

    def all_finite(self, a) -> bool:
        return self.view.allall(bool(np.isfinite(a).all()))

    def any_true(self, flag) -> bool:
        return self.view.anyall(flag)

    @property
    def centre(self):
        """The specimen's mean position (the rotation mode's centre, the same on every process)."""
        v = self.view
        own = self.base_x[v.owned_mask]
        return np.array([v.allsum(float(own[:, 0].sum())), v.allsum(float(own[:, 1].sum()))]) / v.n_global

    # -- sums over the specimen ------------------------------------------------------------
    def energy(self, q) -> float:
        x, period = self.unpack(q)
        own = self._own_bonds()
        _, d, _ = geometry(x, period, self.bi[own], self.bj[own], self.bs[own])
        return self.view.allsum(float(energy(d, self.bd0[own], self.c0).sum()))

    def potential(self, q, force) -> float:
        x, _ = self.unpack(q)
        pot = self.energy(q)
        if self.control == "stress":
            pot -= force * self.view.allsum(float(x[self.top, 1].sum())) / self.ntop
        return pot

    def particle_forces(self, x, period):
        """Forces on the local particles (complete for the owned ones) and ∂U/∂L (summed)."""
        forces, fe = self._bond_forces_on_particles(x, period)
        return forces, self.view.allsum(float(fe[self._own_seam, 4].sum()))


class StripProblem(_StripSums, BondRows):
    """Residual, Jacobian and energy of one bond set on a strip; see the module docstring.

    view  : the :class:`~ncdtruss.strip_run.StripView` of this process
    bonds : the local bonds (local indices, global order)
    x     : (n_local, 2) positions the DOF map was built at (ghosts current)
    dm    : the :func:`~ncdtruss.strip_dofs.build_local_dofmap` of these bonds at x
    """

    partition = True        # (NewtonSolver: a distributed problem)
    distributed_local = True

    def __init__(self, view, bonds, x, period, control, c0, dm, pattern_keys=None, pattern_of=None):
        self.view = self.specimen = view
        self.control, self.c0, self.dm = control, float(c0), dm
        ab = dm.active_bonds
        self.bi, self.bj, self.bs, self.bd0 = active_arrays(bonds, ab)
        # (every local bond is computed here: BondRows's arrays are these)
        self.lbi, self.lbj, self.lbs, self.lbd0 = self.bi, self.bj, self.bs, self.bd0
        self.keys = pair_keys(self.bi, self.bj, self.bs, view.n)
        self.base_x = np.array(x, float)
        self.base_period = float(period)
        self._dofs()
        self.top = view.top
        self.ntop = view.ntop
        ty = dm.gdof[view.top, 1]
        self._lty = (ty[ty >= 0] - dm.lo).astype(np.int64)      # owned rows of the top y
        self.load_rows_local = ty[ty >= 0] - self.dA if control == "stress" and dm.ldof >= 0 else np.zeros(0, np.int64)
        # the bonds whose seam term this process adds to L's row: its own ones
        self._own_seam = np.flatnonzero((self.bs != 0) & view.owned_mask[self.bi])
        self.atol, self.floor = self._tolerances()
        if pattern_of is not None:
            self._pattern_keys = pattern_of._pattern_keys
            self._take_pattern(pattern_of)
        else:
            if pattern_keys is not None:
                pi, pj, _ = decode_keys(pattern_keys, view.n)
                pattern_keys = pattern_keys[dm.active[pi] & dm.active[pj]]
            self._pattern_keys = self.keys if pattern_keys is None else pattern_keys
            self._build_pattern()
        self._pattern_rows = None if self._pattern_keys is self.keys else \
            np.searchsorted(self._pattern_keys, self.keys).astype(index_dtype(len(self._pattern_keys)))
        self._fidx = residual_scatter(self._edof, self.own_lo_loc, self.own_hi_loc)
        self._edof = None

    # -- DOFs -----------------------------------------------------------------------------
    def _dofs(self):
        dm = self.dm
        g = dm.gdof
        self.need_flat = np.flatnonzero(g.reshape(-1) >= 0)
        gf = g.reshape(-1)[self.need_flat]
        self.dA = int(gf[0]) if len(gf) else 0
        self.nl = len(gf)
        if len(gf) and int(gf[-1]) - self.dA + 1 != self.nl:
            raise RuntimeError("the DOFs of a strip's particles are not contiguous")
        self.lloc = self.nl if dm.ldof >= 0 else -1
        self.ndof_loc = self.nl + (1 if dm.ldof >= 0 else 0)
        self.gl = np.where(g >= 0, g - self.dA, -1)
        self.owns_l = dm.ldof >= 0 and dm.lo <= dm.ldof < dm.hi
        self.lo, self.hi = dm.lo, dm.hi
        self.own_lo_loc = dm.lo - self.dA
        self.own_hi_loc = (dm.hi - 1 if self.owns_l else dm.hi) - self.dA
        self.nfree = dm.ldof if dm.ldof >= 0 else dm.ndof
        self._edof = self._edof_of(self.bi, self.bj, self.bs)       # (kept while the rows are set up)
        self.needed = np.arange(self.dA, self.dA + self.nl, dtype=np.int64)
        if dm.ldof >= 0:
            self.needed = np.append(self.needed, dm.ldof)

    def _tolerances(self):
        v = self.view
        ext = v.allmax(float(np.abs(self.base_x).max()) if self.base_x.size else 0.0)
        nb = v.allsum(float(len(self._own_bonds())))
        mean_d0 = v.allsum(float(self.bd0[self._own_bonds()].sum())) / nb if nb else 1.0
        ref = np.array([[ext, 0.0]])
        return newton_tolerances(ref, np.array([mean_d0]), self.ndof, self.c0)

    def _own_bonds(self):
        return self.view.owned_mask[self.bi]

    @property
    def ndof(self) -> int:
        return self.dm.ndof

    @property
    def top_loaded(self) -> bool:
        return self.view.allall(bool(self.dm.active[self.top].all()))

    # -- the pattern ---------------------------------------------------------------------
    def _edof_of(self, pi, pj, ps):
        gl = self.gl
        return np.column_stack([gl[pi, 0], gl[pi, 1], gl[pj, 0], gl[pj, 1],
                                np.where(ps != 0, self.lloc, -1)]).astype(np.int64)

    def _build_pattern(self):
        """The owned rows of the pattern of ``_pattern_keys`` (local numbering, then global
        columns) and, from the process's own seam pairs, its part of L's row."""
        v = self.view
        pk = self._pattern_keys
        if pk is self.keys:
            pi, pj, ps, edof = self.bi, self.bj, self.bs, self._edof
        else:
            pi, pj, ps = decode_keys(pk, v.n)
            edof = self._edof_of(pi, pj, ps)
        extra = None
        if len(self.load_rows_local):
            extra = np.column_stack([self.load_rows_local, np.full(len(self.load_rows_local), self.lloc)])
        full = Pattern.from_bonds(pi, pj, edof, self.gl, self.lloc, self.ndof_loc, extra, nodes=True)
        main = full.restrict(self.own_lo_loc, self.own_hi_loc)
        self._main = main
        self._take, self._coef = main.component_map(ps, nodes=True)
        main.drop_element_map()
        del full
        # L's row: this process's own seam pairs
        seam = np.flatnonzero((ps != 0) & v.owned_mask[pi]) if self.lloc >= 0 else np.zeros(0, np.int64)
        self._lseam = seam
        if self.lloc >= 0:
            lp = Pattern.from_bonds(pi[seam], pj[seam], edof[seam], self.gl, self.lloc, self.ndof_loc)
            lrow = lp.restrict(self.lloc, self.lloc + 1)
            self._lrow = lrow
            self._ltake, self._lcoef = lrow.component_map(ps[seam])
            lrow.drop_element_map()
            lcols = self._global_cols(lrow.cols)
        else:
            self._lrow, lcols = None, np.zeros(0, np.int64)
        self._gather_lrow(lcols)
        self.pattern = self._rows_pattern(main)
        self.pattern.relayout = self._relayout
        main.cols = None          # (the pattern's global columns replace the local ones)

    def _relayout(self, perm):
        """Write the values in the matrix's order ``perm`` (a permutation of the rows' CSR
        slots that keeps L's row last, in place: assembly.BorderedMatrix) from now on."""
        nm = self._main.nnz
        if not np.array_equal(perm[nm:], np.arange(nm, len(perm))):
            raise ValueError("relayout: L's row must stay where it is")
        self._main.relayout(perm[:nm])
        self.pattern.diag_slot = perm[self.pattern.diag_slot].astype(np.int64)
        self.pattern.extra_slot = perm[self.pattern.extra_slot].astype(np.int64)

    def _global_cols(self, cols):
        cols = np.asarray(cols, np.int64)
        return np.where(cols < self.nl, cols + self.dA, self.dm.ldof)

    def _gather_lrow(self, lcols):
        """The last process's L row: the union of every process's columns, and where each
        process's values go in it."""
        v = self.view
        self._lcols_mine = lcols
        if not self.owns_l:
            v.gather_to_last(lcols)
            self._lunion = self._lslots = None
            return
        parts = v.gather_to_last(lcols)
        self._lunion = np.unique(np.concatenate(parts + [[self.dm.ldof]])).astype(np.int64)
        self._lslots = np.concatenate([np.searchsorted(self._lunion, p) for p in parts]).astype(np.int64)
        self._lcounts = np.array([len(p) for p in parts], np.int64)
        self._ldiag = int(np.searchsorted(self._lunion, self.dm.ldof))

    def _rows_pattern(self, main):
        cols = self._global_cols(main.cols)
        indptr, diag, extra_slot = main.indptr.astype(np.int64), main.diag_slot, main.extra_slot
        if self.owns_l:
            nnz = int(indptr[-1])
            cols = np.concatenate([cols, self._lunion])
            indptr = np.append(indptr, nnz + len(self._lunion))
            diag = np.append(diag, nnz + self._ldiag)
        it = index_dtype(max(int(indptr[-1]), self.ndof) + 1)
        return _Rows(indptr.astype(it), cols.astype(it), np.asarray(diag, np.int64), extra_slot, self.ndof)

    def _take_pattern(self, other):
        for name in ("_main", "_take", "_coef", "_lseam", "_lrow", "_ltake", "_lcoef", "_lcols_mine", "_lunion",
                     "_lslots", "_lcounts", "_ldiag", "pattern"):
            setattr(self, name, getattr(other, name, None))

    @property
    def pattern_keys(self):
        return None if self._pattern_keys is self.keys else self._pattern_keys

    def can_share_pattern(self, dm, bonds) -> bool:
        mine = self.dm
        same = (dm.ndof == mine.ndof and dm.ldof == mine.ldof and np.array_equal(dm.active, mine.active)
                and np.array_equal(dm.gdof, mine.gdof))
        if same:
            ab = dm.active_bonds
            keys = pair_keys(bonds.i[ab], bonds.j[ab], bonds.shift[ab], self.view.n)
            same = bool(np.isin(keys, self._pattern_keys).all())
        return self.view.allall(same)

    def strip(self):
        for name in ("bi", "bj", "bs", "bd0", "lbi", "lbj", "lbs", "lbd0", "_edof", "_fidx",
                     "_pattern_rows", "base_x"):
            setattr(self, name, None)

    # -- vectors ---------------------------------------------------------------------------
    def pack(self, x, period) -> np.ndarray:
        """Positions (n_local, 2) and L -> the needed vector (the strip's DOFs, then L)."""
        q = np.empty(len(self.needed))
        q[: self.nl] = np.asarray(x).reshape(-1)[self.need_flat]
        if self.dm.ldof >= 0:
            q[-1] = period
        return q

    def state_from_needed(self, qn):
        x = self.base_x.copy()
        x.reshape(-1)[self.need_flat] = qn[: self.nl]
        period = float(qn[-1]) if self.dm.ldof >= 0 else self.base_period
        return x, period

    unpack = state_from_needed

    def owned_of(self, qn) -> np.ndarray:
        """The owned rows of a needed vector (what this process sets in a PETSc vector)."""
        a = qn[self.own_lo_loc:self.own_hi_loc]
        return np.append(a, qn[-1]) if self.owns_l else a

    @staticmethod
    def rows_of(r) -> np.ndarray:
        """A residual-like vector is the owned rows already."""
        return r

    # -- the rows of this process ------------------------------------------------------------
    def residual_rows(self, x, period, sigma) -> np.ndarray:
        with event("kernels"):
            d, n, f = self._local_bond_state(x, period)
            fe = element_forces(n, f, self.bs)
            R = np.bincount(self._fidx, weights=fe.reshape(-1), minlength=self.own_hi_loc - self.own_lo_loc + 1)[1:]
            if self.control == "stress":
                R[self._lty] -= sigma * period / self.ntop
            if self.dm.ldof >= 0:
                dl = self.view.sum_to_last(float(fe[self._own_seam, 4].sum()))
                if self.owns_l:
                    R = np.append(R, dl)
        return R

    def _components(self, x, period):
        d, n, f = self._local_bond_state(x, period)
        k = stiffness_component_array(n[:, 0], n[:, 1], d, self.bd0, f, self.c0)
        del d, n, f
        if self._pattern_rows is not None:
            kp = np.zeros((len(self._pattern_keys), 3))
            kp[self._pattern_rows] = k
            k = kp
        return k

    def jacobian_rows(self, x, period, sigma, frozen_load=False, diag_shift=0.0, out=None) -> np.ndarray:
        """CSR values of this process's rows (the owner of L: L's row last); ``out``: the
        array to assemble into, returned."""
        with event("kernels"):
            k = self._components(x, period)
        with event("assembly"):
            extra = None
            if len(self._main.extra_slot):
                extra = np.full(len(self._main.extra_slot), 0.0 if frozen_load else -sigma / self.ntop)
            nm = self._main.nnz
            nl = len(self._lunion) if self.dm.ldof >= 0 and self.owns_l else 0
            data = out if out is not None else np.empty(nm + nl)    # (L's row written after the rows: no copy)
            self._main.assemble_components(k, self._take, self._coef, extra, diag_shift, out=data[:nm])
            if self.dm.ldof < 0:
                return data
            mine = self._lrow.assemble_components(k[self._lseam], self._ltake, self._lcoef) if self._lrow \
                is not None else np.zeros(0)
            parts = self.view.gatherv_to_last(mine, self._lcounts if self.owns_l else None)
            if not self.owns_l:
                return data
            lrow = data[nm:]
            lrow[:] = np.bincount(self._lslots, weights=parts, minlength=len(self._lunion))
            lrow[self._ldiag] += diag_shift
            return data

    def jacobian_values(self, q, sigma, frozen_load=False, diag_shift=0.0, out=None):
        x, period = self.unpack(q)
        return self.jacobian_rows(x, period, sigma, frozen_load, diag_shift, out)

    def residual(self, q, sigma) -> np.ndarray:
        """R(q) on the owned rows (q a needed vector)."""
        x, period = self.unpack(q)
        return self.residual_rows(x, period, sigma)

    def diag_mean(self, data) -> float:
        d = data[self.pattern.diag_slot]
        return self.view.allsum(float(np.abs(d).sum())) / self.ndof if self.ndof else 0.0

    def owned_modes(self, mode, n):
        """The owned rows of a rigid-body mode (2 n_local,) for a PETSc vector of the first
        ``n`` unknowns (GAMG's near-null space)."""
        a = mode[self.dm.free_flat]
        return np.append(a, 0.0) if (self.owns_l and n > self.nfree) else a
