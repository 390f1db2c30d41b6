"""One specimen over MPI processes, replicated: the row partition of the solve.

Every specimen under ``mpiexec ncdtruss run`` runs on strips, with nothing replicated
(:mod:`ncdtruss.strip_run`: generated, from a positions file, or a network read from a
file, :mod:`ncdtruss.strip_network`); this module is the older path, which a
:class:`~ncdtruss.driver.Run` made with a communicator takes (``benchmarks/memory.py
--replicated`` measures it), in which every process holds the whole specimen and only the
solve is split:

PETSc holds the distributed objects (the AIJ matrix, the vectors, SNES/KSP and the
linear solver: MUMPS or GAMG, PETSc's own LU being serial; see :mod:`ncdtruss.newton`).
The unknowns are split into contiguous ranges at particle boundaries; particles are
numbered row by row, so each process owns a horizontal strip of the specimen (a spatial
partition), the last one also the period L.

Each process computes only the rows it owns (:class:`~ncdtruss.problem.TrussProblem`
with a :class:`Partition`): the element kernels of the bonds that touch its particles (a
bond across a strip boundary is computed by both owners, the usual owner-computes
overlap) and, on the owner of L, of every bond across the seam. It reads the unknowns it
needs (its own and the ghost particles of those bonds) with one PETSc scatter per
evaluation.

The rest of a run is replicated: the specimen, the bond set and the positions are held
by every process and the attach–detach update is evaluated by every process on the same
arrays (the converged unknowns are gathered to all after each solve), so all processes
make the same decisions without exchanging them; each topology checks that the bond
sets agree (:func:`check_replicated`). Records and files are written by rank 0 only, but
for the time series' VTU pieces: each rank writes the piece of its particles
(:mod:`ncdtruss.io.series`; the pieces follow contiguous particle ranges, not this
partition, which moves with the particles in the solve).
"""
from __future__ import annotations

import numpy as np


class Partition:
    """The rows [lo, hi) of a problem's unknowns that this rank of ``comm`` owns.

    comm     : a PETSc communicator with several processes
    nfree    : number of particle unknowns (they come first, the period L last)
    ndof     : number of unknowns
    free_flat: (nfree,) flat coordinate index of each particle unknown (increasing)
    """

    def __init__(self, comm, nfree, ndof, free_flat):
        self.comm = comm
        self._mpi = comm.tompi4py()
        self.nfree, self.ndof = int(nfree), int(ndof)
        self.bounds = self._cuts(comm.getSize(), free_flat // 2)
        rank = comm.getRank()
        self.lo, self.hi = int(self.bounds[rank]), int(self.bounds[rank + 1])
        self.counts = np.diff(self.bounds)

    @classmethod
    def factory(cls, comm):
        """A function problem -> Partition, for :class:`~ncdtruss.problem.TrussProblem`."""
        return lambda problem: cls(comm, problem.nfree, problem.ndof, problem.dm.free_flat)

    def _cuts(self, size, part):
        """Row ranges of ~equal numbers of unknowns, cut at particle boundaries (``part``
        is the particle of each particle unknown)."""
        nfree, ndof = self.nfree, self.ndof
        cuts = [0]
        for k in range(1, size):
            c = min(int(round(k * ndof / size)), nfree)
            if 0 < c < nfree:                   # back to the particle's first unknown
                c = int(np.searchsorted(part, part[c], side="left"))
            cuts.append(max(c, cuts[-1]))
        cuts.append(ndof)
        return np.asarray(cuts, np.int64)

    def local_bonds(self, edof, ldof) -> np.ndarray:
        """Indices of the bonds this process computes: those with a DOF in its rows and,
        on the owner of L, every bond across the seam (the L row)."""
        rows4 = edof[:, :4]
        mine = ((rows4 >= self.lo) & (rows4 < self.hi)).any(axis=1)
        if ldof >= 0 and self.lo <= ldof < self.hi:
            mine |= edof[:, 4] >= 0
        return np.flatnonzero(mine)

    def allgather(self, local) -> np.ndarray:
        """The full vector (ndof,) from every process's rows."""
        from mpi4py import MPI

        full = np.empty(self.ndof)
        self._mpi.Allgatherv(np.ascontiguousarray(local, float), [full, self.counts, self.bounds[:-1], MPI.DOUBLE])
        return full

    def allsum(self, value: float) -> float:
        from mpi4py import MPI

        return self._mpi.allreduce(value, op=MPI.SUM)


def check_replicated(comm, bonds, n, ndof):
    """Every process must hold the same bond set (the replicated decisions): an error
    naming the disagreement otherwise (a heterogeneous cluster?)."""
    from mpi4py import MPI

    keys = bonds.keys(n) if len(bonds) else np.zeros(0, np.int64)
    mine = np.array([len(bonds), int(np.sum(keys % 1000003)), ndof], np.int64)
    lo, hi = np.empty_like(mine), np.empty_like(mine)
    mpi = comm.tompi4py()
    mpi.Allreduce(mine, lo, op=MPI.MIN)
    mpi.Allreduce(mine, hi, op=MPI.MAX)
    if (lo != hi).any():
        raise RuntimeError(f"the processes disagree on the bond set (bonds {lo[0]}..{hi[0]}, unknowns "
                           f"{lo[2]}..{hi[2]}): the replicated attach-detach decisions diverged "
                           "(a heterogeneous cluster?)")
