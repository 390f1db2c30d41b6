"""Equilibrium of the frozen bond set: SNES (Newton + line search) on PETSc.

One :class:`Equilibrium` per topology (bond set + DOF map): it owns the pattern, the
AIJ matrix, the work vectors and the SNES, all reused across load increments and
Newton iterations and destroyed when the topology changes.

Unknowns q = (free particle coordinates, L). The residual is

    R(q) = ∂U/∂q − f_ext,   f_ext on each top-row y = σ L / n_top   (stress control)

(MODEL §4: the total vertical force F = σ L is shared equally by the top row, σ the
macro true stress). Its L-dependence gives the non-symmetric Jacobian entries
∂R_{y_top}/∂L = −σ / n_top. Under strain control the top row's y is prescribed, there
is no external term, and σ22 = (Σ_top ∂U/∂y) / L is the reaction.

All PETSc objects use the options prefix ``ncd_`` (``-ncd_snes_monitor``,
``-ncd_ksp_type``, ``-ncd_pc_factor_mat_solver_type mumps`` ...). Defaults set here:
``newtonls`` with the ``bt`` line search, ``preonly`` + LU; the command line overrides
them (``setFromOptions`` is called last).
"""
from __future__ import annotations

import numpy as np

from ._petsc import get_petsc
from .assembly import Pattern, PetscMatrix
from .dofs import build_dofmap
from .element import axial_force, element_forces, element_tangents, energy, geometry

PREFIX = "ncd_"

# default tolerances: forces are O(c0 * strain); quadratic convergence makes a tight
# absolute floor cheap. Overridable by -ncd_snes_rtol / -ncd_snes_atol / ...
SNES_RTOL = 1e-10
SNES_ATOL = 1e-12
SNES_STOL = 1e-14
SNES_MAX_IT = 50
# A state whose residual 2-norm is below RESIDUAL_FLOOR * c0 is an equilibrium even when
# Newton stopped without meeting its tolerances (a line search that cannot go below the
# rounding floor next to a nearly floppy mode): three orders above SNES_ATOL, far below
# any bond force that matters (c0 S >= 1e-4 c0 in practice).
RESIDUAL_FLOOR = 1e-9
# solver.linear = "auto": direct below this many unknowns, GAMG above. benchmarks/scaling.py,
# one loading increment: LU (AMD) 0.71 s, GAMG 0.65 s at 10^4 particles (2e4 unknowns);
# 14.8 s against 7.5 s at 10^5 (docs/scaling.md)
DIRECT_MAX_DOFS = 30000
# GAMG's Krylov solve: tight enough that Newton keeps its quadratic rate to SNES_ATOL
KSP_RTOL = 1e-9
KSP_MAX_IT = 1000
# KSP reasons that are a failed linear solve (and SNES's DIVERGED_LINEAR_SOLVE)
SNES_DIVERGED_LINEAR_SOLVE = -3


class Equilibrium:
    """Equilibrium solver for one topology.

    specimen : Specimen (for the boundary sets)
    bonds    : Bonds (all of them; rattler bonds are left out by the DOF map)
    x        : (n, 2) current positions, including the values of fixed coordinates
    period   : current L
    control  : "stress" or "strain"
    """

    def __init__(self, specimen, bonds, x, period, control="stress", c0=1.0, prefix=PREFIX,
                 linear="auto", direct_max_dofs=DIRECT_MAX_DOFS):
        self.specimen = specimen
        self.linear = linear
        self.direct_max_dofs = int(direct_max_dofs)
        self.fell_back = False
        self.control = control
        self.c0 = float(c0)
        self.prefix = prefix
        self.dm = dm = build_dofmap(specimen, x, period, bonds, c0=c0, control=control)
        ab = dm.active_bonds
        self.bi, self.bj = bonds.i[ab], bonds.j[ab]
        self.bs, self.bd0 = bonds.shift[ab], bonds.d0[ab]
        g = dm.gdof
        ldof = dm.ldof
        edof = np.column_stack([g[self.bi, 0], g[self.bi, 1], g[self.bj, 0], g[self.bj, 1],
                                np.where(self.bs != 0, ldof, -1)])
        self.top = specimen.top
        self.ntop = len(self.top)
        self.top_ydof = g[self.top, 1]
        self._ty = self.top_ydof[self.top_ydof >= 0]
        extra = None
        self._load_rows = np.zeros(0, np.int64)
        if control == "stress" and ldof >= 0:
            self._load_rows = self.top_ydof[self.top_ydof >= 0]
            extra = np.column_stack([self._load_rows, np.full(len(self._load_rows), ldof)])
        self.nfree = len(dm.free_flat)
        self._setup_pattern(edof, extra)
        self.base_x = np.array(x, dtype=float)
        self.base_period = float(period)
        # The residual's rounding floor: each bond force carries an error of about
        # c0 eps |x| / d0 (positions of magnitude |x| are subtracted), and the 2-norm sums
        # ndof of them, so it grows like sqrt(ndof) |x|: ~1e-14 c0 at 10 x 10 particles,
        # 1.3e-10 c0 measured at 1000 x 1000. Newton's absolute tolerance stays above it
        # (unchanged at paper size, where SNES_ATOL is larger), and so does the floor at
        # which a stalled state is accepted.
        extent = float(np.abs(self.base_x).max()) if self.base_x.size else 0.0
        d0 = float(np.mean(self.bd0)) if len(self.bd0) else 1.0
        rounding = 2.0 * np.finfo(float).eps * np.sqrt(max(self.ndof, 1)) * extent / d0
        self.atol = self.c0 * max(SNES_ATOL, rounding)
        self.floor = max(RESIDUAL_FLOOR * self.c0, 10.0 * self.atol)
        self.sigma = 0.0
        self.history = None
        self._snes = None
        self._ksp_descent = None
        self._bv = self._sv = None
        self.A = None
        if dm.ndof > 0:
            self._build_petsc()

    def _setup_pattern(self, edof, extra):
        """The CSR pattern and the residual scatter map (the rows this process computes)."""
        dm = self.dm
        self.pattern = Pattern.from_bonds(self.bi, self.bj, edof, dm.gdof, dm.ldof, dm.ndof, extra)
        flat = edof.reshape(-1)
        self._fvalid = np.flatnonzero(flat >= 0)
        self._fdofs = flat[self._fvalid]

    def linear_kind(self) -> str:
        """The linear solver this topology uses: "lu", "mumps" or "gamg"."""
        if self.linear != "auto":
            return self.linear
        return "lu" if self.ndof <= self.direct_max_dofs else "gamg"

    # -- state <-> unknowns -------------------------------------------------
    @property
    def ndof(self):
        return self.dm.ndof

    @property
    def top_loaded(self) -> bool:
        """Every top-row particle is in the solve (else the load has no path)."""
        return bool(self.dm.active[self.top].all())

    def pack(self, x, period) -> np.ndarray:
        q = np.empty(self.ndof)
        q[: self.nfree] = np.asarray(x).reshape(-1)[self.dm.free_flat]
        if self.dm.ldof >= 0:
            q[self.dm.ldof] = period
        return q

    def unpack(self, q):
        x = self.base_x.copy()
        x.reshape(-1)[self.dm.free_flat] = q[: self.nfree]
        period = q[self.dm.ldof] if self.dm.ldof >= 0 else self.base_period
        return x, float(period)

    def set_prescribed(self, x_values_mask, values):
        """Set fixed coordinates (e.g. the top row's y under strain control)."""
        self.base_x.reshape(-1)[x_values_mask] = values

    # -- physics --------------------------------------------------------------
    def _bond_state(self, x, period):
        _, d, n = geometry(x, period, self.bi, self.bj, self.bs)
        f = axial_force(d, self.bd0, self.c0)
        return d, n, f

    def residual(self, q, sigma=None):
        sigma = self.sigma if sigma is None else sigma
        x, period = self.unpack(q)
        d, n, f = self._bond_state(x, period)
        fe = element_forces(n, f, self.bs).reshape(-1)
        R = np.bincount(self._fdofs, weights=fe[self._fvalid], minlength=self.ndof)
        if self.control == "stress":
            R[self._ty] -= sigma * period / self.ntop
        return R

    def jacobian_values(self, q, sigma=None, frozen_load=False, diag_shift=0.0):
        sigma = self.sigma if sigma is None else sigma
        x, period = self.unpack(q)
        d, n, f = self._bond_state(x, period)
        ke = element_tangents(n, d, self.bd0, f, self.bs, self.c0)
        return self._csr_values(ke, sigma, frozen_load, diag_shift)

    def _csr_values(self, ke, sigma, frozen_load=False, diag_shift=0.0):
        """CSR values from element tangents ``ke`` and the load coupling ∂R_y,top/∂L."""
        extra = None
        if len(self.pattern.extra_slot):
            extra = np.full(len(self.pattern.extra_slot), 0.0 if frozen_load else -sigma / self.ntop)
        return self.pattern.values(ke, extra, diag_shift)

    def energy(self, q) -> float:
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

    # -- PETSc ----------------------------------------------------------------
    comm = None  # COMM_SELF; the distributed subclass sets its own

    def _petsc_comm(self):
        return get_petsc().COMM_SELF

    def _create_vec(self):
        return get_petsc().Vec().createSeq(self.ndof, comm=self._petsc_comm())

    def _set_vec(self, v, full):
        """Put the full unknown vector ``full`` into the PETSc vector ``v``."""
        v.setArray(full)

    def _get_full(self, v) -> np.ndarray:
        """The full unknown vector held by the PETSc vector ``v`` (every process)."""
        return v.getArray(readonly=True).copy()

    def _diag_mean(self, data) -> float:
        """Mean |diagonal| of the matrix with CSR values ``data``."""
        d = data[self.pattern.diag_slot]
        return float(np.mean(np.abs(d))) if len(d) else 0.0

    def _build_petsc(self):
        PETSc = get_petsc()
        self.A = PetscMatrix(self.pattern, comm=self._petsc_comm(), local_rows=self._local_rows())
        self._xv = self._create_vec()
        self._rv = self._create_vec()
        snes = PETSc.SNES().create(comm=self._petsc_comm())
        snes.setOptionsPrefix(self.prefix)
        snes.setType("newtonls")
        snes.setTolerances(rtol=SNES_RTOL, atol=self.atol, stol=SNES_STOL, max_it=SNES_MAX_IT)
        snes.setFunction(self._snes_function, self._rv)
        snes.setJacobian(self._snes_jacobian, self.A.mat)
        self._configure_ksp(snes.getKSP(), self.linear_kind())
        snes.setFromOptions()
        self._snes = snes

    def _local_rows(self):
        return None  # all rows (serial)

    def _configure_ksp(self, ksp, kind):
        """Set the linear solver of ``ksp`` (its options prefix already set) to ``kind``.

        lu    : preonly + PETSc's LU with AMD ordering; a zero pivot is shifted (a floppy mode the local
                rigidity check did not catch carries no force, so the residual has no
                component along it and any step along it is as good as another;
                docs/stability.md). ``-ncd_pc_factor_shift_type none`` turns it off.
        mumps : preonly + MUMPS LU with null-pivot detection (ICNTL(24) = 1).
        gamg  : GMRES + smoothed-aggregation AMG with the rigid-body modes of the current
                positions as near-null space; the interpolation is reused while the
                topology (this object) lives. A failed Krylov solve falls back to MUMPS
                for the rest of this topology (see :meth:`solve`).
        """
        PETSc = get_petsc()
        opts = PETSc.Options()
        prefix = ksp.getOptionsPrefix() or ""

        def default(name, value):  # (petsc4py 3.18 has no PC.setFactorShiftType &c.)
            if not opts.hasName(prefix + name):
                opts.setValue(prefix + name, value)

        pc = ksp.getPC()
        if kind in ("lu", "mumps"):
            ksp.setType("preonly")
            pc.setType("lu")
            if kind == "mumps":
                pc.setFactorSolverType("mumps")
                default("mat_mumps_icntl_24", "1")
            else:
                # AMD: the smallest factor and the fastest factorization at every size
                # measured (3.5x faster than PETSc's default ND at 100 x 100, whose factor
                # has 1.7x the nonzeros; docs/scaling.md)
                default("pc_factor_mat_ordering_type", "amd")
                if prefix == PREFIX:  # Newton's own solve only, as before the descent path
                    default("pc_factor_shift_type", "nonzero")
        elif kind == "gamg":
            ksp.setType("gmres")
            ksp.setTolerances(rtol=KSP_RTOL, atol=1e-14 * self.c0, max_it=KSP_MAX_IT)
            default("ksp_gmres_restart", "100")
            if self.dm.ldof < 0:
                pc.setType("gamg")
                default("pc_gamg_reuse_interpolation", "true")
                self.A.mat.setNearNullSpace(self._near_null_space())
            else:
                # The period L couples every unknown on the seam (a row and column of
                # ~4 ny entries) and spoils AMG's aggregation: AMG gets the particle
                # block, L its own one-unknown block, multiplicatively (block
                # Gauss-Seidel). 23 instead of 35 GMRES iterations at 1e5 particles.
                pc.setType("fieldsplit")
                iu, il = self._split_is()
                pc.setFieldSplitIS(("u", iu), ("l", il))
                pc.setFieldSplitType(PETSc.PC.CompositeType.MULTIPLICATIVE)
                iu.compose("nearnullspace", self._near_null_space(particles_only=True))
                default("fieldsplit_u_ksp_type", "preonly")
                default("fieldsplit_u_pc_type", "gamg")
                default("fieldsplit_u_pc_gamg_reuse_interpolation", "true")
                default("fieldsplit_l_ksp_type", "preonly")
                default("fieldsplit_l_pc_type", "jacobi")
        else:
            raise ValueError(f"unknown linear solver {kind!r}")

    def _row_range(self):
        """The rows (unknowns) this process owns."""
        return 0, self.ndof

    def _vec(self, lo, hi, n):
        """A PETSc vector of global size n whose rows [lo, hi) this process owns."""
        PETSc = get_petsc()
        if self._petsc_comm().getSize() == 1:
            return PETSc.Vec().createSeq(n, comm=PETSc.COMM_SELF)
        return PETSc.Vec().createMPI((hi - lo, n), comm=self._petsc_comm())

    def _split_is(self):
        """Index sets of the particle unknowns and of the period, rows of this process."""
        PETSc = get_petsc()
        if getattr(self, "_is", None) is None:
            lo, hi = self._row_range()
            ulo, uhi = min(lo, self.nfree), min(hi, self.nfree)
            ldof = self.dm.ldof
            owns = 1 if lo <= ldof < hi else 0
            comm = self._petsc_comm()
            self._is = (PETSc.IS().createStride(uhi - ulo, ulo, 1, comm=comm),
                        PETSc.IS().createStride(owns, ldof, 1, comm=comm))
        return self._is

    def _near_null_space(self, particles_only=False):
        """Rigid-body modes (x, y translation, in-plane rotation) on the particle unknowns,
        zero on the period (or without it: ``particles_only``), orthonormalized (PETSc
        requires it)."""
        PETSc = get_petsc()
        key = "_nns_u" if particles_only else "_nns"
        if getattr(self, key, None) is not None:
            return getattr(self, key)
        x = self.base_x
        c = x - x.mean(axis=0)
        modes = np.zeros((3, 2 * len(x)))
        modes[0, 0::2] = 1.0
        modes[1, 1::2] = 1.0
        modes[2, 0::2] = -c[:, 1]
        modes[2, 1::2] = c[:, 0]
        lo, hi = self._row_range()
        n = self.nfree if particles_only else self.ndof
        lo, hi = min(lo, n), min(hi, n)
        vecs = []
        for m in modes:
            full = np.zeros(n)
            full[: self.nfree] = m[self.dm.free_flat]
            v = self._vec(lo, hi, n)
            v.setArray(full[lo:hi])
            for u in vecs:  # Gram-Schmidt with PETSc's (parallel) dot products
                v.axpy(-v.dot(u), u)
            v.normalize()
            vecs.append(v)
        ns = PETSc.NullSpace().create(vectors=vecs, comm=self._petsc_comm())
        setattr(self, key, ns)
        self._nns_vecs = (getattr(self, "_nns_vecs", None) or []) + vecs
        return ns

    def _fall_back(self, ksp):
        """Switch ``ksp`` to MUMPS for the rest of this topology (after GAMG failed)."""
        ksp.setType("preonly")
        ksp.setTolerances(rtol=KSP_RTOL)
        pc = ksp.getPC()
        pc.setType("lu")
        pc.setFactorSolverType("mumps")
        opts = get_petsc().Options()
        prefix = ksp.getOptionsPrefix() or ""
        if not opts.hasName(prefix + "mat_mumps_icntl_24"):
            opts.setValue(prefix + "mat_mumps_icntl_24", "1")
        self.fell_back = True

    def _uses_krylov(self, ksp) -> bool:
        return ksp.getType() != "preonly"

    def _snes_function(self, snes, X, F):
        F.setArray(self.residual(X.getArray(readonly=True)))

    def _snes_jacobian(self, snes, X, J, P):
        self.A.set_values(self.jacobian_values(X.getArray(readonly=True)))

    def solve(self, q0, sigma=None, history=False):
        """Newton from q0. Returns (q, converged, reason, iterations).

        When the linear solve fails under an iterative solver, the solve is repeated
        once from q0 with MUMPS (``fell_back`` is then set; the runner counts it).
        """
        if sigma is not None:
            self.sigma = float(sigma)
        if self.ndof == 0:
            return np.zeros(0), True, 1, 0
        snes = self._snes
        for attempt in range(2):
            if history:
                snes.setConvergenceHistory(length=SNES_MAX_IT + 1, reset=True)
            self._set_vec(self._xv, q0)
            with np.errstate(all="ignore"):
                snes.solve(None, self._xv)
            reason = snes.getConvergedReason()
            ksp = snes.getKSP()
            if reason == SNES_DIVERGED_LINEAR_SOLVE and attempt == 0 and self._uses_krylov(ksp):
                self._fall_back(ksp)
                continue
            break
        its = snes.getIterationNumber()
        q = self._get_full(self._xv)
        if history:
            self.history = np.asarray(snes.getConvergenceHistory()[0], float)
        ok = reason > 0 and np.isfinite(q).all()
        if not ok and np.isfinite(q).all():
            fnorm = float(np.linalg.norm(self.residual(q)))  # recomputed: SNES may keep a stale norm
            if np.isfinite(fnorm) and fnorm <= self.floor:
                ok = True  # at the rounding floor: accepted (docs/stability.md)
        return q, bool(ok), int(reason), int(its)

    def linear_solve(self, data, rhs, newton_ksp=False):
        """Solve A(data) dq = rhs (prefix ``ncd_descent_``, same solver kind as Newton's,
        MUMPS if that fails); None on failure. ``rhs`` and the result are full vectors.

        ``newton_ksp``: use Newton's own KSP (its options, and under GAMG its hierarchy,
        which the next Newton solve then reuses) instead of the descent path's.
        """
        PETSc = get_petsc()
        if newton_ksp:
            if self._bv is None:
                self._bv = self._create_vec()
                self._sv = self._create_vec()
            ksp = self._snes.getKSP()
            ksp.setOperators(self.A.mat)
        elif self._ksp_descent is None:
            ksp = PETSc.KSP().create(comm=self._petsc_comm())
            ksp.setOptionsPrefix(self.prefix + "descent_")
            ksp.setOperators(self.A.mat)
            self._configure_ksp(ksp, self.linear_kind())
            ksp.setFromOptions()
            self._ksp_descent = ksp
            if self._bv is None:
                self._bv = self._create_vec()
                self._sv = self._create_vec()
        if not newton_ksp:
            ksp = self._ksp_descent
        self.A.set_values(data)
        ksp.setOperators(self.A.mat)
        self._set_vec(self._bv, rhs)
        for attempt in range(2):
            try:
                ksp.solve(self._bv, self._sv)
                failed = ksp.getConvergedReason() < 0
            except PETSc.Error:  # zero pivot and the like
                failed = True
            if failed and attempt == 0 and self._uses_krylov(ksp):
                self._fall_back(ksp)
                continue
            break
        if failed:
            return None
        s = self._get_full(self._sv)
        return s if np.isfinite(s).all() else None

    def descent_step(self, q, sigma, mu, max_move=None):
        """One damped step on the dead-load potential at load σ (MODEL §5).

        F = σ L is frozen at q; the step solves (K_U + μ diag) Δ = −R, K_U the
        symmetric stiffness of U (no load coupling since F is frozen), the step scaled
        so that no unknown moves more than ``max_move``. Returns (q_new, accepted,
        |R|_inf at q).
        """
        x, period = self.unpack(q)
        force = sigma * period if self.control == "stress" else 0.0
        R = self.residual(q, sigma)
        data = self.jacobian_values(q, sigma, frozen_load=True)
        scale = self._diag_mean(data) or self.c0
        data[self.pattern.diag_slot] += mu * scale
        dq = self.linear_solve(data, -R)
        rnorm = float(np.abs(R).max()) if len(R) else 0.0
        if dq is None or not (dq @ R < 0):
            return q, False, rnorm
        if max_move is not None:
            # no coordinate moves more than max_move in one step, so that the attach and
            # detach tests along the path do not step over an event
            big = float(np.abs(dq).max())
            if big > max_move:
                dq *= max_move / big
        q1 = q + dq
        with np.errstate(all="ignore"):
            ok = self.potential(q1, force) < self.potential(q, force)
        return (q1, True, rnorm) if ok else (q, False, rnorm)

    def particle_forces(self, x, period):
        """Internal forces on every particle (n, 2) and ∂U/∂L, for the active bonds."""
        d, n, f = self._bond_state(x, period)
        fe = element_forces(n, f, self.bs)
        npart = self.specimen.n
        fx = np.bincount(np.concatenate([self.bi, self.bj]), weights=np.concatenate([fe[:, 0], fe[:, 2]]), minlength=npart)
        fy = np.bincount(np.concatenate([self.bi, self.bj]), weights=np.concatenate([fe[:, 1], fe[:, 3]]), minlength=npart)
        return np.column_stack([fx, fy]), float(fe[:, 4].sum())

    def destroy(self):
        for name in ("_snes", "_ksp_descent", "_xv", "_rv", "_bv", "_sv", "_nns", "_nns_u", "_gather"):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.destroy()
                setattr(self, name, None)
        for obj in getattr(self, "_is", None) or ():
            obj.destroy()
        self._is = None
        for v in getattr(self, "_nns_vecs", None) or ():
            v.destroy()
        self._nns_vecs = None
        if self.A is not None:
            self.A.destroy()
            self.A = None


def make_equilibrium(specimen, bonds, x, period, control="stress", c0=1.0, prefix=PREFIX,
                     linear="auto", direct_max_dofs=DIRECT_MAX_DOFS, comm=None) -> Equilibrium:
    """An :class:`Equilibrium`, distributed over ``comm`` when it has several processes."""
    if comm is not None and comm.getSize() > 1:
        from .distributed import DistributedEquilibrium

        return DistributedEquilibrium(comm, specimen, bonds, x, period, control, c0, prefix,
                                      linear, direct_max_dofs)
    return Equilibrium(specimen, bonds, x, period, control, c0, prefix, linear, direct_max_dofs)


def initial_moduli(specimen, bonds, c0=1.0, eq=None, **solver):
    """E22 and ν of the specimen at t = 0 from the tangent (MODEL §6).

    A unit macro stress δσ22 under stress control: K δq = ∂f_ext/∂σ (the top row's y
    gets L0 / n_top). E22 = δσ / δε22 and ν = −δε11 / δε22 with δε22 = δH / H0,
    δε11 = δL / L0.

    ``eq``: the stress-controlled :class:`Equilibrium` of exactly this bond set at the
    initial positions, if the caller has one (a run under stress control does): its
    matrix is reused instead of building another topology (at 10^6 particles that
    saves ~20 s). Otherwise one is built with the options prefix ``ncd_moduli_``.
    """
    x = specimen.positions
    period = specimen.period0
    own = eq is None
    if own:
        eq = make_equilibrium(specimen, bonds, x, period, control="stress", c0=c0, prefix=PREFIX + "moduli_",
                              **solver)
    try:
        if eq.ndof == 0 or not eq.top_loaded:
            return float("nan"), float("nan")
        q = eq.pack(x, period)
        rhs = np.zeros(eq.ndof)
        rhs[eq.top_ydof] = period / eq.ntop
        # under GAMG Newton's KSP: its hierarchy is then the first Newton solve's
        dq = eq.linear_solve(eq.jacobian_values(q, 0.0), rhs, newton_ksp=eq.linear_kind() == "gamg")
        if dq is None:
            return float("nan"), float("nan")
        top_dy = dq[eq.top_ydof].mean()
        h0 = x[specimen.top, 1].mean() - x[specimen.bottom, 1].mean()
        dL = dq[eq.dm.ldof] if eq.dm.ldof >= 0 else 0.0
        e22 = h0 / top_dy
        nu = -(dL / period) / (top_dy / h0)
        return float(e22), float(nu)
    finally:
        if own:
            eq.destroy()
