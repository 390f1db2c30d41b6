"""A network read from a file (``specimen.network``) cut into strips, nothing replicated.

A network's particles fill no grid: they are numbered for the strips by their initial
height y (a stable sort, ties by file id), and that order is cut into about equal
contiguous owned ranges (:func:`~ncdtruss.strips.network_ranges`); a strip's ghosts are
the particles within a ghost band H below its lowest and above its highest owned one,
H covering the largest search radius and the longest bond of the file, with the grid's
slack for the motion under load (:func:`ghost_band`). Inside a run every local array is
in these *sorted ids* (local index k is sorted id g0 + k; the bonds are (i < j) in sorted
ids, in pair-key order), so the strip code is the grid's; everything a user sees (the
event log, the series, messages, positions.csv) is mapped back to the file's ids by
:class:`FileIds`.

:func:`read_network_strip` is the set-up: rank 0 reads and checks the file (every error
raised on every process), sends every process its particles and the bonds with an owned
end, then drops the whole.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bonds import Bonds, bond_vectors, pair_keys
from .strips import Layout, network_ranges

TAG = 7511             # point-to-point tags of this module


def ghost_band(reach: float, longest_bond: float, row: float, slack: float = 0.3) -> float:
    """The height of a network strip's ghost band: the largest search radius ``reach``
    (REACH R) or the longest bond, with the ``slack`` of :func:`~ncdtruss.strips.halo_rows`
    for the motion under load, and two ``row`` heights (ay) more, as the grid's ghost rows
    have at most (halo_rows: one for the disorder, one more). The ghosts of the outermost
    row height are the ones ``StripRun.check_reach`` watches: they start at least
    (1 + slack) reach + ay away, so the strip allows a local compaction of that gap by
    about 45 % at the default R, as a grid's last ghost row does (with one row, 23 %: a
    network run on strips ended for reach where the serial run went on)."""
    return max(float(reach), float(longest_bond)) * (1.0 + slack) + 2.0 * float(row)


@dataclass
class NetworkStrip:
    """What a process holds of a network: its layout, its local particles (sorted ids
    [g0, g1)) and the bonds with an owned end.

    positions : (n, 2) initial positions;  file_ids : (n,) int64, each one's id in the file
    is_bottom, is_top : (n,) bool;  bottom_order, top_order : (n,) int64, a particle's place
    in the file's bottom / top row (sorted by x; the particle count off it);  ntop, nbottom :
    the rows' global counts
    bonds : the local bonds in sorted ids (i < j, pair-key order), the file's rest lengths
    bond_index : (b,) int64, each bond's index in the file (its serial order)
    period : L0
    """

    layout: Layout
    positions: np.ndarray
    file_ids: np.ndarray
    is_bottom: np.ndarray
    is_top: np.ndarray
    bottom_order: np.ndarray
    top_order: np.ndarray
    ntop: int
    nbottom: int
    bonds: Bonds
    bond_index: np.ndarray
    period: float


def _read_whole(cfg, reach):
    """Rank 0's part: the file's network, checked as a serial run checks it, renumbered by
    height: {"sp": the specimen, "order": file id of each sorted id, "i", "j", "s": the
    bonds in sorted ids (i < j), "ints": per file id its places in the bottom and top rows
    and its row flags},
    and the ghost band."""
    from .driver import make_specimen

    sp = make_specimen(cfg)       # (read_network, from_network: the serial checks)
    x, b, n = sp.positions, sp.bonds, sp.n
    order = np.argsort(x[:, 1], kind="stable")         # sorted id k is file id order[k]
    rank = np.empty(n, np.int64)
    rank[order] = np.arange(n)
    r = bond_vectors(x, sp.period0, b.i, b.j, b.shift)
    longest = float(np.hypot(r[:, 0], r[:, 1]).max()) if len(b) else 0.0
    i, j, s = rank[b.i], rank[b.j], b.shift.copy()
    swap = i > j
    i[swap], j[swap], s[swap] = j[swap], i[swap], -s[swap]
    ints = np.zeros((n, 4), np.int64)
    ints[:, :2] = n
    ints[sp.bottom, 0] = np.arange(len(sp.bottom))
    ints[sp.top, 1] = np.arange(len(sp.top))
    ints[sp.bottom, 2] = 1
    ints[sp.top, 3] = 1
    return dict(sp=sp, order=order, i=i, j=j, s=s, ints=ints), ghost_band(reach, longest, cfg.specimen.ay)


def bonds_by_owner(i, j, s, n, starts) -> list:
    """For each process q (owning the sorted ids [starts[q], starts[q + 1])), the indices
    of the bonds (i < j, in sorted ids) with an end it owns, in pair-key order: one sort
    of all the bonds, not one per process (rank 0's set-up is O(B log B) at any P)."""
    ko = np.argsort(pair_keys(i, j, s, n), kind="stable")
    oi = np.searchsorted(starts, i[ko], side="right") - 1
    oj = np.searchsorted(starts, j[ko], side="right") - 1
    two = oj != oi                                     # (a bond across two strips: in both)
    owner = np.concatenate([oi, oj[two]])
    place = np.concatenate([np.arange(len(ko)), np.flatnonzero(two)])
    o = np.lexsort((place, owner))
    owner, place = owner[o], place[o]
    cut = np.searchsorted(owner, np.arange(len(starts)))
    return [ko[place[cut[q]:cut[q + 1]]] for q in range(len(starts) - 1)]


def _pieces(w, starts, lo, hi, q):
    """The arrays process ``q`` receives: positions (n, 2), ints (n, 5) (file id, bottom
    place, top place, is bottom, is top), bonds (b, 5) (local i, j, shift, born, file index), d0."""
    sp, i, j, s = w["sp"], w["i"], w["j"], w["s"]
    fid = w["order"][lo[q]:hi[q]]
    mine = w["mine"][q]
    if len(mine) and (i[mine].min() < lo[q] or j[mine].max() >= hi[q]):
        raise AssertionError("a bond of an owned particle reaches past the ghost band")   # (H >= the longest)
    ints = np.column_stack([fid, w["ints"][fid]]).astype(np.int64)
    bonds = np.column_stack([i[mine] - lo[q], j[mine] - lo[q], s[mine], sp.bonds.born[mine], mine]).astype(np.int64)
    return np.ascontiguousarray(sp.positions[fid]), ints, bonds, np.ascontiguousarray(sp.bonds.d0[mine])


def read_network_strip(cfg, mpi, reach) -> NetworkStrip:
    """This process's strip of the network in ``specimen.network`` (``mpi``: an mpi4py
    communicator; ``reach``: the largest search radius of the run, REACH R). Rank 0 reads
    and checks the file as a serial run does (every error raised on every process), lays
    the particles out by height and sends each process its local particles and its bonds
    (renumbered to sorted ids, i < j: a swapped bond's shift negated), then drops the
    whole. Messages: O(local) per process."""
    from .strip_specimen import _on_root

    rank, size = mpi.Get_rank(), mpi.Get_size()
    whole = {}

    def read():
        w, band = _read_whole(cfg, reach)
        sp = w["sp"]
        starts, lo, hi = network_ranges(sp.positions[w["order"], 1], size, band, cfg.specimen.network)
        w["mine"] = bonds_by_owner(w["i"], w["j"], w["s"], len(w["order"]), np.asarray(starts))
        whole.update(w)
        counts = [(int(hi[q] - lo[q]), len(w["mine"][q])) for q in range(size)]
        return starts, lo, hi, band, float(sp.period0), len(sp.top), len(sp.bottom), counts

    starts, lo, hi, band, period, ntop, nbottom, counts = _on_root(mpi, read, share=True)
    layout = Layout.from_ranges(starts, lo, hi, rank, halo=band)
    if rank == 0:
        for q in range(1, size):
            for k, a in enumerate(_pieces(whole, starts, lo, hi, q)):
                mpi.Send(a, dest=q, tag=TAG + k)
        pos, ints, bonds, d0 = _pieces(whole, starts, lo, hi, 0)
        whole.clear()
    else:
        n, m = counts[rank]
        pos, ints, bonds, d0 = np.empty((n, 2)), np.empty((n, 5), np.int64), np.empty((m, 5), np.int64), np.empty(m)
        for k, a in enumerate((pos, ints, bonds, d0)):
            mpi.Recv(a, source=0, tag=TAG + k)
    b = Bonds(bonds[:, 0], bonds[:, 1], bonds[:, 2], d0, bonds[:, 3])
    return NetworkStrip(layout, pos, ints[:, 0].copy(), ints[:, 3].astype(bool), ints[:, 4].astype(bool),
                        ints[:, 1].copy(), ints[:, 2].copy(), int(ntop), int(nbottom), b, bonds[:, 4].copy(), period)


class FileIds:
    """The ids a user sees on a strip: a grid's particle ids are its global ids (``fid``
    None), a network's are the file's (``fid``: the local particles' file ids).

    n_global : particles of the whole specimen (the pair keys' base)
    """

    def __init__(self, layout: Layout, fid=None):
        self.g0, self.n_global, self.fid = layout.g0, layout.n_global, fid

    def of(self, local) -> np.ndarray:
        """The user's ids of local particles."""
        local = np.asarray(local, np.int64)
        return local + self.g0 if self.fid is None else self.fid[local]

    def oriented(self, i, j, shift):
        """Local bond ends (i, j, shift) turned as the file's bond (its first end the one of
        the smaller file id, the shift negated where swapped): the local (i, j, shift)."""
        if self.fid is None:
            return i, j, shift
        swap = self.fid[i] > self.fid[j]
        return np.where(swap, j, i), np.where(swap, i, j), np.where(swap, -shift, shift)

    def keys(self, i, j, shift) -> np.ndarray:
        """The pair keys in the user's ids of local bonds (their serial order among the
        bonds of one update)."""
        i, j, shift = self.oriented(i, j, shift)
        return pair_keys(self.of(i), self.of(j), shift, self.n_global)

    def bonds(self, b: Bonds) -> Bonds:
        """Local bonds in the user's ids (i < j)."""
        i, j, s = self.oriented(b.i, b.j, b.shift)
        return Bonds(self.of(i), self.of(j), s, b.d0, b.born)


def serial_places_any(mpi, updates, keys, mask, count):
    """:func:`~ncdtruss.strip_run.serial_places` for keys in any order over the processes
    (a network's file ids): the place of each local bond of ``mask`` among all the
    processes' bonds of their masks ordered by (update, key), −1 off the mask, and their
    number (collective). Each process's sorted (update, key) codes go round the ring of
    processes, every one counting the others' codes below its own: O(its bonds) memory."""
    from mpi4py import MPI

    sel = np.flatnonzero(mask)
    base = int(np.max(keys[sel])) + 1 if len(sel) else 1
    base = mpi.allreduce(base, op=MPI.MAX)
    if count * base >= 2 ** 63:
        raise OverflowError(f"{count} updates of pair keys below {base}: the serial order's codes overflow int64")
    code = np.asarray(updates[sel], np.int64) * base + np.asarray(keys[sel], np.int64)
    order = np.argsort(code, kind="stable")
    mine = code[order]
    below = np.zeros(len(mine), np.int64)
    rank, size = mpi.Get_rank(), mpi.Get_size()
    for step in range(1, size):
        theirs = mpi.sendrecv(mine, dest=(rank + step) % size, sendtag=TAG + 9,
                              source=(rank - step) % size, recvtag=TAG + 9)
        below += np.searchsorted(theirs, mine, side="left")
    out = np.full(len(updates), -1, np.int64)
    out[sel[order]] = below + np.arange(len(mine))
    return out, int(mpi.allreduce(len(sel), op=MPI.SUM))


def write_positions_by_file_id(mpi, ids: FileIds, positions, owned, path):
    """positions.csv of a network's initial particles in the file's order, as the serial
    run writes it, with no process holding the whole: the owned positions go to the
    process of their file id's range (about n/P each, an all-to-all), which write in turn."""
    import os

    rank, size, n = mpi.Get_rank(), mpi.Get_size(), ids.n_global
    fid = ids.of(np.flatnonzero(owned))
    cut = (np.arange(size + 1, dtype=np.int64) * n) // size
    dest = np.searchsorted(cut, fid, side="right") - 1
    out = [(fid[dest == q], positions[owned][dest == q]) for q in range(size)]
    got = mpi.alltoall(out)
    f = np.concatenate([g[0] for g in got])
    x = np.concatenate([g[1] for g in got]).reshape(-1, 2)
    x = x[np.argsort(f, kind="stable")]
    tmp = path + ".strips.tmp"
    if rank > 0:
        mpi.recv(source=rank - 1, tag=TAG + 10)
    with open(tmp, "w" if rank == 0 else "a") as fh:
        np.savetxt(fh, x, delimiter=",", header="x,y" if rank == 0 else "", comments="", fmt="%.17g")
    if rank < size - 1:
        mpi.send(True, dest=rank + 1, tag=TAG + 10)
    else:
        os.replace(tmp, path)
    mpi.Barrier()


def check_network_reach(view, x, reach, row) -> bool:
    """Whether the outermost ghosts of a network strip stay farther than ``reach`` from
    every owned particle (this process's answer): the ghosts of the last ``row`` (ay) of
    the ghost band on each side (at least the outermost one), where the band does not end
    at the specimen's edge. A pair could else join an owned particle to one no process sees."""
    lay = view.layout
    y, y0 = np.asarray(x)[:, 1], view.positions[:, 1]
    own = view.owned_mask
    if not own.any():
        return True
    ok = True
    band = float(lay.halo)
    if lay.g1 < lay.n_global and lay.above:
        ghosts = slice(lay.n - lay.above, lay.n)
        outer = y0[ghosts] >= float(y0[own].max()) + band - row
        outer[-1] = True
        ok &= float(y[ghosts][outer].min()) - float(y[own].max()) > reach
    if lay.g0 > 0 and lay.below:
        ghosts = slice(0, lay.below)
        outer = y0[ghosts] <= float(y0[own].min()) - band + row
        outer[0] = True
        ok &= float(y[own].min()) - float(y[ghosts][outer].max()) > reach
    return bool(ok)
