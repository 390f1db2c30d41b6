"""Degrees of freedom: which unknowns are free, fixed, or the period (docs/model.md §6, §12).

Unknowns are current positions. The bottom row has y fixed (u_y = 0, free in x,
σ12 = 0); the bottom-left particle has x fixed too. Under strain control the top row's
y is prescribed. The period L is one extra unknown, the last one, with the equation
∂U/∂L = Σ_b f_b n_x,b s_b = 0 (macro σ11 = 0).

Particles that cannot carry load for the current bond set are taken out of the solve so
that the matrix handed to PETSc is never singular because of them:

* a particle whose free directions are not held by its bonds (fewer than two
  non-collinear bonds, or a bottom particle whose bonds are all vertical) — a rattler,
  removed repeatedly since removing one can loosen its neighbours;
* a cluster with no bond path to the bottom row (floating).

They keep their positions (docs/model.md §12: until an attachment reconnects them). Bonds touching
them are inactive: excluded from the solve and from the detachment test, and their rest
length follows the current length (the zero-energy motion a rattler would make), so a
reconnected rattler does not start with a spurious strain. Each remaining cluster
that touches the bottom gets one particle fixed in x (the bottom-left particle for its
own cluster), since a cluster free to slide along the bottom has a zero-energy
translation.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .element import geometry

_RIGIDITY_TOL = 1e-8


@dataclass
class DofMap:
    """gdof : (n, 2) int64, free-DOF index of each particle coordinate or −1
    ldof    : index of the period unknown or −1 when L is not determined (no bond
              crosses the seam)
    ndof    : number of unknowns
    free_flat : (nfree,) indices into ``x.ravel()`` of the free coordinates
    active  : (n,) bool, particles in the solve
    active_bonds : (b,) bool, bonds in the solve
    """

    gdof: np.ndarray
    ldof: int
    ndof: int
    free_flat: np.ndarray
    active: np.ndarray
    active_bonds: np.ndarray

    @property
    def n_rattlers(self) -> int:
        return int((~self.active).sum())


def components(n, i, j):
    """A component label for each of ``n`` particles of the graph with edges (i, j): the
    smallest particle index of its component (numpy label propagation with pointer
    jumping up to 20,000 particles, scipy's connected_components above)."""
    i, j = np.asarray(i, np.int64), np.asarray(j, np.int64)
    if n > 20000:
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        _, label = connected_components(coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)), directed=False)
        return label
    label = np.arange(n)
    while True:
        m = np.minimum(label[i], label[j])
        new = label.copy()
        np.minimum.at(new, i, m)
        np.minimum.at(new, j, m)
        new = new[new]
        if np.array_equal(new, label):
            return label
        label = new


def rigid(n, i, j, kxx, kxy, kyy, fix_y):
    """Which of ``n`` particles its bonds (i, j) hold in its free directions: the 2 × 2
    material stiffness Σ (c0/d0) n nᵀ of its bonds (components kxx, kxy, kyy per bond) is
    regular (only its xx part for a particle fixed in y). Returns (ok, trace of it)."""
    return _rigidity(_stiffness_sums(np.concatenate([i, j]), n, kxx, kxy, kyy), fix_y)


def rigid_at(particles, i, j, kxx, kxy, kyy, fix_y):
    """:func:`rigid`'s answer for the sorted ``particles`` only (each one's sums over the
    bonds in the same order, so the same numbers), from bonds that may touch others."""
    ends = np.concatenate([i, j])
    m = len(particles)
    at = np.minimum(np.searchsorted(particles, ends), max(m - 1, 0))
    slot = np.where(particles[at] == ends, at, m) if m else np.zeros(len(ends), np.int64)
    return _rigidity(_stiffness_sums(slot, m + 1, kxx, kxy, kyy)[:m], fix_y[particles])[0]


def _stiffness_sums(slot, n, kxx, kxy, kyy):
    """(n, 3): the sums of (kxx, kxy, kyy) of each bond's two ends (``slot`` = the bins of
    the i ends, then the j ends), in one bincount (component c in bins c n + slot: each
    bin gets its own component's terms in their order)."""
    bins = np.concatenate([slot, slot + n, slot + 2 * n])
    sums = np.bincount(bins, weights=np.concatenate([kxx, kxx, kxy, kxy, kyy, kyy]), minlength=3 * n)
    return sums.reshape(3, n).T


def _rigidity(m, fix_y):
    scale = m[:, 0] + m[:, 2]
    det = m[:, 0] * m[:, 2] - m[:, 1] ** 2
    ok = (scale > 0) & np.where(~fix_y, det > _RIGIDITY_TOL * scale ** 2, m[:, 0] > _RIGIDITY_TOL * scale)
    return ok, scale


def build_dofmap(specimen, x, period, bonds, c0=1.0, control="stress"):
    """DOF map for bond set ``bonds`` at positions ``x`` (n, 2) and period ``period``."""
    n = specimen.n
    bottom = np.zeros(n, bool)
    bottom[specimen.bottom] = True
    top = np.zeros(n, bool)
    top[specimen.top] = True
    fix_y = bottom.copy()
    if control == "strain":
        fix_y |= top

    active = np.ones(n, bool)
    if len(bonds):
        _, d, nv = geometry(x, period, bonds.i, bonds.j, bonds.shift)
        w = c0 / bonds.d0
        # per-bond contribution to the particle's 2x2 material stiffness
        kxx, kxy, kyy = w * nv[:, 0] ** 2, w * nv[:, 0] * nv[:, 1], w * nv[:, 1] ** 2
    while True:
        ab = active[bonds.i] & active[bonds.j] if len(bonds) else np.zeros(0, bool)
        if not ab.any():
            active[:] = False
            break
        ok, scale = rigid(n, bonds.i[ab], bonds.j[ab], kxx[ab], kxy[ab], kyy[ab], fix_y)
        if control == "stress":
            # a loaded particle is never a rattler: under its share of the load it moves
            # until bonds attach (or the flow runs away), which the solver must follow
            ok |= top & (scale > 0)
        # floating clusters: no path to the bottom row
        label = components(n, bonds.i[ab], bonds.j[ab])
        grounded = np.zeros(n, bool)
        grounded[label[bottom & active & ok]] = True
        ok &= grounded[label]
        new_active = active & ok
        if (new_active == active).all():
            break
        active = new_active

    ab = active[bonds.i] & active[bonds.j] if len(bonds) else np.zeros(0, bool)
    fix_x = np.zeros(n, bool)
    if active.any():
        label = components(n, bonds.i[ab], bonds.j[ab])
        cand = specimen.bottom[active[specimen.bottom]]  # bottom row in x-cell order
        _, first = np.unique(label[cand], return_index=True)
        fix_x[cand[first]] = True

    free = np.zeros((n, 2), bool)
    free[:, 0] = active & ~fix_x
    free[:, 1] = active & ~fix_y
    free_flat = np.flatnonzero(free.ravel())
    gdof = np.full(2 * n, -1, np.int64)
    gdof[free_flat] = np.arange(len(free_flat))
    gdof = gdof.reshape(n, 2)
    crosses = ab & (bonds.shift != 0) if len(bonds) else np.zeros(0, bool)
    ldof = len(free_flat) if crosses.any() else -1
    ndof = len(free_flat) + (1 if ldof >= 0 else 0)
    return DofMap(gdof, ldof, ndof, free_flat, active, ab)
