"""The specimen: one particle per cell of an ``nx × ny`` grid (paper section 2.1).

Particle in cell (i, j) sits at

    x = (i + 1/2 + λ(ξ − 1/2)) ax,   y = (j + 1/2 + λ(η − 1/2)) ay,   ξ, η ~ U(0, 1),

so λ = 0 is the ordered lattice and λ = 1 puts each particle anywhere in its cell.
Particles are numbered row by row, ``p = j * nx + i``. Row j = 0 is the bottom edge
(u_y = 0), row j = ny − 1 the top edge (loaded); both are chosen at t = 0 (docs/model.md §2).
The specimen is periodic in x with initial period ``L0 = nx * ax``.
"""
from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from functools import cached_property
from typing import Optional

import numpy as np

from .config import is_number
from .errors import InputError


@dataclass(frozen=True)
class Specimen:
    """Initial configuration: one particle per cell of a grid (generated or read from a
    positions file), or a network of one's own (read from a mesh file, :func:`from_network`).

    positions : (n, 2) float, reference positions (length units of ax, ay)
    cell      : (n, 2) int, the (i, j) cell of each particle (None for a network)
    nx, ny    : cells in x (periodic) and y (None for a network)
    ax, ay    : cell size (they set the interaction radius R = C sqrt(ax² + ay²))
    period    : the initial period L0 (default nx ax)
    bottom_ids, top_ids : the fixed and loaded rows, sorted by x (default: the grid's
                first and last rows)
    bonds     : the initial bonds of a network (default: every pair within R)
    """

    positions: np.ndarray
    cell: Optional[np.ndarray]
    nx: Optional[int]
    ny: Optional[int]
    ax: float
    ay: float
    period: Optional[float] = None
    bottom_ids: Optional[np.ndarray] = None
    top_ids: Optional[np.ndarray] = None
    bonds: object = None

    @property
    def n(self) -> int:
        return len(self.positions)

    @property
    def period0(self) -> float:
        """Initial period L0 (nx * ax for a grid)."""
        return self.period if self.period is not None else self.nx * self.ax

    @cached_property
    def bottom(self) -> np.ndarray:
        """Indices of the bottom-row particles (u_y = 0), in increasing x-cell order."""
        if self.bottom_ids is not None:
            return self.bottom_ids
        idx = np.flatnonzero(self.cell[:, 1] == 0)
        return idx[np.argsort(self.cell[idx, 0], kind="stable")]

    @cached_property
    def top(self) -> np.ndarray:
        """Indices of the top-row particles (loaded)."""
        if self.top_ids is not None:
            return self.top_ids
        idx = np.flatnonzero(self.cell[:, 1] == self.ny - 1)
        return idx[np.argsort(self.cell[idx, 0], kind="stable")]

    @property
    def bottom_left(self) -> int:
        """The particle with u_x = 0 as well (cell (0, 0))."""
        return int(self.bottom[0])


def from_network(network, ax: float = 1.0, ay: float = 1.0, min_distance: float = 0.0) -> Specimen:
    """The specimen of a :class:`~ncdtruss.io.mesh.Network` (positions, bonds with their
    rest lengths, boundary rows, period); ``ax``, ``ay`` set the interaction radius of
    the attachments."""
    where = network.path or "network"
    if min_distance > 0:
        a, b, d = close_pairs(network.positions, network.period, min_distance)
        if len(a):
            raise InputError(f"network {where!r}: points {a[0]} and {b[0]} are {d[0]:.3g} apart, closer than "
                             f"specimen.min_distance = {min_distance:.3g} ({len(a)} such pair(s)); move them apart "
                             "or set specimen.min_distance = 0")
    return Specimen(np.asarray(network.positions, float), None, None, None, float(ax), float(ay),
                    period=float(network.period), bottom_ids=np.asarray(network.bottom, np.int64),
                    top_ids=np.asarray(network.top, np.int64), bonds=network.bonds())


def generate(nx: int, ny: int, disorder: float, seed=0, ax: float = 1.0, ay: float = 1.0,
             min_distance: float = 0.0) -> Specimen:
    """Generate a specimen (docs/model.md §2).

    ``seed`` is an int, a ``numpy.random.SeedSequence`` or a ``Generator``; the draws
    are ξ for all cells, then η, in particle order.

    ``min_distance`` (a length) is a hard-core exclusion: while two particles are closer
    than it, the later one of each such pair draws a new (ξ, η) from the same stream.
    A specimen with no such pair is exactly the unconditioned draw. Near-coincident
    particles make a bond with tiny d0, whose stiffness c0/d0 swamps the rest of the
    network (docs/stability.md).
    """
    if isinstance(seed, np.random.Generator):
        rng = seed
    else:
        rng = np.random.default_rng(seed)
    j, i = np.divmod(np.arange(nx * ny), nx)
    xi = rng.random(nx * ny)
    eta = rng.random(nx * ny)
    x = (i + 0.5 + disorder * (xi - 0.5)) * ax
    y = (j + 0.5 + disorder * (eta - 0.5)) * ay
    pos = np.column_stack([x, y])
    if min_distance > 0 and disorder > 0:
        for _ in range(1000):
            a, b, _d = close_pairs(pos, nx * ax, min_distance)
            if len(a) == 0:
                break
            k = np.unique(np.maximum(a, b))
            pos[k, 0] = (i[k] + 0.5 + disorder * (rng.random(len(k)) - 0.5)) * ax
            pos[k, 1] = (j[k] + 0.5 + disorder * (rng.random(len(k)) - 0.5)) * ay
        else:
            raise InputError(f"specimen.min_distance = {min_distance}: no arrangement found with every pair "
                             f"farther apart at disorder {disorder}; lower it")
    return Specimen(pos, np.column_stack([i, j]).astype(np.int64), nx, ny, ax, ay)


def close_pairs(positions, period, distance):
    """Pairs (a, b, d) of particles closer than ``distance`` (periodic in x)."""
    from .bonds import pairs_within

    a, b, _s, d = pairs_within(positions, period, distance)
    keep = d < distance
    return a[keep], b[keep], d[keep]


def read_positions(path: str, nx: int | None = None, ny: int | None = None, ax: float = 1.0, ay: float = 1.0,
                   min_distance: float = 0.0) -> Specimen:
    """Read particle positions from CSV (columns ``x,y``, header optional) or NPZ
    (array ``positions`` of shape (n, 2), or arrays ``x`` and ``y``).

    The cells are inferred from the positions (``floor(x/ax)``, ``floor(y/ay)``);
    ``nx`` and ``ny`` default to the extent of the occupied cells. Every cell must
    hold exactly one particle.
    """
    if not os.path.exists(path):
        raise InputError(f"positions file {path!r}: no such file")
    ext = os.path.splitext(path)[1].lower()
    if ext == ".npz":
        with np.load(path) as data:
            if "positions" in data:
                pos = np.asarray(data["positions"], dtype=float)
            elif "x" in data and "y" in data:
                pos = np.column_stack([np.asarray(data["x"], float), np.asarray(data["y"], float)])
            else:
                raise InputError(
                    f"positions file {path!r}: expected an array 'positions' of shape (n, 2) "
                    f"or arrays 'x' and 'y'; found {sorted(data.files)}"
                )
        if pos.ndim != 2 or pos.shape[1] != 2:
            raise InputError(f"positions file {path!r}: 'positions' must have shape (n, 2), got {pos.shape}")
        lines = None
    elif ext in (".csv", ".txt", ""):
        pos, lines = _read_csv(path)
    else:
        raise InputError(f"positions file {path!r}: unknown format {ext!r}; use .csv or .npz")
    ci, cj, nx, ny, order = _cells(path, pos, lines, nx, ny, ax, ay)
    if min_distance > 0:
        a, b, d = close_pairs(pos, nx * ax, min_distance)
        if len(a):
            wa = f"line {lines[a[0]]}" if lines is not None else f"row {a[0]}"
            wb = f"line {lines[b[0]]}" if lines is not None else f"row {b[0]}"
            raise InputError(
                f"positions file {path!r}: the particles of {wa} and {wb} are {d[0]:.3g} apart, closer than "
                f"specimen.min_distance = {min_distance:.3g} ({len(a)} such pair(s)); a bond that short "
                "is c0/d0 stiff and ruins the conditioning (docs/stability.md). Move them apart, or set "
                "specimen.min_distance = 0 to run anyway")
    # number particles row by row like generate()
    pos = pos[order]
    cell = np.column_stack([ci[order], cj[order]])
    return Specimen(pos, cell, nx, ny, float(ax), float(ay))


def _cells(path, pos, lines, nx, ny, ax, ay):
    """The cell (ci, cj) of every particle, the grid (nx, ny) and the row-by-row order
    of the particles; an error naming the line (or row) when the positions do not put
    exactly one particle in every cell of the grid."""
    def where(k):
        return f"line {lines[k]}" if lines is not None else f"row {k}"

    if len(pos) == 0:
        raise InputError(f"positions file {path!r}: no particles")
    bad = ~np.isfinite(pos).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputError(f"positions file {path!r}, {where(k)}: position is not a finite number")
    ci = np.floor(pos[:, 0] / ax).astype(np.int64)
    cj = np.floor(pos[:, 1] / ay).astype(np.int64)
    if ci.min() < 0 or cj.min() < 0:
        k = int(np.flatnonzero((ci < 0) | (cj < 0))[0])
        raise InputError(f"positions file {path!r}, {where(k)}: negative coordinates; cells start at (0, 0)")
    nx = int(ci.max()) + 1 if nx is None else int(nx)
    ny = int(cj.max()) + 1 if ny is None else int(ny)
    outside = (ci >= nx) | (cj >= ny)
    if outside.any():
        k = int(np.flatnonzero(outside)[0])
        raise InputError(f"positions file {path!r}, {where(k)}: particle outside the {nx} x {ny} grid of cells")
    flat = cj * nx + ci
    order = np.argsort(flat, kind="stable")
    dup = np.flatnonzero(np.diff(flat[order]) == 0)
    if dup.size:
        a, b = order[dup[0]], order[dup[0] + 1]
        raise InputError(
            f"positions file {path!r}: {where(a)} and {where(b)} are both in cell ({ci[a]}, {cj[a]}); "
            "the model needs exactly one particle per cell"
        )
    if len(pos) != nx * ny:
        missing = np.setdiff1d(np.arange(nx * ny), flat)[0]
        raise InputError(
            f"positions file {path!r}: {len(pos)} particles for {nx} x {ny} = {nx * ny} cells; "
            f"cell ({missing % nx}, {missing // nx}) is empty"
        )
    return ci, cj, nx, ny, order


def _read_csv(path):
    rows, lines = [], []
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = None
        for lineno, rec in enumerate(reader, start=1):
            if not rec or rec[0].lstrip().startswith("#"):
                continue
            rec = [r.strip() for r in rec]
            if header is None and not is_number(rec[0]):
                header = [h.lower() for h in rec]
                if "x" not in header or "y" not in header:
                    raise InputError(
                        f"positions file {path!r}, line {lineno}: header {rec} needs columns 'x' and 'y'"
                    )
                continue
            if header is not None:
                ix, iy = header.index("x"), header.index("y")
            else:
                ix, iy = 0, 1
            if len(rec) <= max(ix, iy):
                raise InputError(
                    f"positions file {path!r}, line {lineno}: expected columns x and y, got {len(rec)} value(s)"
                )
            try:
                rows.append((float(rec[ix]), float(rec[iy])))
            except ValueError:
                raise InputError(f"positions file {path!r}, line {lineno}: {rec!r} is not a pair of numbers") from None
            lines.append(lineno)
    return np.array(rows, dtype=float).reshape(-1, 2), lines


def write_positions(path: str, specimen: Specimen) -> None:
    """Write positions as CSV with a header (readable by :func:`read_positions`)."""
    np.savetxt(path, specimen.positions, delimiter=",", header="x,y", comments="", fmt="%.17g")
