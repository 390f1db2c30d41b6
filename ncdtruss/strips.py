"""A grid specimen cut into horizontal strips, one per MPI process, nothing replicated.

Process r of P owns the particles of grid rows [row_lo[r], row_lo[r+1]) (particles are
numbered row by row, so that is the contiguous range of global ids
[row_lo[r] nx, row_lo[r+1] nx)). It also holds ``halo`` rows on each side, owned by its
neighbours (the ghosts): every bond, every Verlet candidate and every pair an owned
particle can attach to is then on the process. The local particles are the contiguous
global range [g0, g1) of rows [max(0, row_lo - halo), min(ny, row_hi + halo)), in
global order: local index k is global id g0 + k, and every sorted local array (bonds,
pair keys) is the global array's restriction, in the same order.

The specimen is periodic in x, so the seam lies inside every strip; a strip only ever
talks to the strips above and below (:class:`Halo`), which needs every strip to be at
least ``halo`` rows thick (checked).
"""
from __future__ import annotations

import math

import numpy as np

from .errors import InputError


def halo_rows(radius: float, ay: float, disorder: float, slack: float = 0.3) -> int:
    """Rows of ghosts a strip needs: pairs within ``radius`` (R with the search's skin
    and margin) can join particles this many rows apart, with the cells' disorder and a
    ``slack`` of the radius for the motion under load (a compression of 30 % would still
    find its pairs; ``StripRun.check_reach`` ends the run past it)."""
    return int(math.ceil((radius * (1.0 + slack)) / ay + disorder)) + 1


class Layout:
    """Rows and global particle ranges of every process.

    nx, ny : the grid; size: number of processes; halo: ghost rows on each side

    Every process knows every process's ranges: ``starts`` (size + 1,), the owned global
    ranges [starts[r], starts[r + 1]), and ``local_lo``, ``local_hi`` (size,), the local
    ranges (owned and ghosts). :meth:`from_ranges` makes the layout of any such ranges (a
    network's, :func:`network_ranges`: no grid, ``nx`` and ``ny`` None).
    """

    def __init__(self, nx: int, ny: int, size: int, rank: int, halo: int):
        self.nx, self.ny, self.size, self.rank, self.halo = int(nx), int(ny), int(size), int(rank), int(halo)
        self.row_lo = np.array([(k * self.ny) // self.size for k in range(self.size + 1)], np.int64)
        thin = np.diff(self.row_lo)
        if size > 1 and thin.min() < self.halo:
            raise InputError(f"specimen.ny = {ny} rows over {size} processes gives strips of {int(thin.min())} "
                             f"rows, fewer than the {self.halo} ghost rows a strip needs for the interaction "
                             f"radius; use at most {max(1, ny // self.halo)} processes or a taller specimen")
        r0, r1 = self.row_lo[rank], self.row_lo[rank + 1]
        self.rows = (int(r0), int(r1))
        self.local_rows = (int(max(0, r0 - halo)), int(min(ny, r1 + halo)))
        lo = np.maximum(0, self.row_lo[:-1] - self.halo) * self.nx
        hi = np.minimum(self.ny, self.row_lo[1:] + self.halo) * self.nx
        self._ranges(self.row_lo * self.nx, lo, hi, self.nx * self.ny)

    @classmethod
    def from_ranges(cls, starts, local_lo, local_hi, rank: int, halo=None) -> "Layout":
        """The layout of the owned ranges [starts[r], starts[r + 1]) and the local ranges
        [local_lo[r], local_hi[r]) of the processes (each local range holds its owned one;
        ghosts come from the neighbours only, see :func:`network_ranges`). ``halo``: what
        the ghosts cover, for messages (e.g. a height). No grid: ``nx``, ``ny``, ``rows``
        and ``local_rows`` are None."""
        self = cls.__new__(cls)
        starts = np.asarray(starts, np.int64)
        self.size, self.rank, self.halo = len(starts) - 1, int(rank), halo
        self.nx = self.ny = self.rows = self.local_rows = self.row_lo = None
        self._ranges(starts, local_lo, local_hi, int(starts[-1]))
        return self

    def _ranges(self, starts, local_lo, local_hi, n_global):
        self.starts = np.asarray(starts, np.int64)
        self.local_lo, self.local_hi = np.asarray(local_lo, np.int64), np.asarray(local_hi, np.int64)
        r = self.rank
        self.g0, self.g1 = int(self.local_lo[r]), int(self.local_hi[r])
        self.own0, self.own1 = int(self.starts[r]), int(self.starts[r + 1])
        self.n = self.g1 - self.g0
        self.n_global = int(n_global)
        # the owned particles' local slice
        self.owned = slice(self.own0 - self.g0, self.own1 - self.g0)

    @property
    def below(self) -> int:
        """Ghosts below the owned rows (local [0, below))."""
        return self.own0 - self.g0

    @property
    def above(self) -> int:
        """Ghosts above the owned rows (local [n - above, n))."""
        return self.g1 - self.own1

    def owned_mask(self) -> np.ndarray:
        m = np.zeros(self.n, bool)
        m[self.owned] = True
        return m

    def owner_of_rows(self, rows) -> np.ndarray:
        """The process that owns each grid row."""
        return np.searchsorted(self.row_lo, np.asarray(rows), side="right") - 1

    def owner_of(self, gid) -> np.ndarray:
        """The process that owns each global particle id."""
        return np.searchsorted(self.starts, np.asarray(gid), side="right") - 1

    def local_of(self, gid):
        """Local index of global particle ids (which must be local)."""
        return np.asarray(gid, np.int64) - self.g0


def network_ranges(y, size: int, height: float, where: str = "network"):
    """The ranges of a layout (:meth:`Layout.from_ranges`) of particles numbered by
    increasing height ``y`` (sorted): the processes own about equal counts, and a strip's
    ghosts are the particles within ``height`` below its lowest and above its highest
    owned particle. Returns (starts, local_lo, local_hi); an InputError naming ``where``
    when the ghosts of a strip would reach past its neighbours (a strip thinner than its
    ghost band) or a process would own nothing, with the number of processes allowed."""
    y = np.asarray(y, float)
    n = len(y)

    def ranges(p):
        starts = (np.arange(p + 1, dtype=np.int64) * n) // p
        if p > n:
            return starts, None, None
        lo = np.searchsorted(y, y[starts[:-1]] - height, side="left")
        hi = np.searchsorted(y, y[starts[1:] - 1] + height, side="right")
        return starts, lo, hi

    def fits(p):
        starts, lo, hi = ranges(p)
        return lo is not None and bool((lo >= starts[np.maximum(np.arange(p) - 1, 0)]).all()
                                       and (hi <= starts[np.minimum(np.arange(p) + 2, p)]).all())

    if not fits(size):
        most = next(p for p in range(size - 1, 0, -1) if fits(p))
        starts = ranges(size)[0]
        thin = float(np.min(y[starts[1:] - 1] - y[starts[:-1]])) if size <= n else 0.0
        raise InputError(f"specimen.network = {where!r}: {n} particles over {size} processes give strips "
                         f"{thin:.4g} high, thinner than the ghost band of {height:.4g} a strip needs for the "
                         f"interaction radius and the longest bond (ghosts come from the neighbouring strips "
                         f"only); use at most {most} processes or a taller network")
    return ranges(size)


class Halo:
    """Ghost exchange between neighbouring strips: the owners' values of the ghost
    particles, in place, for any per-particle array (n_local, ...) of a :class:`Layout`
    (a grid's or any ranges': each side sends what the neighbour's local range holds of
    its owned range).

    comm: an mpi4py communicator (None or one process: nothing to exchange)
    """

    TAG = 7311

    def __init__(self, layout: Layout, comm=None):
        self.layout = lay = layout
        self.comm = comm if comm is not None and comm.Get_size() > 1 else None
        if self.comm is None:
            return
        r, size = lay.rank, lay.size
        # what the neighbours hold of my rows: rank r-1's ghosts above are my first rows
        self.down = r - 1 if r > 0 else None
        self.up = r + 1 if r < size - 1 else None
        # my owned particles the neighbour below holds as its ghosts above, and above
        o0, o1 = lay.below, lay.n - lay.above
        hi_down = min(int(lay.local_hi[r - 1]), lay.own1) - lay.g0 if self.down is not None else o0
        lo_up = max(int(lay.local_lo[r + 1]), lay.own0) - lay.g0 if self.up is not None else o1
        self.send_down = slice(o0, hi_down)
        self.send_up = slice(lo_up, o1)
        self.recv_down = slice(0, lay.below)
        self.recv_up = slice(lay.n - lay.above, lay.n)

    def exchange(self, a: np.ndarray) -> np.ndarray:
        """Fill the ghost rows of ``a`` (first axis: the local particles) from their
        owners; returns ``a``."""
        if self.comm is None:
            return a
        a = np.ascontiguousarray(a) if not a.flags.c_contiguous else a
        c = self.comm
        if self.up is not None:       # my top rows go up, the ghosts above come down
            buf = np.empty_like(a[self.recv_up])
            c.Sendrecv(np.ascontiguousarray(a[self.send_up]), dest=self.up, sendtag=self.TAG,
                       recvbuf=buf, source=self.up, recvtag=self.TAG + 1)
            a[self.recv_up] = buf
        if self.down is not None:
            buf = np.empty_like(a[self.recv_down])
            c.Sendrecv(np.ascontiguousarray(a[self.send_down]), dest=self.down, sendtag=self.TAG + 1,
                       recvbuf=buf, source=self.down, recvtag=self.TAG)
            a[self.recv_down] = buf
        return a
