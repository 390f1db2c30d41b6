"""The DOF map of one strip of a specimen distributed by rows (:mod:`ncdtruss.strips`).

What: :func:`build_local_dofmap` is :func:`ncdtruss.dofs.build_dofmap` for a process
that holds only its strip (owned rows plus ghost rows) and the bonds with at least one
owned end. It returns the serial map restricted to the local particles, exactly: the
same active particles and bonds, the same global DOF numbers (ghosts' numbers are their
owners'), the same period unknown, plus the range of DOF numbers the process owns.

Why: the distributed solve must number its unknowns as the serial one does, and take
out the same rattlers and floating clusters, without any process holding an array of
the whole specimen (only O(local) arrays; messages of O(boundary) or O(P) size).

Algorithm, the serial one round by round (synchronous rounds, so the same fixpoint):

1. each round, from the bonds with both ends active: the rigidity of every owned
   particle with :func:`ncdtruss.dofs.rigid` over the local bonds. An owned particle's
   bonds are all local and in the global order, so its stiffness sums are those of
   the serial run bit for bit (ghosts' sums are partial and never used). Under stress
   control a loaded (top) particle with any bond is ok, as serially;
2. floating clusters: connected components of the graph of active bonds, labelled by
   the smallest global particle id of the component (:func:`global_labels`: the local
   components once, then repeatedly the minimum label over each local component and a
   ghost exchange, until no process changes a label). A component is grounded when it
   holds an active, ok bottom particle: the owners of bottom particles allgather the
   labels of their grounded components (at most one per bottom particle);
3. a particle stays active when ok and grounded; ghosts take their owners' flags; the
   rounds end when no process changes (an allreduce). No active bond anywhere: nothing
   is active;
4. one particle fixed in x per remaining component touching the bottom: its first
   active bottom particle in global id order, which is the bottom row's x-cell order
   of a grid specimen (the candidates' (label, id) pairs are allgathered);
5. the owned free coordinates are numbered in flat (particle, coordinate) order from
   an exclusive scan of the processes' counts (processes own consecutive id ranges, so
   this is the serial numbering); ghosts' numbers by a ghost exchange; the period L is
   numbered last (on the last process) when an active bond crosses the seam anywhere.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dofs import DofMap, components, rigid
from .element import geometry
from .errors import InputError


@dataclass
class LocalDofMap(DofMap):
    """The serial :class:`~ncdtruss.dofs.DofMap` seen from one strip: the same fields on the
    local particles, with

    gdof : (n_local, 2) int64, global free-DOF number of each local coordinate or −1
    ldof : global number of the period unknown or −1 (the same on every process)
    ndof : number of unknowns of the whole problem
    free_flat : local flat indices (into ``x.ravel()``) of the owned free coordinates,
                in DOF order (their numbers are lo, lo + 1, ...)
    lo, hi : the global DOF numbers [lo, hi) this process owns (L on the last process)
    rattlers : number of inactive particles of the whole specimen (``n_rattlers``)
    """

    lo: int = 0
    hi: int = 0
    rattlers: int = 0

    @property
    def n_rattlers(self) -> int:
        return int(self.rattlers)


class _Collectives:
    """The few reductions the map needs, on an mpi4py communicator or on one process."""

    def __init__(self, comm):
        self.comm = comm if comm is not None and comm.Get_size() > 1 else None

    def any(self, flag) -> bool:
        return bool(flag) if self.comm is None else self.comm.allreduce(int(bool(flag))) > 0

    def sum(self, value) -> int:
        return int(value) if self.comm is None else int(self.comm.allreduce(int(value)))

    def exscan(self, value) -> int:
        if self.comm is None:
            return 0
        out = self.comm.exscan(int(value))
        return 0 if out is None else int(out)

    def gather_all(self, a: np.ndarray) -> np.ndarray:
        """Every process's ``a`` (first axis), concatenated in rank order."""
        return a if self.comm is None else np.concatenate(self.comm.allgather(a))


def build_local_dofmap(layout, halo, mpi_comm, x, period, bonds, is_bottom, is_top, c0=1.0, control="stress",
                       bottom_order=None):
    """The DOF map of this process's strip (module docstring).

    layout : :class:`ncdtruss.strips.Layout` of this process; halo : its
    :class:`ncdtruss.strips.Halo`; mpi_comm : the communicator (None: one process)
    x : (layout.n, 2) local positions, ghosts current; bonds : the local
    :class:`ncdtruss.bonds.Bonds` (local indices, every bond with an owned end, in the
    global order); is_bottom, is_top : (layout.n,) masks of the grid's bottom and top
    rows among the local particles; bottom_order : the local particles' places in the
    serial bottom row (the particle fixed in x is the first of its component's there; None:
    the global id order, a grid's x-cell order).
    """
    x, is_bottom, is_top = _check_inputs(layout, halo, mpi_comm, x, bonds, is_bottom, is_top, control)
    coll = _Collectives(mpi_comm)
    fix_y = is_bottom | is_top if control == "strain" else is_bottom.copy()
    k = _bond_stiffness(x, period, bonds, c0)
    active, ab, label = _remove_rattlers(layout, halo, coll, bonds, k, fix_y, is_bottom, is_top, control)
    fix_x = _fix_x(layout, coll, label, active, is_bottom, bottom_order)
    return _number(layout, halo, coll, bonds, active, ab, fix_x, fix_y)


def _check_inputs(layout, halo, comm, x, bonds, is_bottom, is_top, control):
    size = 1 if comm is None else comm.Get_size()
    rank = 0 if comm is None else comm.Get_rank()
    if (layout.size, layout.rank) != (size, rank):
        raise InputError(f"build_local_dofmap: the layout is rank {layout.rank} of {layout.size} processes but "
                         f"the communicator is rank {rank} of {size}; build the Layout from the communicator")
    if halo.layout.n != layout.n or halo.layout.g0 != layout.g0:
        raise InputError("build_local_dofmap: the Halo was built for another layout")
    if control not in ("stress", "strain"):
        raise InputError(f"build_local_dofmap: control must be 'stress' or 'strain', not {control!r}")
    x = np.asarray(x, float)
    is_bottom, is_top = np.asarray(is_bottom, bool), np.asarray(is_top, bool)
    if x.shape != (layout.n, 2) or is_bottom.shape != (layout.n,) or is_top.shape != (layout.n,):
        raise InputError(f"build_local_dofmap: x must be ({layout.n}, 2) and the row masks ({layout.n},) on "
                         f"rank {rank} (its local particles), not {x.shape}, {is_bottom.shape}, {is_top.shape}")
    if len(bonds) and (min(bonds.i.min(), bonds.j.min()) < 0 or max(bonds.i.max(), bonds.j.max()) >= layout.n):
        raise InputError(f"build_local_dofmap: bond ends outside the {layout.n} local particles on rank {rank}; "
                         "pass the local bonds with local indices (global id − layout.g0)")
    return x, is_bottom, is_top


def _bond_stiffness(x, period, bonds, c0):
    """Per bond, the components (kxx, kxy, kyy) of (c0/d0) n nᵀ, as build_dofmap has them."""
    if not len(bonds):
        return np.zeros(0), np.zeros(0), np.zeros(0)
    _, _, nv = geometry(x, period, bonds.i, bonds.j, bonds.shift)
    w = c0 / bonds.d0
    return w * nv[:, 0] ** 2, w * nv[:, 0] * nv[:, 1], w * nv[:, 1] ** 2


def _remove_rattlers(layout, halo, coll, bonds, k, fix_y, is_bottom, is_top, control):
    """build_dofmap's rounds: (active, active bonds, component labels of the last round
    or None when no bond is active anywhere)."""
    n, owned = layout.n, layout.owned_mask()
    kxx, kxy, kyy = k
    active = np.ones(n, bool)
    while True:
        ab = active[bonds.i] & active[bonds.j]
        if not coll.any(ab.any()):
            return np.zeros(n, bool), np.zeros(len(bonds), bool), None
        i, j = bonds.i[ab], bonds.j[ab]
        ok, scale = rigid(n, i, j, kxx[ab], kxy[ab], kyy[ab], fix_y)  # right for the owned particles
        if control == "stress":
            ok |= is_top & (scale > 0)
        label = global_labels(layout, halo, coll, i, j)
        ok &= grounded(coll, label, owned & is_bottom & active & ok)
        new_active = halo.exchange((active & ok).astype(np.uint8)).astype(bool)
        if not coll.any((new_active != active).any()):
            return active, ab, label
        active = new_active


def global_labels(layout, halo, comm, i, j) -> np.ndarray:
    """For every local particle, the smallest global id of its connected component in
    the graph of all processes' edges (i, j) (local indices): the serial
    :func:`ncdtruss.dofs.components` labels. Each process holds every edge of its owned
    particles, so alternating the minimum over the local components with a ghost
    exchange reaches them; the loop ends when no process changes a label.
    ``comm``: the communicator (or None)."""
    coll = comm if isinstance(comm, _Collectives) else _Collectives(comm)
    n = layout.n
    comp = components(n, i, j)
    order = np.argsort(comp, kind="stable")
    first = np.r_[True, comp[order][1:] != comp[order][:-1]]
    starts = np.flatnonzero(first)
    group = np.empty(n, np.int64)
    group[order] = np.cumsum(first) - 1
    label = layout.g0 + np.arange(n, dtype=np.int64)
    while True:
        new = halo.exchange(np.minimum.reduceat(label[order], starts)[group])
        changed = not np.array_equal(new, label)
        label = new
        if not coll.any(changed):
            return label


def grounded(comm, label, seeds) -> np.ndarray:
    """Which local particles share a component label with a ``seeds`` particle of any
    process (each process passes its owned seeds; at most one label per seed travels)."""
    coll = comm if isinstance(comm, _Collectives) else _Collectives(comm)
    roots = np.unique(coll.gather_all(np.unique(label[seeds])))
    return np.isin(label, roots)


def _fix_x(layout, coll, label, active, is_bottom, bottom_order=None):
    """The owned particles fixed in x: per component, its active bottom particle of
    smallest global id (serially: the first in the bottom row's x-cell order), or of
    smallest ``bottom_order`` (local particles' places in the serial bottom row, e.g. a
    network's: its bottom row sorted by x)."""
    fix_x = np.zeros(layout.n, bool)
    if label is None:
        return fix_x
    cand = np.flatnonzero(layout.owned_mask() & is_bottom & active)
    place = cand + layout.g0 if bottom_order is None else np.asarray(bottom_order, np.int64)[cand]
    if len(cand):
        by = np.lexsort((place, label[cand]))
        first = by[np.r_[True, label[cand][by][1:] != label[cand][by][:-1]]]
    else:
        first = np.zeros(0, np.int64)
    pairs = coll.gather_all(np.column_stack([label[cand][first], place[first]]).astype(np.int64))
    if not len(pairs):
        return fix_x
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    keep = pairs[np.r_[True, pairs[1:, 0] != pairs[:-1, 0]], 1]  # the smallest place of each label
    fix_x[cand[np.isin(place, keep)]] = True
    return fix_x


def _number(layout, halo, coll, bonds, active, ab, fix_x, fix_y):
    """Global DOF numbers of the owned free coordinates (an exclusive scan of the
    counts), the ghosts' from their owners, and the period unknown last."""
    n = layout.n
    free = np.zeros((n, 2), bool)
    free[:, 0] = active & ~fix_x
    free[:, 1] = active & ~fix_y
    free[~layout.owned_mask()] = False
    free_flat = np.flatnonzero(free.ravel())
    count = len(free_flat)
    lo = coll.exscan(count)
    gdof = np.full(2 * n, -1, np.int64)
    gdof[free_flat] = lo + np.arange(count)
    gdof = halo.exchange(gdof.reshape(n, 2))
    total = coll.sum(count)
    crosses = coll.any((ab & (bonds.shift != 0)).any())
    ldof = total if crosses else -1
    hi = lo + count + (1 if ldof >= 0 and layout.rank == layout.size - 1 else 0)
    n_rattlers = coll.sum((~active[layout.owned]).sum())
    return LocalDofMap(gdof, ldof, total + (1 if ldof >= 0 else 0), free_flat, active, ab, lo, hi, n_rattlers)
