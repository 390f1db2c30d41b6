"""The specimen of one strip (:class:`~ncdtruss.strips.Layout`), made without the whole.

A 10^7-particle specimen split over MPI processes should not be generated (or read) whole
on every process. :func:`generate_local` makes a process's local particles (its owned rows
and its ghost rows) bit for bit equal to ``generate(nx, ny, ...)``'s slice
``[layout.g0, layout.g1)``, in memory O(layout.n):

* the stream. ``default_rng(seed)`` is a ``PCG64`` of ``SeedSequence(seed)`` (a
  ``SeedSequence`` seed is used as is), and ``Generator.random`` turns one 64-bit draw
  into one float64. So ξ of particle p is draw p, η is draw n + p (n = nx ny), and
  ``PCG64.advance`` jumps straight to a strip's draws.
* the hard-core exclusion (``min_distance``). Serially, while pairs are closer than
  ``min_distance``, the set K of their later ends redraws x (``len(K)`` draws), then y
  (``len(K)`` more), from draw 2n on. Here every process finds the close pairs whose
  later end it owns: the earlier end is at most ``reach`` rows below (checked against the
  ghost rows), so local, and the ghost positions are current, every process applying the
  redraws of the K members it holds. K is the concatenation of the processes' sets in rank
  order (ownership is by increasing id), so a process needs only the sizes of all sets
  (one allgather of an int) and the sets of its two neighbours (for its ghosts): the draws
  of its members are one contiguous window of each block, reached by ``advance``. After
  the first round only pairs with a redrawn end can be close (the others were not and did
  not move), so the search runs on the cells around the redrawn particles only.

:func:`scatter_positions` reads a positions file on rank 0 and sends each process its rows.
"""
from __future__ import annotations

import math
import numbers

import numpy as np

from .errors import InputError
from .specimen import close_pairs, read_positions
from .strips import Layout

ROUNDS = 1000          # the serial redraw limit (specimen.generate)
TAG = 7411             # point-to-point tags of this module


def generate_local(layout: Layout, disorder: float, seed, ax: float = 1.0, ay: float = 1.0,
                   min_distance: float = 0.0, comm=None):
    """The (positions, cell) of ``layout``'s local particles: (layout.n, 2) float and
    (layout.n, 2) int64 (i, j), equal bit for bit to
    ``generate(nx, ny, disorder, seed, ax, ay, min_distance)``'s ``[layout.g0:layout.g1]``.

    seed : an int (or a sequence of ints), a ``numpy.random.SeedSequence`` (e.g.
           ``driver.specimen_seed``) or None (fresh entropy, rank 0's, broadcast); not a
           ``Generator`` (a stream already advanced cannot be split)
    comm : the mpi4py communicator of the layout (rank and size as the layout's), or None
           for a one-process layout. With ``min_distance > 0`` every process must call
           (the redraw rounds are collective).
    """
    _check_args(layout, disorder, ax, ay, min_distance, comm)
    ss = _seed_sequence(seed, comm)
    j, i = np.divmod(np.arange(layout.g0, layout.g1, dtype=np.int64), layout.nx)
    xi = _draws(ss, layout.g0, layout.n)
    eta = _draws(ss, layout.n_global + layout.g0, layout.n)
    x = (i + 0.5 + disorder * (xi - 0.5)) * ax
    y = (j + 0.5 + disorder * (eta - 0.5)) * ay
    pos = np.column_stack([x, y])
    if min_distance > 0 and disorder > 0:
        _exclude(pos, i, j, layout, ss, disorder, ax, ay, min_distance, comm)
    return pos, np.column_stack([i, j]).astype(np.int64)


def _check_args(layout, disorder, ax, ay, min_distance, comm):
    for name, v in (("specimen.disorder", disorder), ("specimen.ax", ax), ("specimen.ay", ay),
                    ("specimen.min_distance", min_distance)):
        if not isinstance(v, numbers.Real) or not math.isfinite(v):
            raise InputError(f"{name} = {v!r}: expected a finite number")
    if not (ax > 0 and ay > 0):
        raise InputError(f"specimen.ax = {ax!r}, specimen.ay = {ay!r}: cell sizes must be positive")
    if min_distance < 0:
        raise InputError(f"specimen.min_distance = {min_distance!r}: must be >= 0")
    if comm is not None and (comm.Get_size(), comm.Get_rank()) != (layout.size, layout.rank):
        raise ValueError(f"the communicator (rank {comm.Get_rank()} of {comm.Get_size()}) is not the "
                         f"layout's (rank {layout.rank} of {layout.size})")
    if min_distance > 0 and disorder > 0:
        if comm is None and layout.size > 1:
            raise ValueError(f"specimen.min_distance = {min_distance}: the redraws of a layout of "
                             f"{layout.size} processes are collective; pass the communicator")
        need = _reach(min_distance, ay, disorder)     # (the same answer on every rank)
        if layout.halo < need and np.any(layout.row_lo[1:-1] > layout.halo):
            raise InputError(f"specimen.min_distance = {min_distance} at disorder {disorder}: particles "
                             f"{need} rows apart can be that close, more than the {layout.halo} ghost "
                             "rows of a strip; lower it or use more ghost rows")


def _reach(distance, a, disorder):
    """The most cells apart (along a side a) two particles closer than ``distance`` can be:
    m cells apart they are at least (m − disorder) a apart (a little margin for rounding)."""
    return int(math.floor((distance / a + abs(disorder)) * (1 + 1e-9) + 1e-9))


def _seed_sequence(seed, comm):
    """The ``SeedSequence`` that ``default_rng(seed)`` builds its ``PCG64`` from."""
    if isinstance(seed, (np.random.Generator, np.random.BitGenerator)):
        raise ValueError(f"specimen.seed: a {type(seed).__name__} cannot be split over strips (its "
                         "stream may already be advanced); pass an int or a numpy.random.SeedSequence")
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if seed is None:
        entropy = np.random.SeedSequence().entropy
        return np.random.SeedSequence(entropy if comm is None else comm.bcast(entropy, root=0))
    try:
        return np.random.SeedSequence(seed)
    except (TypeError, ValueError) as e:
        raise InputError(f"specimen.seed = {seed!r}: expected a non-negative int or a SeedSequence ({e})") from None


def _draws(ss, offset, count):
    """Draws [offset, offset + count) of ``default_rng(ss).random``'s stream."""
    return np.random.Generator(np.random.PCG64(ss).advance(int(offset))).random(int(count))


def _exclude(pos, i, j, layout, ss, disorder, ax, ay, min_distance, comm):
    """The serial redraw loop of ``generate``, in place on the local ``pos``."""
    period = layout.nx * ax
    reach = (_reach(min_distance, ax, disorder), _reach(min_distance, ay, disorder))
    at = 2 * layout.n_global            # the redraws follow ξ and η in the stream
    redrawn = None                      # round 0 searches the whole strip
    for _ in range(ROUNDS):
        mine = _owned_close_ends(pos, layout, period, min_distance, redrawn, reach)
        members, lo, total = _gather(mine, layout, comm)
        if total == 0:
            break
        rx = _draws(ss, at + lo, len(members))
        ry = _draws(ss, at + total + lo, len(members))
        at += 2 * total
        pos[members, 0] = (i[members] + 0.5 + disorder * (rx - 0.5)) * ax
        pos[members, 1] = (j[members] + 0.5 + disorder * (ry - 0.5)) * ay
        redrawn = members
    else:
        raise InputError(f"specimen.min_distance = {min_distance}: no arrangement found with every pair "
                         f"farther apart at disorder {disorder}; lower it")


def _owned_close_ends(pos, layout, period, distance, redrawn, reach):
    """Sorted local indices of the owned particles that are the later end of a pair closer
    than ``distance``; among the cells around ``redrawn`` only (all when None)."""
    if redrawn is None:
        a, b, _d = close_pairs(pos, period, distance)
        ends = np.maximum(a, b)
    else:
        sub = _around(redrawn, layout, reach)
        a, b, _d = close_pairs(pos[sub], period, distance)
        ends = sub[np.maximum(a, b)]
    own = layout.owned
    return np.unique(ends[(ends >= own.start) & (ends < own.stop)])


def _around(members, layout, reach):
    """Sorted local indices of the particles of the cells within ``reach`` = (cells in x,
    rows) of the cells of ``members`` (local indices), periodic in x, local rows only."""
    mx, my = reach
    jj, ii = np.divmod(members + layout.g0, layout.nx)
    rows = jj[:, None, None] + np.arange(-my, my + 1)[None, :, None]
    cols = (ii[:, None, None] + np.arange(-mx, mx + 1)[None, None, :]) % layout.nx
    rows, cols = np.broadcast_arrays(rows, cols)
    keep = (rows >= layout.local_rows[0]) & (rows < layout.local_rows[1])
    return np.unique(rows[keep] * layout.nx + cols[keep] - layout.g0)


def _gather(mine, layout, comm):
    """This round's K as seen here: (the local indices of its members held here, sorted;
    the index in K of the first of them; len(K)). ``mine``: local indices of the owned
    members. K is the processes' owned members in rank order; the ghosts come from the
    neighbours (a strip is at least ``halo`` rows thick)."""
    if comm is None or layout.size == 1:
        return mine, 0, len(mine)
    r, g0, g1 = layout.rank, layout.g0, layout.g1
    gids = mine + g0
    start = np.concatenate([[0], np.cumsum(comm.allgather(len(mine)))])
    nbrs = [q for q in (r - 1, r + 1) if 0 <= q < layout.size]
    reqs = [comm.isend(gids, dest=q, tag=TAG) for q in nbrs]
    theirs = {q: comm.recv(source=q, tag=TAG) for q in nbrs}
    for req in reqs:
        req.wait()
    down = theirs.get(r - 1, np.zeros(0, np.int64))
    up = theirs.get(r + 1, np.zeros(0, np.int64))
    skip = int(np.searchsorted(down, g0))           # the neighbour's members below my ghosts
    lo = int(start[r - 1]) + skip if r > 0 else int(start[r])
    held = np.concatenate([down[skip:], gids, up[:int(np.searchsorted(up, g1))]])
    return held - g0, lo, int(start[-1])


def positions_grid(path: str, ax: float = 1.0, ay: float = 1.0, comm=None):
    """(nx, ny) of a positions file (as :func:`~ncdtruss.specimen.read_positions` infers
    them), read on rank 0 and broadcast, to build the :class:`Layout` before
    :func:`scatter_positions`. Rank 0 reads the whole file (and reads it again there)."""
    def grid():
        s = read_positions(path, None, None, ax, ay, 0.0)
        return int(s.nx), int(s.ny)

    return _on_root(comm, grid, share=True)


def scatter_positions(path: str, layout: Layout, comm, ax: float = 1.0, ay: float = 1.0,
                      min_distance: float = 0.0):
    """The (positions, cell) of ``layout``'s local particles from a positions file
    (``read_positions(path, None, None, ax, ay, min_distance)``, whose errors are raised on
    every rank): rank 0 reads it and sends every process its rows [g0, g1).

    Memory: rank 0 holds the whole file's specimen while it sends (transiently, O(nx ny));
    the other ranks only their rows. ``comm`` None: this one process reads its rows.
    """
    size = 1 if comm is None else comm.Get_size()
    spans = [(layout.nx, layout.ny, layout.g0, layout.g1)] if comm is None else comm.gather(
        (layout.nx, layout.ny, layout.g0, layout.g1), root=0)

    def read():
        s = read_positions(path, None, None, ax, ay, min_distance)
        for q, (nx, ny, _g0, _g1) in enumerate(spans):
            if (nx, ny) != (s.nx, s.ny):
                raise InputError(f"positions file {path!r}: a {s.nx} x {s.ny} grid, but the layout of rank {q} "
                                 f"is {nx} x {ny} (build it from positions_grid)")
        return s

    s = _on_root(comm, read)
    if size == 1:
        return s.positions[layout.g0:layout.g1].copy(), s.cell[layout.g0:layout.g1].astype(np.int64)
    if comm.Get_rank() == 0:
        for q, (_nx, _ny, g0, g1) in enumerate(spans[1:], start=1):
            comm.Send(np.ascontiguousarray(s.positions[g0:g1], float), dest=q, tag=TAG + 1)
            comm.Send(np.ascontiguousarray(s.cell[g0:g1], np.int64), dest=q, tag=TAG + 2)
        return s.positions[layout.g0:layout.g1].copy(), s.cell[layout.g0:layout.g1].astype(np.int64)
    pos, cell = np.empty((layout.n, 2), float), np.empty((layout.n, 2), np.int64)
    comm.Recv(pos, source=0, tag=TAG + 1)
    comm.Recv(cell, source=0, tag=TAG + 2)
    return pos, cell


def _on_root(comm, fn, share=False):
    """``fn()`` on rank 0 (its result broadcast when ``share``); its error raised on every
    rank (rank 0 re-raises the original), so no rank waits on a failed reader."""
    if comm is None:
        return fn()
    result, error = None, None
    if comm.Get_rank() == 0:
        try:
            result = fn()
        except Exception as e:          # noqa: BLE001 (sent to the other ranks, then re-raised)
            error = (isinstance(e, InputError), str(e))
            comm.bcast(error, root=0)
            raise
    error = comm.bcast(error, root=0)
    if error is not None:
        raise (InputError if error[0] else RuntimeError)(error[1] if error[0] else f"rank 0: {error[1]}")
    return comm.bcast(result, root=0) if share else result
