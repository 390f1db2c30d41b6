"""One specimen distributed over MPI processes (``mpiexec -n K ncdtruss run ...``).

PETSc holds the distributed objects: the AIJ matrix, the vectors, SNES/KSP and the
linear solver (MUMPS or GAMG; PETSc's own LU is serial). The unknowns are split into
contiguous ranges at particle boundaries; particles are numbered row by row, so each
process owns a horizontal strip of the specimen (a spatial partition), the last one
also the period L.

Each process computes only the rows it owns: the element kernels of the bonds that
touch its particles (a bond across a strip boundary is computed by both owners, the
usual owner-computes overlap) and, on the owner of L, of every bond across the seam.
It reads the unknowns it needs (its own and the ghost particles of those bonds) with
one PETSc scatter per evaluation.

The rest of a run is replicated: the specimen, the bond set and the positions are held
by every process and the attach–detach update is evaluated by every process on the same
arrays (the converged unknowns are gathered to all after each solve), so all processes
make the same decisions without exchanging them; each topology checks that the bond
sets agree and stops with an error naming the processes if they do not. What grows
with the specimen on each process: O(n + b) numpy arrays for the replicated state (a
10^6-particle specimen: about 0.3 GB) and the owned rows of the matrix. Records and
files are written by rank 0 only (see the CLI).
"""
from __future__ import annotations

import numpy as np

from ._petsc import get_petsc
from .assembly import Pattern
from .element import element_forces, element_tangents, geometry, axial_force
from .solver import Equilibrium


def world_size() -> int:
    return get_petsc().COMM_WORLD.getSize()


class DistributedEquilibrium(Equilibrium):
    """:class:`~ncdtruss.solver.Equilibrium` with its rows split over ``comm``.

    The public methods keep the serial meaning (full vectors in and out on every
    process), so the runner does not know it runs distributed; the SNES callbacks work
    on the owned rows only.
    """

    def __init__(self, comm, *args, **kw):
        self.comm = comm
        self._mpi = comm.tompi4py()
        super().__init__(*args, **kw)
        self._check_replicated(args[1])

    def linear_kind(self) -> str:
        """PETSc's LU is serial: "lu" and small "auto" systems use MUMPS here."""
        if self.linear == "gamg" or (self.linear == "auto" and self.ndof > self.direct_max_dofs):
            return "gamg"
        return "mumps"

    # -- partition ---------------------------------------------------------
    def _partition(self):
        """Row ranges: ~equal numbers of unknowns, cut at particle boundaries."""
        size = self.comm.getSize()
        nfree, ndof = self.nfree, self.ndof
        part = self.dm.free_flat // 2          # particle of each particle unknown
        cuts = [0]
        for k in range(1, size):
            c = min(int(round(k * ndof / size)), nfree)
            if 0 < c < nfree:                   # back to the particle's first unknown
                c = int(np.searchsorted(part, part[c], side="left"))
            cuts.append(max(c, cuts[-1]))
        cuts.append(ndof)
        return np.asarray(cuts, np.int64)

    def _setup_pattern(self, edof, extra):
        dm = self.dm
        self.bounds = self._partition()
        rank = self.comm.getRank()
        self.lo, self.hi = lo, hi = int(self.bounds[rank]), int(self.bounds[rank + 1])
        self.counts = np.diff(self.bounds)
        owns_l = dm.ldof >= 0 and lo <= dm.ldof < hi
        rows4 = edof[:, :4]
        mine = ((rows4 >= lo) & (rows4 < hi)).any(axis=1)
        if owns_l:
            mine |= edof[:, 4] >= 0             # every bond across the seam: the L row
        self._lb = np.flatnonzero(mine)
        self.lbi, self.lbj = self.bi[self._lb], self.bj[self._lb]
        self.lbs, self.lbd0 = self.bs[self._lb], self.bd0[self._lb]
        ledof = edof[self._lb]
        lextra = None
        if extra is not None:
            lextra = extra[(extra[:, 0] >= lo) & (extra[:, 0] < hi)]
        full = Pattern.from_bonds(self.lbi, self.lbj, ledof, dm.gdof, dm.ldof, dm.ndof, lextra)
        self.pattern = full.restrict(lo, hi)
        # residual scatter: element force entries in owned rows
        flat = ledof.reshape(-1)
        sel = np.flatnonzero((flat >= lo) & (flat < hi))
        self._fvalid, self._fdofs = sel, flat[sel] - lo
        ty = self._ty
        self._lty = ty[(ty >= lo) & (ty < hi)] - lo
        # the unknowns this process reads: its own, its bonds' ghosts and L
        need = [np.arange(lo, hi), flat[flat >= 0]]
        if dm.ldof >= 0:
            need.append([dm.ldof])
        self._need = np.unique(np.concatenate(need)).astype(np.int64)
        self._need_free = self._need[self._need < self.nfree]
        self._need_flat = dm.free_flat[self._need_free]

    def _local_rows(self):
        return self.hi - self.lo

    def _row_range(self):
        return self.lo, self.hi

    def _check_replicated(self, bonds):
        """Every process must hold the same bond set (replicated decisions)."""
        n = self.specimen.n
        keys = bonds.keys(n) if len(bonds) else np.zeros(0, np.int64)
        mine = np.array([len(bonds), int(np.sum(keys % 1000003)), self.ndof], np.int64)
        from mpi4py import MPI

        lo = np.empty_like(mine)
        hi = np.empty_like(mine)
        self._mpi.Allreduce(mine, lo, op=MPI.MIN)
        self._mpi.Allreduce(mine, hi, op=MPI.MAX)
        if (lo != hi).any():
            raise RuntimeError(f"the processes disagree on the bond set (bonds {lo[0]}..{hi[0]}, "
                               f"unknowns {lo[2]}..{hi[2]}): the replicated attach-detach "
                               "decisions diverged (a heterogeneous cluster?)")

    # -- PETSc plumbing ----------------------------------------------------
    def _petsc_comm(self):
        return self.comm

    def _create_vec(self):
        return get_petsc().Vec().createMPI((self.hi - self.lo, self.ndof), comm=self.comm)

    def _set_vec(self, v, full):
        v.setArray(full[self.lo:self.hi])

    def _get_full(self, v) -> np.ndarray:
        return self._allgather(v.getArray(readonly=True))

    def _allgather(self, local) -> np.ndarray:
        from mpi4py import MPI

        full = np.empty(self.ndof)
        displ = self.bounds[:-1]
        self._mpi.Allgatherv(np.ascontiguousarray(local, float),
                             [full, self.counts, displ, MPI.DOUBLE])
        return full

    def _diag_mean(self, data) -> float:
        from mpi4py import MPI

        d = data[self.pattern.diag_slot]
        tot = self._mpi.allreduce(float(np.abs(d).sum()), op=MPI.SUM)
        return tot / self.ndof if self.ndof else 0.0

    def _build_petsc(self):
        super()._build_petsc()
        PETSc = get_petsc()
        self._xn = PETSc.Vec().createSeq(len(self._need), comm=PETSc.COMM_SELF)
        is_need = PETSc.IS().createGeneral(self._need.astype(PETSc.IntType), comm=PETSc.COMM_SELF)
        self._gather = PETSc.Scatter().create(self._xv, is_need, self._xn, None)
        is_need.destroy()

    def destroy(self):
        super().destroy()
        xn = getattr(self, "_xn", None)
        if xn is not None:
            xn.destroy()
            self._xn = None

    # -- rows of this process ---------------------------------------------------
    def _state_from_needed(self, qn):
        x = self.base_x.copy()
        x.reshape(-1)[self._need_flat] = qn[: len(self._need_free)]
        period = float(qn[-1]) if self.dm.ldof >= 0 else self.base_period
        return x, period

    def _read_needed(self, X):
        self._gather.scatter(X, self._xn, addv=get_petsc().InsertMode.INSERT_VALUES,
                             mode=get_petsc().ScatterMode.FORWARD)
        return self._state_from_needed(self._xn.getArray(readonly=True))

    def _local_bonds(self, x, period):
        _, d, n = geometry(x, period, self.lbi, self.lbj, self.lbs)
        return d, n, axial_force(d, self.lbd0, self.c0)

    def _residual_rows(self, x, period, sigma):
        d, n, f = self._local_bonds(x, period)
        fe = element_forces(n, f, self.lbs).reshape(-1)
        R = np.bincount(self._fdofs, weights=fe[self._fvalid], minlength=self.hi - self.lo)
        if self.control == "stress":
            R[self._lty] -= sigma * period / self.ntop
        return R

    def _jacobian_rows(self, x, period, sigma, frozen_load=False, diag_shift=0.0):
        d, n, f = self._local_bonds(x, period)
        ke = element_tangents(n, d, self.lbd0, f, self.lbs, self.c0)
        return self._csr_values(ke, sigma, frozen_load, diag_shift)

    def _snes_function(self, snes, X, F):
        x, period = self._read_needed(X)
        F.setArray(self._residual_rows(x, period, self.sigma))

    def _snes_jacobian(self, snes, X, J, P):
        x, period = self._read_needed(X)
        self.A.set_values(self._jacobian_rows(x, period, self.sigma))

    # -- the serial interface (full vectors) ------------------------------------
    def residual(self, q, sigma=None):
        sigma = self.sigma if sigma is None else sigma
        x, period = self.unpack(q)
        return self._allgather(self._residual_rows(x, period, sigma))

    def jacobian_values(self, q, sigma=None, frozen_load=False, diag_shift=0.0):
        """CSR values of the rows this process owns."""
        sigma = self.sigma if sigma is None else sigma
        x, period = self.unpack(q)
        return self._jacobian_rows(x, period, sigma, frozen_load, diag_shift)
