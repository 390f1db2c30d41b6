"""The PETSc solver of one topology: SNES (Newton + line search) and its linear solver.

A :class:`NewtonSolver` owns the PETSc objects of one :class:`~ncdtruss.problem.TrussProblem`
(the AIJ matrix of its pattern, the work vectors, the SNES and its KSP, under MPI the
ghost scatter), reused across load increments and Newton iterations and destroyed with
the topology. Its callbacks take numpy views of PETSc's vectors and call the problem.

All PETSc objects use the options prefix ``ncd_`` (``-ncd_snes_monitor``,
``-ncd_ksp_type``, ``-ncd_pc_factor_mat_solver_type mumps`` ...). Defaults are set on the
objects (``newtonls`` with the ``bt`` line search, ``preonly`` + LU with AMD ordering),
then ``setFromOptions`` lets the command line override them; the few defaults petsc4py
3.18 cannot set on an object are inserted in the options database only while
``setFromOptions`` reads them (:class:`~ncdtruss._petsc.options_defaults`), so the
database is left as it was found.

Linear solvers (``solver.linear``):

lu    : preonly + PETSc's LU with AMD ordering; a zero pivot is shifted (a floppy mode the
        local rigidity check did not catch carries no force, so the residual has no
        component along it and any step along it is as good as another;
        docs/stability.md). ``-ncd_pc_factor_shift_type none`` turns it off.
mumps : preonly + MUMPS LU with null-pivot detection (ICNTL(24) = 1).
gamg  : GMRES + smoothed-aggregation AMG with the rigid-body modes of the current
        positions as near-null space; with the period L free, AMG gets the particle block
        and L its own one-unknown block (multiplicative field split). The interpolation is
        reused while the topology lives. A failed Krylov solve falls back to MUMPS for the
        rest of this topology.
auto  : PETSc's LU up to LU_MAX_DOFS (4000) unknowns, MUMPS up to ``direct_max_dofs``
        (500 000), GAMG above (MUMPS instead of LU on several MPI ranks, PETSc's LU being
        serial).
"""
from __future__ import annotations

import numpy as np

from ._petsc import get_petsc, options_defaults
from .assembly import BorderedMatrix, PetscMatrix

PREFIX = "ncd_"
# Newton's tolerances: forces are O(c0 strain); quadratic convergence makes a tight
# absolute floor cheap (the absolute one is the problem's, above its rounding floor).
# Overridable by -ncd_snes_rtol / -ncd_snes_atol / ...
SNES_RTOL = 1e-10
SNES_STOL = 1e-14
SNES_MAX_IT = 50
# solver.linear = "auto" (benchmarks/scaling.py, one loading increment, docs/scaling.md):
# PETSc's LU up to LU_MAX_DOFS unknowns (10^3 particles: 0.016 s, MUMPS 0.017 s), MUMPS up to
# direct_max_dofs (10^4: 0.26 s against GAMG 0.30 s and LU 0.36 s; 10^5: 2.6 s against GAMG
# 4.4 s and LU 8.8 s, with twice GAMG's memory), GAMG above (10^6: GAMG 40.0 s and 5.0 GB,
# MUMPS 46.7 s and 11.5 GB)
LU_MAX_DOFS = 4000
DIRECT_MAX_DOFS = 500000
# MUMPS factors a symmetric Jacobian (strain control; stress control with L fixed) as
# LDL^T, and orders it by AMF up to this many unknowns (its analysis 6x faster than the
# default's, the numeric factorization as fast; above, the default's nested dissection
# factors 15-25 % faster). One strain-controlled increment at 100^2: 0.12 s against 0.21 s
# with LU and the default ordering (docs/scaling.md)
MUMPS_AMF_MAX_DOFS = 100000
# GAMG's Krylov solve: tight enough that Newton keeps its quadratic rate to its atol
KSP_RTOL = 1e-9
KSP_MAX_IT = 1000
SNES_DIVERGED_LINEAR_SOLVE = -3
# Under a direct solver Newton's Jacobian and its factorization are kept (a chord step)
# while |R| falls at least this much per iteration, across iterations and load increments
# of one topology; a slower step refreshes it at the next iteration. -ncd_chord_rate
# overrides (0: a new Jacobian at every iteration, plain Newton). The batch engine's lanes
# use the same rate.
CHORD_RATE = 0.1


def symmetric_jacobian(problem) -> bool:
    """Whether ``problem``'s Jacobian is symmetric: it is the Hessian of the bonds' energy
    except under stress control with the period free, where the top row's load (σ times
    the current width L) adds the column dR_y,top/dL without its transpose."""
    return problem.control != "stress" or problem.dm.ldof < 0


def linear_kind(linear: str, ndof: int, direct_max_dofs: int, processes: int = 1) -> str:
    """The linear solver ``solver.linear`` means for a system of ``ndof`` unknowns."""
    big = ndof > direct_max_dofs
    if processes > 1:  # PETSc's LU is serial
        return "gamg" if linear == "gamg" or (linear == "auto" and big) else "mumps"
    if linear != "auto":
        return linear
    if big:
        return "gamg"
    return "lu" if ndof <= LU_MAX_DOFS else "mumps"


class KspSetup:
    """Mixin of :class:`NewtonSolver`: how its KSPs are configured for each linear solver
    kind, GAMG's near-null space and field split, and the fallback to MUMPS."""

    def _configure_ksp(self, ksp, kind) -> dict:
        """Set the linear solver of ``ksp`` (its prefix set) to ``kind``; returns the
        defaults to insert while its ``setFromOptions`` runs."""
        PETSc = get_petsc()
        pc = ksp.getPC()
        if kind in ("lu", "mumps"):
            ksp.setType("preonly")
            pc.setType("lu")
            if kind == "mumps":
                self._use_mumps(ksp)
                return {}
            # AMD: the smallest factor and the fastest factorization at every size
            # measured (3.5x faster than PETSc's default ND at 100 x 100; docs/scaling.md)
            pc.setFactorOrdering("amd")
            if ksp.getOptionsPrefix() == PREFIX:  # Newton's own solve only, as before the descent path
                pc.setFactorShift(PETSc.Mat.FactorShiftType.NONZERO)
            return {}
        if kind != "gamg":
            raise ValueError(f"unknown linear solver {kind!r}")
        ksp.setType("gmres")
        ksp.setGMRESRestart(100)
        ksp.setTolerances(rtol=KSP_RTOL, atol=1e-14 * self.problem.c0, max_it=KSP_MAX_IT)
        if self.problem.dm.ldof < 0:
            pc.setType("gamg")
            self.A.mat.setNearNullSpace(self._near_null_space(False))
            return {"pc_gamg_reuse_interpolation": "true"}
        # The period L couples every unknown on the seam (a row and column of ~4 ny
        # entries) and spoils AMG's aggregation: AMG gets the particle block, L its own
        # one-unknown block, multiplicatively (block Gauss-Seidel). 23 instead of 35
        # GMRES iterations at 1e5 particles. The matrix is then a nest
        # (assembly.BorderedMatrix): the split's particle block is its block A, not a copy.
        pc.setType("fieldsplit")
        iu, il = self._split_is()
        pc.setFieldSplitIS(("u", iu), ("l", il))
        pc.setFieldSplitType(PETSc.PC.CompositeType.MULTIPLICATIVE)
        iu.compose("nearnullspace", self._near_null_space(True))
        ku, kl = pc.getFieldSplitSubKSP()
        for sub, sub_pc in ((ku, "gamg"), (kl, "jacobi")):
            sub.setType("preonly")
            sub.getPC().setType(sub_pc)
        with options_defaults(ku.getOptionsPrefix(), {"pc_gamg_reuse_interpolation": "true"}):
            ku.setFromOptions()
        return {}

    def _use_mumps(self, ksp):
        """MUMPS with null-pivot detection (ICNTL(24) = 1): LDL^T (PETSc's Cholesky, MUMPS's
        symmetric indefinite factorization) when the Jacobian is symmetric, else LU; up to
        :data:`MUMPS_AMF_MAX_DOFS` unknowns with the AMF ordering (ICNTL(7) = 2). The
        options -ncd_mat_mumps_icntl_7 and -ncd_mat_mumps_icntl_24 override them, and
        ``-ncd_pc_type lu -ncd_pc_factor_mat_solver_type mumps`` gives MUMPS's LU."""
        pc = ksp.getPC()
        p = self.problem
        pc.setType("cholesky" if self.zero_load_only or symmetric_jacobian(p) else "lu")
        pc.setFactorSolverType("mumps")
        ksp.setOperators(self.A.mat)
        pc.setFactorSetUpSolverType()
        f = pc.getFactorMatrix()
        # (the factor made here has no options prefix of its own: without one it would
        # read -mat_mumps_* instead of the KSP's -ncd_mat_mumps_*)
        f.setOptionsPrefix(ksp.getOptionsPrefix())
        f.setMumpsIcntl(24, 1)
        if p.ndof <= MUMPS_AMF_MAX_DOFS:
            self._amf.add(ksp.getOptionsPrefix())

    def _factoring(self, ksp):
        """The options PETSc's MUMPS interface reads when it factors (not in
        ``setFromOptions``), as defaults around a solve of ``ksp``: ICNTL(7) = 2 (AMF)
        where :meth:`_use_mumps` chose it. (``MatMumpsSetIcntl(7, 2)`` on the factor before
        its first factorization was not used in PETSc 3.18 here, measured by INFOG(7),
        while ICNTL(24) set that way was.)"""
        prefix = ksp.getOptionsPrefix()
        return options_defaults(prefix, {"mat_mumps_icntl_7": "2"} if prefix in self._amf else {})

    def _field_split_kept(self) -> bool:
        """Whether the KSPs keep the field split under GAMG (no -ncd_pc_type or
        -ncd_descent_pc_type of another kind): only a field split takes the nest of
        :class:`~ncdtruss.assembly.BorderedMatrix` (other PCs want an AIJ)."""
        PETSc = get_petsc()
        return all(PETSc.Options(self.prefix + sub).getString("pc_type", "fieldsplit") == "fieldsplit"
                   for sub in ("", "descent_"))

    def _split_is(self):
        """Index sets of the particle unknowns and of the period, rows of this process."""
        PETSc = get_petsc()
        if self._is is None:
            p = self.problem
            if getattr(self.A, "bordered", False):
                self._is = self.A.split_is()
            else:
                ulo, uhi = min(p.lo, p.nfree), min(p.hi, p.nfree)
                owns = 1 if p.lo <= p.dm.ldof < p.hi else 0
                self._is = (PETSc.IS().createStride(uhi - ulo, ulo, 1, comm=self.comm),
                            PETSc.IS().createStride(owns, p.dm.ldof, 1, comm=self.comm))
            self._owned += list(self._is)
        return self._is

    def _near_null_space(self, particles_only):
        """Rigid-body modes (x, y translation, in-plane rotation) on the particle unknowns,
        zero on the period (or without it: ``particles_only``), orthonormalized (PETSc
        requires it)."""
        PETSc = get_petsc()
        if particles_only in self._nns:
            return self._nns[particles_only]
        p = self.problem
        c = p.base_x - p.centre       # (the same point on every process)
        modes = np.zeros((3, 2 * len(c)))
        modes[0, 0::2] = 1.0
        modes[1, 1::2] = 1.0
        modes[2, 0::2] = -c[:, 1]
        modes[2, 1::2] = c[:, 0]
        n = p.nfree if particles_only else p.ndof
        vecs = []
        for m in modes:
            v = self._vec(n)
            v.setArray(p.owned_modes(m, n))
            for u in vecs:  # Gram-Schmidt with PETSc's (parallel) dot products
                v.axpy(-v.dot(u), u)
            v.normalize()
            vecs.append(v)
        ns = PETSc.NullSpace().create(vectors=vecs, comm=self.comm)
        self._owned.append(ns)
        self._nns[particles_only] = ns
        return ns

    def near_null_space_vectors(self) -> np.ndarray:
        """The near-null space handed to GAMG as rows of a (3, n) array (this process's
        rows), or an empty array when the solver is not GAMG."""
        ns = self._nns.get(True) or self._nns.get(False)
        return np.array([v.getArray() for v in ns.getVecs()]) if ns is not None else np.zeros((0, 0))

    def _fall_back(self, ksp):
        """Switch ``ksp`` to MUMPS for the rest of this topology (after GAMG failed); MUMPS
        factors an AIJ matrix, so a nest (:class:`~ncdtruss.assembly.BorderedMatrix`) is
        made one first (its values are set by the next Jacobian)."""
        if getattr(self.A, "bordered", False) and self.A._aij is None:
            self.A.to_aij()
            self._snes.setJacobian(self._snes_jacobian, self.A.mat)
            self._factored = False    # (the new matrix holds no Jacobian: no chord step on it)
        ksp.setType("preonly")
        ksp.setTolerances(rtol=KSP_RTOL)
        self._use_mumps(ksp)
        self.fell_back = True


class NewtonSolver(KspSetup):
    """SNES + KSP of one matrix pattern: of one bond set, and of the next ones that take it
    over (:meth:`adopt`).

    problem : the :class:`~ncdtruss.problem.TrussProblem`
    prefix  : PETSc options prefix (``ncd_``; the t = 0 moduli use ``ncd_moduli_``)
    linear, direct_max_dofs : ``solver.linear`` and ``solver.direct_max_dofs``
    comm    : the PETSc communicator of a distributed problem (None: COMM_SELF)
    """

    def __init__(self, problem, prefix=PREFIX, linear="auto", direct_max_dofs=DIRECT_MAX_DOFS, comm=None):
        PETSc = get_petsc()
        self.problem = p = problem
        self.prefix = prefix
        self.comm = comm if comm is not None and comm.getSize() > 1 else PETSc.COMM_SELF
        self.kind = linear_kind(linear, p.ndof, int(direct_max_dofs), self.comm.getSize())
        self.fell_back = False
        self.sigma = 0.0
        self.chord_rate = float(PETSc.Options(prefix).getReal("chord_rate", CHORD_RATE))
        self._chord = self.chord_rate > 0   # this solve may keep the Jacobian
        self._factored = False              # the matrix holds a Jacobian Newton's PC was set up with
        self._kept = None
        self.solves = 0                     # solves on this topology so far
        # the first solve on a topology made by events relaxes them: plain Newton there
        # (from a state off equilibrium a kept Jacobian can lead the iterates of an
        # unstable avalanche to another equilibrium; measured in the descent-strain golden
        # case); the following solves follow the elastic path and keep it
        self.newton_first = True
        self._prev_norm = np.inf
        self.chord_steps = 0                # iterations of the last solve on a kept Jacobian
        self._last_kept = False             # the last iteration's Jacobian was the kept one
        self.history = None
        self._owned = []          # PETSc objects to destroy
        self._snes = self._ksp_descent = self._is = self._scatter = self.A = None
        self._nns = {}
        self._amf = set()         # prefixes of the KSPs whose MUMPS orders by AMF
        # set by the caller of a topology only ever solved at zero load (the t = 0 moduli of
        # a strain-controlled run): its Jacobian is symmetric under either control
        self.zero_load_only = False
        if p.ndof > 0:
            self._build()

    # -- PETSc objects -------------------------------------------------------------
    def _vec(self, n=None):
        """A PETSc vector of the rows [lo, hi) of this process (serial: all)."""
        PETSc = get_petsc()
        p = self.problem
        if self.comm.getSize() == 1:
            v = PETSc.Vec().createSeq(p.ndof if n is None else n, comm=PETSc.COMM_SELF)
        elif n is None:
            v = PETSc.Vec().createMPI((p.hi - p.lo, p.ndof), comm=self.comm)
        else:  # the first n unknowns (the particle block)
            lo, hi = min(p.lo, n), min(p.hi, n)
            v = PETSc.Vec().createMPI((hi - lo, n), comm=self.comm)
        self._owned.append(v)
        return v

    def _build(self):
        PETSc = get_petsc()
        p = self.problem
        local = None if p.partition is None else p.hi - p.lo
        if self.kind == "gamg" and p.dm.ldof >= 0 and self._field_split_kept():
            # the field split's particle block without a copy
            self.A = BorderedMatrix(p.pattern, p.dm.ldof, comm=self.comm,
                                    rows=None if p.partition is None else (p.lo, p.hi))
        else:
            self.A = PetscMatrix(p.pattern, comm=self.comm, local_rows=local)
        self._xv, self._rv, self._bv, self._sv = self._vec(), self._vec(), self._vec(), self._vec()
        if p.partition is not None:
            self._xn = PETSc.Vec().createSeq(len(p.needed), comm=PETSc.COMM_SELF)
            is_need = PETSc.IS().createGeneral(p.needed.astype(PETSc.IntType), comm=PETSc.COMM_SELF)
            self._scatter = PETSc.Scatter().create(self._xv, is_need, self._xn, None)
            is_need.destroy()
            self._owned += [self._xn, self._scatter]
        snes = PETSc.SNES().create(comm=self.comm)
        self._owned.append(snes)
        snes.setOptionsPrefix(self.prefix)
        snes.setType("newtonls")
        snes.setTolerances(rtol=SNES_RTOL, atol=p.atol, stol=SNES_STOL, max_it=SNES_MAX_IT)
        snes.setFunction(self._snes_function, self._rv)
        snes.setJacobian(self._snes_jacobian, self.A.mat)
        with options_defaults(snes.getKSP().getOptionsPrefix(), self._configure_ksp(snes.getKSP(), self.kind)):
            snes.setFromOptions()
        self._snes = snes

    # -- vectors <-> numpy -------------------------------------------------------------
    def _set(self, v, full, rows=False):
        """Set ``v`` from an unknown vector, or (``rows``) from a residual-like vector."""
        p = self.problem
        v.setArray(p.rows_of(full) if rows else p.owned_of(full))

    def _get_full(self, v) -> np.ndarray:
        """The problem's unknown vector of ``v``: all of it (serial, or gathered from every
        process), or on a strip the unknowns its bonds need (:mod:`ncdtruss.strip_problem`)."""
        p = self.problem
        if p.distributed_local:
            return self._read(v).copy()
        a = v.getArray(readonly=True)
        return a.copy() if p.partition is None else p.partition.allgather(a)

    def _read(self, X):
        """The unknowns this process reads (serial: all of X)."""
        if self._scatter is None:
            return X.getArray(readonly=True)
        PETSc = get_petsc()
        self._scatter.scatter(X, self._xn, addv=PETSc.InsertMode.INSERT_VALUES, mode=PETSc.ScatterMode.FORWARD)
        return self._xn.getArray(readonly=True)

    def _snes_function(self, snes, X, F):
        x, period = self.problem.state_from_needed(self._read(X))
        F.setArray(self.problem.residual_rows(x, period, self.sigma))

    def _snes_jacobian(self, snes, X, J, P):
        """The Jacobian at X, or, under a direct solver, the kept one and its factorization
        (a chord step) while the last step cut |R| by at least ``chord_rate``. (GAMG
        gets a new matrix and preconditioner at every iteration: keeping its
        preconditioner costs more Krylov iterations than its set-up, measured.)"""
        fnorm = snes.getFunctionNorm()
        slow = snes.getIterationNumber() > 0 and fnorm > self.chord_rate * self._prev_norm
        self._prev_norm = fnorm
        self._last_kept = self._chord and self._factored and not slow and self._direct()
        if self._last_kept:
            self.chord_steps += 1
            return              # the matrix unchanged: the PC keeps its factorization
        x, period = self.problem.state_from_needed(self._read(X))
        self.keep_jacobian(x, period, self.sigma)

    def adopt(self, problem):
        """Go on with ``problem``, a new bond set with the same DOF map whose pattern is
        this solver's (:meth:`~ncdtruss.problem.TrussProblem.can_share_pattern`): the
        matrix, SNES, KSP and the symbolic factorization stay; the first solve is plain
        Newton (it relaxes the events that made the bond set)."""
        self.problem = problem
        if not get_petsc().Options(self.prefix).hasName("snes_atol"):
            self._snes.setTolerances(atol=problem.atol)
        self.fell_back = False
        self.solves, self.newton_first, self._factored, self._kept = 0, True, False, None

    def _chord_allowed(self) -> bool:
        return self.chord_rate > 0 and (self.solves > 0 or not self.newton_first)

    def _direct(self) -> bool:
        return self._snes.getKSP().getType() == "preonly"

    def keep_jacobian(self, x, period, sigma):
        """Assemble the Jacobian at positions x, period and load σ as the one Newton keeps."""
        self.A.set_values(self.problem.jacobian_rows(x, period, sigma, out=self.value_buffer()))
        self._factored = True
        # (x is the callers' own array: the problem makes a new one per call, a restart
        # passes the checkpoint's; not copied, 16 MB at 10^6 particles)
        self._kept = (x, float(period), float(sigma))

    def value_buffer(self):
        """The matrix's own value array a Jacobian may be assembled into in place (the
        nest on one process), or None."""
        return self.A.value_buffer()

    def checkpoint_jacobian(self):
        """(x, period, σ) where the Jacobian Newton keeps into the next increment was
        assembled, or None (none kept). On strips each process notes its own positions
        (its checkpoint is its own); replicated under MPI None: rank 0 alone checkpoints,
        and each process holds only the positions its rows need, so a restarted replicated
        run assembles a new one."""
        replicated = self.problem.partition is not None and not self.problem.distributed_local
        if replicated or not (self._factored and self.chord_rate > 0 and self._direct()):
            return None
        return self._kept

    # -- solves ---------------------------------------------------------------------------
    def solve(self, q0, sigma=0.0, history=False):
        """Newton from q0 at load σ. Returns (q, converged, reason, iterations).

        When the linear solve fails under an iterative solver, the solve is repeated once
        from q0 with MUMPS (``fell_back`` is then set; the run counts it). A state whose
        recomputed residual is below the problem's floor is accepted (docs/stability.md).
        """
        self.sigma = float(sigma)
        p = self.problem
        if p.ndof == 0:
            return np.zeros(0), True, 1, 0
        snes = self._snes
        self._chord = self._chord_allowed()
        fell_back = False
        its = 0
        for attempt in range(3):
            if history:
                snes.setConvergenceHistory(length=SNES_MAX_IT + 1, reset=True)
            self._set(self._xv, q0)
            self._prev_norm, self.chord_steps, self._last_kept = np.inf, 0, False
            with np.errstate(all="ignore"), self._factoring(snes.getKSP()):
                snes.solve(None, self._xv)
            reason = snes.getConvergedReason()
            its += snes.getIterationNumber()    # (every attempt's iterations count)
            ksp = snes.getKSP()
            if reason == SNES_DIVERGED_LINEAR_SOLVE and not fell_back and ksp.getType() != "preonly":
                self._fall_back(ksp)
                fell_back = True
                continue
            if reason <= 0 and self._last_kept:
                # it failed on a kept Jacobian: again as plain Newton (one that failed on
                # new Jacobians, as plain Newton would, is not repeated)
                self._chord = False
                continue
            break
        self.solves += 1
        self._chord = self._chord_allowed()
        q = self._get_full(self._xv)
        if history:
            self.history = np.asarray(snes.getConvergenceHistory()[0], float)
        finite = p.all_finite(q)
        ok = reason > 0 and finite
        if not ok and finite:
            fnorm = p.norm(p.residual(q, self.sigma))  # recomputed: SNES may keep a stale norm
            if np.isfinite(fnorm) and fnorm <= p.floor:
                ok = True
        return q, bool(ok), int(reason), int(its)

    def _descent_ksp(self):
        PETSc = get_petsc()
        if self._ksp_descent is None:
            ksp = PETSc.KSP().create(comm=self.comm)
            self._owned.append(ksp)
            ksp.setOptionsPrefix(self.prefix + "descent_")
            ksp.setOperators(self.A.mat)
            with options_defaults(ksp.getOptionsPrefix(), self._configure_ksp(ksp, self.kind)):
                ksp.setFromOptions()
            self._ksp_descent = ksp
        return self._ksp_descent

    def linear_solve(self, data, rhs, newton_ksp=False):
        """Solve A(data) dq = rhs with this topology's matrix (CSR values ``data`` of this
        process's rows, or a function that makes them: then they are not held while the
        KSP sets up, 8 B per matrix entry off the moduli's peak, and made again for the
        fallback); ``rhs`` and the result are full vectors; None on failure.

        The KSP has the prefix ``ncd_descent_`` and the same solver kind as Newton's (MUMPS
        if that fails); ``newton_ksp``: Newton's own KSP instead (its options and, under
        GAMG, its hierarchy, which the next Newton solve then reuses).
        """
        PETSc = get_petsc()
        ksp = self._snes.getKSP() if newton_ksp else self._descent_ksp()
        if newton_ksp:
            ksp.setOperators(self.A.mat)
            ksp.getPC().setReusePreconditioner(False)
        self._factored = False        # the matrix no longer holds Newton's Jacobian
        values = data if callable(data) else (lambda: data)
        self.A.set_values(values())
        ksp.setOperators(self.A.mat)
        self._set(self._bv, rhs, rows=True)
        for attempt in range(2):
            try:
                with self._factoring(ksp):
                    ksp.solve(self._bv, self._sv)
                failed = ksp.getConvergedReason() < 0
            except PETSc.Error:  # zero pivot and the like
                failed = True
            failed = self.problem.any_true(failed)     # (every process takes the same branch)
            if failed and attempt == 0 and ksp.getType() != "preonly":
                self._fall_back(ksp)
                self.A.set_values(values())          # (a nest made AIJ has no values yet)
                ksp.setOperators(self.A.mat)
                continue
            break
        if failed:
            return None
        s = self._get_full(self._sv)
        return s if self.problem.all_finite(s) else None

    def destroy(self):
        for obj in reversed(self._owned):
            obj.destroy()
        self._owned = []
        self._snes = self._ksp_descent = self._is = self._scatter = None
        self._nns = {}
        if self.A is not None:
            self.A.destroy()
            self.A = None
