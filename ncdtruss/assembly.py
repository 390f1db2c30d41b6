"""Assembly of element tangents into a PETSc AIJ matrix (eq 24–25).

The sparsity pattern and the scatter map (element entry → CSR slot) are built once per
topology in numpy; each Newton iteration only sums the element values into the CSR
value array (``numpy.bincount`` on the slot map) and hands it to PETSc:

* ``Mat.setPreallocationCOO`` / ``setValuesCOO`` where petsc4py has them (≥ 3.23.5);
* otherwise (Debian's 3.18) ``createAIJ(csr=(indptr, indices))`` for the pattern and
  ``setValuesCSR`` per iteration.

Fixed DOFs are eliminated (mapped to −1) and dropped from the pattern; every unknown
has a diagonal entry so that PETSc's LU never meets a structurally missing pivot.
"""
from __future__ import annotations

import numpy as np

from ._petsc import get_petsc, has_coo


class Pattern:
    """CSR pattern of one topology and the scatter map of its element entries.

    edof  : (b, 5) int64 element DOFs (x_I, y_I, x_J, y_J, L), −1 where fixed
    extra : (k, 2) int64 further (row, col) entries (load coupling), may be empty
    """

    def __init__(self, edof: np.ndarray, ndof: int, extra=None):
        self.ndof = int(ndof)
        self.edof = edof
        b = len(edof)
        rows = np.broadcast_to(edof[:, :, None], (b, 5, 5)).ravel()
        cols = np.broadcast_to(edof[:, None, :], (b, 5, 5)).ravel()
        valid = (rows >= 0) & (cols >= 0)
        self.valid = np.flatnonzero(valid)
        diag = np.arange(self.ndof, dtype=np.int64)
        extra = np.zeros((0, 2), np.int64) if extra is None else np.asarray(extra, np.int64).reshape(-1, 2)
        r_all = np.concatenate([rows[valid], diag, extra[:, 0]])
        c_all = np.concatenate([cols[valid], diag, extra[:, 1]])
        key = r_all * self.ndof + c_all
        uniq, inv = np.unique(key, return_inverse=True)
        self.nnz = len(uniq)
        self.rows = uniq // self.ndof
        self.cols = uniq % self.ndof
        nv = len(self.valid)
        self.slot = inv[:nv]
        self.diag_slot = inv[nv:nv + self.ndof]
        self.extra_slot = inv[nv + self.ndof:]
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(self.rows, minlength=self.ndof))])

    def values(self, ke: np.ndarray, extra_values=None, diag_shift=0.0) -> np.ndarray:
        """CSR value array from element tangents ``ke`` (b, 5, 5)."""
        data = np.bincount(self.slot, weights=ke.reshape(-1)[self.valid], minlength=self.nnz)
        if extra_values is not None and len(self.extra_slot):
            data += np.bincount(self.extra_slot, weights=extra_values, minlength=self.nnz)
        if diag_shift:
            data[self.diag_slot] += diag_shift
        return data

    def to_scipy(self, data):
        from scipy.sparse import csr_matrix

        return csr_matrix((data, self.cols, self.indptr), shape=(self.ndof, self.ndof))


class PetscMatrix:
    """A PETSc AIJ matrix with a fixed pattern, filled from CSR value arrays."""

    def __init__(self, pattern: Pattern, comm=None):
        PETSc = get_petsc()
        comm = comm or PETSc.COMM_SELF
        self.pattern = pattern
        it = PETSc.IntType
        self._indptr = pattern.indptr.astype(it)
        self._indices = pattern.cols.astype(it)
        self.use_coo = has_coo()
        n = pattern.ndof
        if self.use_coo:
            self.mat = PETSc.Mat().create(comm=comm)
            self.mat.setSizes((n, n))
            self.mat.setType(PETSc.Mat.Type.AIJ)
            # copies: PETSc sorts COO index arrays in place
            self.mat.setPreallocationCOO(pattern.rows.astype(it).copy(), pattern.cols.astype(it).copy())
        else:
            self.mat = PETSc.Mat().createAIJ((n, n), csr=(self._indptr, self._indices), comm=comm)
        self.mat.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)

    def set_values(self, data: np.ndarray) -> None:
        if self.use_coo:
            self.mat.setValuesCOO(data)
        else:
            self.mat.setValuesCSR(self._indptr, self._indices, data)
            self.mat.assemble()

    def destroy(self):
        if self.mat is not None:
            self.mat.destroy()
            self.mat = None
