"""One specimen in the batch: its bond network over a fixed set of pairs, and its solver.

A lane keeps the specimen's bonds as flags on a *pair set*: every pair within R + skin of
a Verlet list built at some positions, and every bond (a bond is always such a pair: it
is at most (1 + S) R long). The sparsity pattern covers every pair between particles in
the solve, so an attachment or a detachment changes values, not the pattern; the PETSc
matrix (whose values are the lane's own numpy array), its LU factorization's symbolic
part and the KSP live until the pair set is rebuilt (the particles moved by half the
skin) or the DOF map changes (a particle became a rattler or stopped being one).
"""
from __future__ import annotations

import numpy as np

from .._petsc import get_petsc
from ..assembly import Pattern
from ..bonds import Bonds, decode_keys, pair_keys, pairs_within
from ..dofs import build_dofmap

SKIN = 0.1          # of R: the Verlet skin of the pair set (0.2 R before the strain was split off the
                    # motion: the dense 14 x 17 case ran 25 % more states per second with 0.07-0.1 R,
                    # its LU on fewer zero entries; 10 x 10 ensembles the same within the noise)


def moved_past_skin(moved, shrink, outer, skin):
    """Whether a pair outside a Verlet set (the pairs within ``outer`` = R + ``skin`` of
    the reference positions) may have come within R (scalars, or arrays of one value per
    lane). The particles' motion since the reference is split into an affine part A
    (diag(L/L_ref, H/H_ref) about the bottom row: the macroscopic strain) and the rest w,
    of largest size ``moved``; a pair's vector is then r = A r_ref + w_j − w_i, so with
    σ = min(L/L_ref, H/H_ref) its length is at least σ |r_ref| − 2 max|w| > σ outer −
    2 moved. The set is stale when that bound reaches R: 2 moved + (1 − σ) outer ≥ skin
    (``shrink`` = 1 − σ). The macroscopic strain alone (which moves the top row by
    ε H) then costs (R + skin) ε of the skin instead of 2 ε H."""
    return 2.0 * moved + shrink * outer >= skin


def affine_split(x, x_ref, period, period_ref, rows):
    """(largest non-affine displacement, 1 − σ) of one lane (:func:`moved_past_skin`);
    ``rows`` = (top, bottom) particle indices: H is the top row's mean y above the first
    bottom particle's (whose y is fixed)."""
    top, bottom = rows
    yb = x_ref[bottom[0], 1]
    axx = period / period_ref
    # (the means as sums in order, as BatchArrays.stale makes them for all lanes)
    ayy = (np.add.reduceat(x[top, 1], [0])[0] / len(top) - yb) / (np.add.reduceat(x_ref[top, 1], [0])[0] / len(top) - yb)
    wx = x[:, 0] - axx * x_ref[:, 0]
    wy = (x[:, 1] - yb) - ayy * (x_ref[:, 1] - yb)
    moved = float(np.sqrt(np.max(wx * wx + wy * wy))) if len(wx) else 0.0
    return moved, 1.0 - min(axx, ayy)


class PairSet:
    """The pairs of one specimen (sorted by key) and their bond state.

    i, j, s : (p,) int64 pairs (i < j, j's image at x_j + s L)
    bond    : (p,) bool, the pair is bonded
    d0      : (p,) float, rest length (1 where not bonded)
    born    : (p,) int64, the state after which the bond was made
    made, rank : (p,) int64, a bond's place in the scalar path's bond order, which is
              (made, rank): the initial bonds in their order (a network's: the file's),
              then each update's attached bonds appended in key order (attach_detach.update).
              made is 0 for an initial bond, 1 + the state of the update for an attached
              one (each update follows a recorded state); rank the index among the
              initial bonds, or the pair key. (``born`` does not do: a network file may
              set it.)

    ``order``: (made, rank) of ``bonds`` (default: initial bonds in their order).
    """

    def __init__(self, x, period, bonds: Bonds, radius, n, rows, order=None):
        self.n = n
        self.rows = rows         # (top, bottom) particle indices (the affine part of the motion)
        self.radius = radius
        self.skin = min(SKIN * radius, 0.5 * (period / 2 - radius))
        vi, vj, vs, _ = pairs_within(x, period, radius + self.skin)
        bkeys = bonds.keys(n)
        self.key = np.union1d(pair_keys(vi, vj, vs, n), bkeys)
        self.i, self.j, self.s = decode_keys(self.key, n)
        p = len(self.key)
        at = np.searchsorted(self.key, bkeys)
        self.bond = np.zeros(p, bool)
        self.bond[at] = True
        self.d0 = np.ones(p)
        self.d0[at] = bonds.d0
        self.born = np.zeros(p, np.int64)
        self.born[at] = bonds.born
        made, rank = order if order is not None else (0, np.arange(len(bonds), dtype=np.int64))
        self.made = np.zeros(p, np.int64)
        self.made[at] = made
        self.rank = np.zeros(p, np.int64)
        self.rank[at] = rank
        self.x_ref = np.array(x, float)
        self.period_ref = float(period)
        self.near_top = None     # (rules.top_reaction: the pairs with an end on the top row)

    def __len__(self):
        return len(self.key)

    def bonds(self) -> Bonds:
        """The bond set (in key order)."""
        b = self.bond
        return Bonds(self.i[b], self.j[b], self.s[b], self.d0[b].copy(), self.born[b].copy())

    def order(self):
        """(made, rank) of :meth:`bonds` (a new pair set of the same bonds keeps them)."""
        b = self.bond
        return self.made[b], self.rank[b]

    def scalar_order(self, idx):
        """The permutation that puts the bonds of pair indices ``idx`` in the scalar
        path's bond order."""
        return np.lexsort((self.rank[idx], self.made[idx]))

    def scalar_bonds(self) -> Bonds:
        """The bond set in the scalar path's bond order (the state a lane hands over)."""
        b = np.flatnonzero(self.bond)
        b = b[self.scalar_order(b)]
        return Bonds(self.i[b], self.j[b], self.s[b], self.d0[b].copy(), self.born[b].copy())

    def stale(self, x, period) -> bool:
        """The particles moved so far that a pair outside the set could have come within R."""
        moved, shrink = affine_split(x, self.x_ref, period, self.period_ref, self.rows)
        return bool(moved_past_skin(moved, shrink, self.radius + self.skin, self.skin))


class LaneSolver:
    """The DOF map, the pattern over the pair set and the PETSc objects of one lane.

    The matrix is created on the lane's own CSR arrays (``data`` is PETSc's value array:
    writing it and bumping the matrix state is the assembly); the KSP is preonly + LU
    (AMD ordering, zero pivots shifted, as the scalar path's Newton solve), its
    factorization reused (a chord step) until :meth:`refresh` asks for a new one.
    """

    def __init__(self, specimen, pairs: PairSet, x, period, control, c0, dm=None):
        # (dm: the DOF map of the same bonds, kept when only the pair set is new)
        self.dm = dm = dm if dm is not None else build_dofmap(specimen, x, period, pairs.bonds(), c0=c0,
                                                              control=control)
        g = dm.gdof
        act = dm.active
        self.in_pattern = act[pairs.i] & act[pairs.j]   # pairs between particles in the solve
        self.edof = np.column_stack([g[pairs.i, 0], g[pairs.i, 1], g[pairs.j, 0], g[pairs.j, 1],
                                     np.where(pairs.s != 0, dm.ldof, -1)])
        self.edof[~self.in_pattern] = -1
        top = specimen.top
        ty = g[top, 1]
        self.load_dofs = ty[ty >= 0]
        extra = None
        if control == "stress" and dm.ldof >= 0:
            extra = np.column_stack([self.load_dofs, np.full(len(self.load_dofs), dm.ldof)])
        self.pp = pp = np.flatnonzero(self.in_pattern)
        self.pattern = Pattern.from_bonds(pairs.i[pp], pairs.j[pp], self.edof[pp], g, dm.ldof, dm.ndof, extra)
        self.ndof = dm.ndof
        self.n_rattlers = dm.n_rattlers        # (the map is this solver's for its life)
        self.ntop = len(top)
        # each matrix entry from its pair's (kxx, kxy, kyy, -kxx, -kxy, -kyy, 0): the numbers of
        # Pattern.assemble_components (component * sign * shift^power) without the product
        take, coef = self.pattern.component_map(pairs.s[pp])
        row, comp = np.divmod(take.astype(np.int64), 3)
        self.take7 = np.where(coef == 0, 6, comp + 3 * (coef < 0)) + 7 * row
        self._petsc()

    def _petsc(self):
        PETSc = get_petsc()
        p = self.pattern
        it = PETSc.IntType
        self.indptr = p.indptr.astype(it)
        self.indices = p.cols.astype(it)
        self.data = np.zeros(p.nnz)
        self.mat = PETSc.Mat().createAIJWithArrays((self.ndof, self.ndof), csr=(self.indptr, self.indices, self.data),
                                                   comm=PETSc.COMM_SELF)
        self.b = self.x = None
        self.bind(np.zeros(self.ndof), np.zeros(self.ndof))
        ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
        ksp.setOptionsPrefix("ncd_batch_")
        ksp.setOperators(self.mat)
        ksp.setType("preonly")
        pc = ksp.getPC()
        pc.setType("lu")
        pc.setFactorOrdering("amd")
        pc.setFactorShift(PETSc.Mat.FactorShiftType.NONZERO)
        ksp.setFromOptions()
        self.ksp, self.pc = ksp, pc
        self.error = PETSc.Error
        self.factor = None

    def bind(self, rhs, sol):
        """Solve from ``rhs`` into ``sol`` (ndof,) from now on: PETSc vectors on these
        arrays (views into the batch's arrays, so that no solve copies)."""
        PETSc = get_petsc()
        for v in (self.b, self.x):
            if v is not None:
                v.destroy()
        self.rhs, self.sol = rhs, sol
        self.b = PETSc.Vec().createWithArray(rhs, comm=PETSc.COMM_SELF)
        self.x = PETSc.Vec().createWithArray(sol, comm=PETSc.COMM_SELF)

    def set_jacobian(self, data):
        """New matrix values (CSR ``data`` of the pattern): the next solve refactors."""
        self.data[:] = data
        self.mat.stateIncrease()
        self.pc.setReusePreconditioner(False)
        self._drop_factor()

    def _drop_factor(self):
        # the handle from getFactorMatrix is given back explicitly (measured: 1000 solvers
        # in a loop that solved through such handles and only dropped them kept 270 kB each)
        if self.factor is not None:
            self.factor.destroy()
            self.factor = None

    def solve(self) -> bool:
        """sol = A⁻¹ rhs with the latest factorization (the bound arrays); False on a
        PETSc error or a failed solve. A solve with new matrix values goes through the KSP
        (which factors); the others are the factor's triangular solves alone (MatSolve:
        the same operation without KSP's and PC's per-call checks)."""
        try:
            if self.factor is not None:
                self.factor.solve(self.b, self.x)
                return True
            self.ksp.solve(self.b, self.x)
        except self.error:
            return False
        self.pc.setReusePreconditioner(True)
        if self.ksp.getConvergedReason() < 0:
            return False
        self.factor = self.pc.getFactorMatrix()
        return True

    def destroy(self):
        # reset first: petsc4py 3.18 keeps the factorization and the matrix's arrays of a
        # KSP whose PC was fetched if it is destroyed without (tests/test_batch.py)
        self._drop_factor()
        self.ksp.reset()
        for o in (self.ksp, self.b, self.x, self.mat):
            o.destroy()
