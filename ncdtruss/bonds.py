"""Bonds and the periodic neighbour search (paper section 2.2, eq 2–3, 13).

A bond is (I, J, s): it joins particle I to the image of particle J shifted by ``s L``
in x, s ∈ {−1, 0, 1}, with rest length d0. Bonds are kept as arrays with I < J. The
bond vector is ``r = x_J + s L e1 − x_I``.

The search is a cell list in numpy (cells of at least R, periodic in x: each pair within R
is in the same or a neighbouring cell) up to ``CELL_LIST_MAX`` particles, and a k-d tree
with a periodic box in x above (``scipy.spatial.cKDTree`` with ``boxsize``, y padded so
that it never wraps): O(n) or O(n log n), never all pairs; both give the same pairs in
the same order. Because R < L/2 (checked), each pair has at most one image within R.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InputError

# the cell list up to this many particles (no scipy import, faster at paper size)
CELL_LIST_MAX = 20000


def interaction_radius(connectivity: float, ax: float, ay: float) -> float:
    """R = C sqrt(ax² + ay²) (eq 2, "proportional to the diagonal of the cell")."""
    return float(connectivity) * float(np.hypot(ax, ay))


def check_radius(radius: float, period: float) -> None:
    if not radius < period / 2:
        raise InputError(
            f"interaction radius R = {radius:.6g} must be below half the period L/2 = {period / 2:.6g} "
            "(a pair would see two images of each other); use more cells in x (specimen.nx) or a "
            "smaller specimen.connectivity"
        )


@dataclass
class Bonds:
    """A bond set as arrays of length b.

    i, j  : int64, particle indices with i < j
    shift : int64, periodic image of j (−1, 0, 1)
    d0    : float, rest length
    born  : int64, index of the state after which the bond was created (0 = initial)
    """

    i: np.ndarray
    j: np.ndarray
    shift: np.ndarray
    d0: np.ndarray
    born: np.ndarray = field(default=None)

    def __post_init__(self):
        self.i = np.asarray(self.i, dtype=np.int64)
        self.j = np.asarray(self.j, dtype=np.int64)
        self.shift = np.asarray(self.shift, dtype=np.int64)
        self.d0 = np.asarray(self.d0, dtype=float)
        if self.born is None:
            self.born = np.zeros(len(self.i), dtype=np.int64)
        else:
            self.born = np.asarray(self.born, dtype=np.int64)

    def __len__(self):
        return len(self.i)

    def keys(self, n: int) -> np.ndarray:
        return pair_keys(self.i, self.j, self.shift, n)

    def take(self, mask_or_index) -> "Bonds":
        return Bonds(self.i[mask_or_index], self.j[mask_or_index], self.shift[mask_or_index],
                     self.d0[mask_or_index], self.born[mask_or_index])

    def concat(self, other: "Bonds") -> "Bonds":
        return Bonds(np.concatenate([self.i, other.i]), np.concatenate([self.j, other.j]),
                     np.concatenate([self.shift, other.shift]), np.concatenate([self.d0, other.d0]),
                     np.concatenate([self.born, other.born]))

    def copy(self) -> "Bonds":
        return self.take(slice(None))


def pair_keys(i, j, shift, n: int) -> np.ndarray:
    """A unique int64 per (i < j, shift) pair, for set operations."""
    return (np.asarray(i, np.int64) * n + np.asarray(j, np.int64)) * 3 + (np.asarray(shift, np.int64) + 1)


def decode_keys(keys, n):
    """(i, j, shift) of int64 pair keys (:func:`pair_keys`)."""
    s = keys % 3 - 1
    ij = keys // 3
    return ij // n, ij % n, s


def bond_vectors(x: np.ndarray, period: float, i, j, shift) -> np.ndarray:
    """r = x_J + s L e1 − x_I, shape (b, 2)."""
    r = x[j] - x[i]
    r[:, 0] += shift * period
    return r


# bond_lengths works through this many pairs at a time
LENGTH_CHUNK = 1 << 16


def bond_lengths(x: np.ndarray, period: float, i, j, shift) -> np.ndarray:
    """|r| of :func:`bond_vectors`, the same numbers, by chunks of :data:`LENGTH_CHUNK`
    pairs: the vectors and gathers are never made for all pairs at once (at 300^2 the
    attach–detach update's peak is ~350 B per particle lower)."""
    d = np.empty(len(i))
    for a in range(0, len(i), LENGTH_CHUNK):
        b = min(a + LENGTH_CHUNK, len(i))
        r = bond_vectors(x, period, i[a:b], j[a:b], shift[a:b])
        np.hypot(r[:, 0], r[:, 1], out=d[a:b])
    return d


def pairs_within(x: np.ndarray, period: float, radius: float):
    """All pairs (i < j, shift) whose nearest image is within ``radius``.

    Returns (i, j, shift, d) arrays, sorted by (i, j, shift). x may hold unwrapped
    coordinates.
    """
    n = len(x)
    e = np.zeros(0, np.int64)
    if n < 2:
        return e, e, e, np.zeros(0)
    a, b = (_cell_list if n <= CELL_LIST_MAX else _tree)(x, period, radius)
    if len(a) == 0:
        return e, e, e, np.zeros(0)
    i, j = np.minimum(a, b).astype(np.int64, copy=False), np.maximum(a, b).astype(np.int64, copy=False)
    del a, b
    shift = np.empty(len(i), np.int64)
    for c0 in range(0, len(i), LENGTH_CHUNK):      # (by chunks: no gathers of every candidate at once)
        c1 = min(c0 + LENGTH_CHUNK, len(i))
        shift[c0:c1] = -np.rint((x[j[c0:c1], 0] - x[i[c0:c1], 0]) / period)
    d = bond_lengths(x, period, i, j, shift)
    keep = d <= radius
    i, j, shift, d = i[keep], j[keep], shift[keep], d[keep]
    if len(i) == 0:
        return e, e, e, np.zeros(0)
    key = pair_keys(i, j, shift, n)
    order = np.argsort(key, kind="stable")
    key = key[order]
    first = np.r_[True, key[1:] != key[:-1]]   # (a pair seen twice: a narrow strip)
    del key
    order = order[first]
    i = i[order]            # (one gathered at a time, each old array freed as it goes)
    j = j[order]
    shift = shift[order]
    return i, j, shift, d[order]


def _tree(x, period, radius):
    from scipy.spatial import cKDTree

    xw = np.mod(x[:, 0], period)
    xw[xw >= period] -= period
    y = x[:, 1] - x[:, 1].min()
    ybox = float(y.max()) + 2.0 * radius + 1.0
    tree = cKDTree(np.column_stack([xw, y]), boxsize=[period, ybox])
    pairs = tree.query_pairs(radius * (1 + 1e-12), output_type="ndarray")
    return pairs[:, 0], pairs[:, 1]


def _cell_list(x, period, radius):
    """Candidate pairs (a, b) of particles in the same or neighbouring cells: cells of at
    least ``radius`` in both directions, periodic in x; half the neighbours, so each pair
    once (twice only when there are fewer than three cells across the period)."""
    n = len(x)
    height = float(x[:, 1].max() - x[:, 1].min())
    h = max(radius, np.sqrt(period * max(height, radius) / n))   # cells >= R, not many more than particles
    ncx = max(int(period // h), 1)
    xw = np.mod(x[:, 0], period)
    cx = np.minimum((xw * (ncx / period)).astype(np.int64), ncx - 1)
    cy = ((x[:, 1] - x[:, 1].min()) / h).astype(np.int64)
    ncy = int(cy.max()) + 1
    cell = cy * ncx + cx
    order = np.argsort(cell, kind="stable")
    sc = cell[order]
    first = np.searchsorted(sc, np.arange(ncx * ncy + 1))
    out_a, out_b = [], []
    for ox, oy in ((0, 0), (1, 0), (-1, 1), (0, 1), (1, 1)):
        ny_ = cy + oy
        nb = np.where(ny_ < ncy, ny_ * ncx + (cx + ox) % ncx, ncx * ncy)   # (the last, empty bin)
        lo, cnt = first[nb], first[np.minimum(nb + 1, ncx * ncy)] - first[nb]
        cnt[nb == ncx * ncy] = 0
        a = np.repeat(np.arange(n), cnt)
        off = np.arange(len(a)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        b = order[np.repeat(lo, cnt) + off]
        keep = a < b if (ox, oy) == (0, 0) else a != b
        out_a.append(a[keep])
        out_b.append(b[keep])
    return np.concatenate(out_a), np.concatenate(out_b)


class VerletList:
    """Pairs within ``radius`` without a tree search per call: a candidate list of the
    pairs within radius + skin at the positions of the last build, rebuilt only when
    the particles have moved enough that a pair outside the list could have come within
    ``radius`` (twice the largest displacement plus the change of the period exceeds the
    skin, i.e. a particle moved more than half the skin).

    :meth:`pairs_within` returns exactly what :func:`pairs_within` returns (same pairs,
    same order), at O(list) cost between rebuilds.
    """

    def __init__(self, radius: float, skin: float = 0.2):
        self.radius = float(radius)
        self.skin_fraction = float(skin)
        self.x_ref = None
        self.builds = 0
        self.calls = 0

    def _build(self, x, period):
        # the skin must keep each listed pair's image unique (R + skin < L/2)
        self.skin = min(self.skin_fraction * self.radius, 0.5 * (period / 2 - self.radius))
        i, j, s, _ = pairs_within(x, period, self.radius + self.skin)
        # kept as int32 / int8 (9 instead of 24 B per listed pair; the pairs within the
        # radius go out as int64, as pairs_within gives them)
        it = np.int32 if len(x) < 2 ** 31 else np.int64
        self.i, self.j, self.s = i.astype(it), j.astype(it), s.astype(np.int8)
        self.x_ref = np.array(x, dtype=float)
        self.period_ref = float(period)
        self.builds += 1

    def stale(self, x, period) -> bool:
        if self.x_ref is None or self.x_ref.shape != np.shape(x):
            return True
        dx = x - self.x_ref
        moved = float(np.sqrt((dx * dx).sum(axis=1).max())) if len(dx) else 0.0
        return 2.0 * moved + abs(period - self.period_ref) >= self.skin

    def pairs_within(self, x, period):
        """(i, j, shift, d) of every pair within the radius, as :func:`pairs_within`."""
        self.calls += 1
        if self.stale(x, period):
            self._build(x, period)
        d = bond_lengths(x, period, self.i, self.j, self.s)
        keep = d <= self.radius
        return (self.i[keep].astype(np.int64), self.j[keep].astype(np.int64), self.s[keep].astype(np.int64),
                d[keep])


def initial_bonds(x: np.ndarray, period: float, radius: float) -> Bonds:
    """Every pair with d ≤ R, stress free (d0 = d) (eq 10, 13)."""
    check_radius(radius, period)
    i, j, s, d = pairs_within(x, period, radius)
    return Bonds(i, j, s, d.copy())


def initial_bonds_and_near(x: np.ndarray, period: float, radius: float, factor: float, search=None):
    """:func:`initial_bonds` (the same bonds, in the same order) and the sorted pair keys of
    every pair within ``factor`` R (≥ 1), from one search (``search``: a function like
    :func:`pairs_within`, e.g. a strip's, which keeps the pairs with an owned end)."""
    check_radius(radius, period)
    i, j, s, d = (search or pairs_within)(x, period, radius * factor)
    keep = d <= radius
    return Bonds(i[keep], j[keep], s[keep], d[keep].copy()), pair_keys(i, j, s, len(x))
