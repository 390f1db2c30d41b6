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
        self.g0, self.g1 = self.local_rows[0] * self.nx, self.local_rows[1] * self.nx
        self.own0, self.own1 = int(r0) * self.nx, int(r1) * self.nx
        self.n = self.g1 - self.g0
        self.n_global = self.nx * self.ny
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

    def local_of(self, gid):
        """Local index of global particle ids (which must be local)."""
        return np.asarray(gid, np.int64) - self.g0


class Halo:
    """Ghost exchange between neighbouring strips: the owners' values of the ghost
    particles, in place, for any per-particle array (n_local, ...) of a :class:`Layout`.

    comm: an mpi4py communicator (None or one process: nothing to exchange)
    """

    TAG = 7311

    def __init__(self, layout: Layout, comm=None):
        self.layout = lay = layout
        self.comm = comm if comm is not None and comm.Get_size() > 1 else None
        if self.comm is None:
            return
        r, size = lay.rank, lay.size
        nx = lay.nx
        # what the neighbours hold of my rows: rank r-1's ghosts above are my first rows
        self.down = r - 1 if r > 0 else None
        self.up = r + 1 if r < size - 1 else None
        # my owned rows the neighbour below holds as its ghosts above
        lo_rows = min(lay.halo, lay.rows[1] - lay.rows[0]) if self.down is not None else 0
        hi_rows = min(lay.halo, lay.rows[1] - lay.rows[0]) if self.up is not None else 0
        o0 = lay.below
        self.send_down = slice(o0, o0 + lo_rows * nx)
        o1 = lay.n - lay.above
        self.send_up = slice(o1 - hi_rows * nx, o1)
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
