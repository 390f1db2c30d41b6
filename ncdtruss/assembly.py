"""Assembly of element tangents into a PETSc AIJ matrix (eq 24–25).

The sparsity pattern and the scatter map (element entry → CSR slot) are built once per
topology in numpy; each Newton iteration only sums the element values into the CSR
value array and hands it to PETSc. A large problem sums its particle blocks per node
entry instead of per element entry (:meth:`Pattern.node_map`: 95 instead of 400 B per
particle kept). The matrix:

* on one process a SeqAIJ made on the pattern's own CSR arrays
  (``createAIJWithArrays``: PETSc reads them, no copy of the matrix), the values written
  into its array in place;
* under MPI an MPIAIJ on this process's own diagonal- and off-diagonal-block arrays
  (:class:`_SplitRows`, ``MatCreateMPIAIJWithSplitArrays``), written in place too;
* under GAMG with the period free a MATNEST of the particle block and the period's row
  and column (:class:`BorderedMatrix`), so that the field split's GAMG works on the
  block itself, not on a copy; on one process the pattern then writes the values in the
  nest's own layout (:meth:`Pattern.relayout`: block A's first) and Newton's Jacobian is
  assembled into the matrix's array itself.

Fixed DOFs are eliminated (mapped to −1) and dropped from the pattern; every unknown
has a diagonal entry so that PETSc's LU never meets a structurally missing pivot.
"""
from __future__ import annotations

import numpy as np

from ._petsc import get_petsc


# the particle blocks of a problem's Jacobian are summed per node entry (Pattern.node_map)
# and written into their 2 x 2 CSR slots: the signs of the four blocks of a bond
BLOCK_SIGN = np.array([1.0, -1.0, -1.0, 1.0])     # (I, I), (I, J), (J, I), (J, J)
# patterns of fewer element entries keep the entry map: its one bincount is faster there
# (10 x 10: 18 against 47 us; equal at 30 x 30, ~50,000 entries)
NODE_MAP_MIN_ENTRIES = 50_000


def index_dtype(bound: int):
    """The integer type for indices below ``bound``: int32 (half the memory of the maps
    that scale with the bonds) unless they could overflow it."""
    return np.int32 if bound < 2 ** 31 - 1 else np.int64


class _Relayout:
    """Mixin of :class:`Pattern`: its values written in a matrix's own order."""

    def relayout(self, perm):
        """Write the values in another order from now on: CSR slot t goes to ``perm[t]``
        (a permutation; a matrix's own layout, :class:`BorderedMatrix`). The slots of the
        maps are renumbered once; the sums and their order are the same. A particle block's
        2 × 2 slots must stay two pairs of neighbours (s, s + 1), (s', s' + 1)."""
        if self._nodes is not None:
            nd = self._nodes
            s = nd["full_slot"].astype(np.int64)
            step = nd["full_step"].astype(np.int64)
            ps, pn = perm[s], perm[s + step]
            if not (np.array_equal(perm[s + 1], ps + 1) and np.array_equal(perm[s + step + 1], pn + 1)):
                raise ValueError("relayout: a particle block's slots are not kept in pairs")
            nd["full_slot"] = ps.astype(nd["full_slot"].dtype)
            nd["full_step"] = (pn - ps).astype(nd["full_step"].dtype)
            nd["rest"] = [(perm[slot].astype(slot.dtype), node) for slot, node in nd["rest"]]
            self._lslots = perm[self._lslots]
        else:
            self.slot = perm[self.slot].astype(self.slot.dtype)
        self.diag_slot = perm[self.diag_slot].astype(np.int64)
        self.extra_slot = perm[self.extra_slot].astype(np.int64)
        self._extra_slots = None


class Pattern(_Relayout):
    """CSR pattern of one topology and the scatter map of its element entries.

    edof  : (b, 5) int64 element DOFs (x_I, y_I, x_J, y_J, L), −1 where fixed
    extra : (k, 2) int64 further (row, col) entries (load coupling), may be empty
    """

    sorted = False      # the entries are in slot order (after component_map)
    _graph = None       # the particle graph of from_bonds, until node_map has used it
    _row_range = None   # (lo, hi, first slot) of a restricted pattern's rows
    _nodes = None       # the node map (node_map): the particle blocks by node entry
    _extra_slots = None  # (the load coupling's distinct slots, and where each entry goes)
    _period_only = False  # the element map holds the period's row and column only (from_bonds(nodes=True))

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
        it = index_dtype(max(self.nnz, self.ndof))
        self.cols = (uniq % self.ndof).astype(it)
        nv = len(self.valid)
        self.valid = self.valid.astype(index_dtype(25 * b))
        self.slot = inv[:nv].astype(it)
        self.diag_slot = inv[nv:nv + self.ndof]
        self.extra_slot = inv[nv + self.ndof:]
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(uniq // self.ndof, minlength=self.ndof))])

    @property
    def rows(self) -> np.ndarray:
        """The row of each entry (from ``indptr``; not kept: only COO preallocation reads it)."""
        return np.repeat(np.arange(self.ndof, dtype=np.int64), np.diff(self.indptr))

    @classmethod
    def from_bonds(cls, bi, bj, edof, gdof, ldof, ndof, extra=None, nodes=False):
        """The same pattern as ``Pattern(edof, ndof, extra)``, built from the particle
        graph instead of sorting every element entry: O(b log b) on the 2b + n node
        pairs, then the 2 × 2 blocks (and the period's row and column) laid out in
        order. At 10^6 particles the topology build (DOF map, pattern, matrix, SNES)
        takes 18 s and 4.6 GB peak this way, 24 s and 6.4 GB with the sort of the 25 b
        element entries (measured; the pattern alone is ~12 s).

        bi, bj : (b,) particles of each bond (the rows of ``edof``)
        gdof   : (n, 2) DOF of each particle coordinate or −1; DOFs must be numbered in
                 increasing (particle, coordinate) order, the period ``ldof`` last
        nodes  : the pattern is for ``component_map(nodes=True)``: a pattern large enough
                 for the node map then maps only the element entries in the period's row
                 and column (the only ones that map reads) instead of all 25 b; at
                 500 x 500 that takes 1.6 KB per particle off the topology build's peak
        """
        self = cls.__new__(cls)
        self.ndof = ndof = int(ndof)
        self.edof = edof
        extra = np.zeros((0, 2), np.int64) if extra is None else np.asarray(extra, np.int64).reshape(-1, 2)
        g = _NodeGraph(bi, bj, gdof, ndof, ldof)
        has_l, lcols = g.period_columns(edof, extra)
        self.indptr, self.cols = g.layout(has_l, lcols)
        self.nnz = int(self.indptr[-1])
        self._entries = _entries(edof) if nodes else None
        self._period_only = nodes and self._entries >= NODE_MAP_MIN_ENTRIES
        self.valid, self.slot = g.element_slots(edof, self.indptr, lcols, self._period_only)
        self.diag_slot = g.diagonal_slots(self.indptr)
        g.indptr = self.indptr
        self._graph = g                                  # (for node_map; dropped there)
        if len(extra):
            key = self.rows * ndof + self.cols.astype(np.int64)
            self.extra_slot = np.searchsorted(key, extra[:, 0] * ndof + extra[:, 1])
        else:
            self.extra_slot = np.zeros(0, np.int64)
        return self

    def restrict(self, lo: int, hi: int) -> "Pattern":
        """The rows [lo, hi) of this pattern (global column indices kept), for the
        process that owns them; element entries in other rows are dropped."""
        if self.slot is None:
            raise ValueError("a pattern is restricted before its component map is made")
        p = Pattern.__new__(Pattern)
        a, z = int(self.indptr[lo]), int(self.indptr[hi])
        p.ndof, p.edof = self.ndof, self.edof
        p.indptr = self.indptr[lo:hi + 1] - a
        p.cols = self.cols[a:z]
        p.nnz = z - a
        keep = (self.slot >= a) & (self.slot < z)
        p.valid, p.slot = self.valid[keep], self.slot[keep] - a
        p.diag_slot = self.diag_slot[lo:hi] - a
        ek = (self.extra_slot >= a) & (self.extra_slot < z)
        p.extra_slot = self.extra_slot[ek] - a
        p._graph, p._row_range = self._graph, (int(lo), int(hi), a)
        p._period_only = self._period_only
        if self._period_only:    # (the entries of the rows [lo, hi) in all, as len(valid) would count them)
            p._entries = _entries(self.edof, lo, hi)
        return p

    def component_map(self, shift, nodes=False):
        """How each element entry in the matrix is made from its bond's three stiffness
        components (kxx, kxy, kyy) (element.TANGENT_*): (``take`` into the (b, 3)
        components, ``coef`` = sign × shift^power ∈ {−1, 0, 1}, int8). With them the
        Jacobian needs (b, 3) numbers per bond instead of the (b, 5, 5) tangents.

        ``nodes`` (a pattern of :meth:`from_bonds` of at least :data:`NODE_MAP_MIN_ENTRIES`
        element entries): the particle blocks go by the node map instead
        (:meth:`node_map`), and ``take``, ``coef`` are those of the entries in the period's
        row and column only."""
        from .element import TANGENT_COMPONENT, TANGENT_POWER, TANGENT_SIGN

        entries = self._entries if self._period_only else len(self.valid)
        if nodes and self._graph is not None and entries >= NODE_MAP_MIN_ENTRIES:
            # the particle blocks by node entries, the entry map for the period's entries only
            if not self._period_only:
                e = self.valid % 25
                on_l = (e >= 20) | (e % 5 == 4)
                del e
                self.valid, self.slot = self.valid[on_l], self.slot[on_l]
                del on_l
            self.node_map()
        elif self._period_only:
            raise ValueError("a pattern of from_bonds(nodes=True) has no entry map: component_map(nodes=True) "
                             "only")
        # the entries in slot order, stably (each slot's entries in their order: every CSR
        # value is the same sum in the same order, bit for bit)
        order = np.argsort(self.slot, kind="stable")
        self.slot = self.slot[order]
        self.valid = self.valid[order]
        self.sorted = True
        del order
        # (small integer types throughout: the maps have ~55 entries per particle)
        row, e = np.divmod(self.valid.astype(index_dtype(3 * (len(self.edof) + 1)), copy=False), 25)
        e = e.astype(np.int8)
        take = row * 3
        take += TANGENT_COMPONENT.astype(np.int8)[e]
        s = np.asarray(shift).astype(np.int8)[row]
        del row
        pw = TANGENT_POWER.astype(np.int8)[e]
        coef = TANGENT_SIGN.astype(np.int8)[e]
        for power in (1, 2):
            on = pw == power
            coef[on] *= s[on] ** power
        if self._nodes is not None:      # the period's slots, each once, and where each entry goes
            self._lslots, self.slot = np.unique(self.slot, return_inverse=True)
        self._graph = self._row_range = None
        return take, coef

    def node_map(self):
        """The particle blocks by node entry: each bond adds its 2 × 2 stiffness K (kxx,
        kxy; kxy, kyy) to its four node entries (I, I), (I, J), (J, I), (J, J) with the
        signs :data:`BLOCK_SIGN`; a node entry's sums fill its CSR slots, (x, x), (x, y),
        (y, x), (y, y) of its row and column particles where they have DOFs in this
        pattern's rows. The sums are the entry map's, bit for bit: each slot's
        contributions in bond order, from 0.

        Kept (``_nodes``): the bonds' four node entries (int32, node entries renumbered so
        that the "full" ones — both particles with both DOFs, both rows here — come first),
        the full ones' first slot and their row's length (so their four slots are s, s + 1,
        s + len, s + len + 1), and the other slots as (slot, node entry, component). About
        95 B per particle against 400 for the entry map's ``take``, ``coef`` and slots."""
        g = self._graph
        lo, hi, a = self._row_range or (0, self.ndof, 0)
        m = len(g.nr)
        # (int32 throughout where the whole pattern's slots fit: ~8 node entries per particle)
        it = index_dtype(max(self.nnz, int(g.indptr[-1]), m) + 1)
        indptr = np.asarray(g.indptr).astype(it)
        cx, cy = g.has0[g.nc], g.has1[g.nc]
        off = g.off.astype(it, copy=False)
        lo_, hi_, a_ = it(lo), it(hi), it(a)

        def first_slots(dof):           # the slots of column 0 of each entry in its row's DOF, if here
            r = g.gdof[g.nr, dof].astype(it)
            here = (r >= lo_) & (r < hi_)
            r[~here] = 0
            s = indptr[r]
            s += off
            s -= a_
            return here, s
        rx, sx = first_slots(0)
        ry, sy = first_slots(1)
        cxi = cx.astype(it)
        full = rx & ry & cx & cy
        nf = int(full.sum())
        new = np.empty(m + 1, it)                     # node entries renumbered: the full ones first
        new[:m][full] = np.arange(nf, dtype=it)
        new[:m][~full] = np.arange(nf, m, dtype=it)
        new[m] = m                                    # (a bond end without DOFs: a bin of its own)
        step = sy[full] - sx[full]
        sdt = np.uint8 if not len(step) or int(step.max()) < 256 else it
        rest = [(np.flatnonzero(ok & ~full), slot, c) for ok, slot, c in
                ((rx & cx, sx, 0), (rx & cy, sx + cxi, 1), (ry & cx, sy, 1), (ry & cy, sy + cxi, 2))]
        b = g.b
        e_pp = np.where(g.e_pp >= 0, g.e_pp, m).astype(it)
        bn = np.empty((b, 4), it)
        bn[:, 0] = new[e_pp[g.bi]]
        bn[:, 1] = new[g.inv[:b]]
        bn[:, 2] = new[g.inv[b:2 * b]]
        bn[:, 3] = new[e_pp[g.bj]]
        self._nodes = {
            "bond_nodes": bn,
            "count": m + 1,
            "full_slot": sx[full],
            "full_step": step.astype(sdt),
            # the other slots of each component (xy and yx both of kxy): (slots, node entries)
            "rest": [(np.concatenate([slot[e] for e, slot, cc in rest if cc == c]).astype(it),
                      np.concatenate([new[e] for e, _, cc in rest if cc == c]).astype(it)) for c in range(3)],
        }
        g.__dict__.clear()                            # (no other pattern reads the graph: free it now)
        self._graph = self._row_range = None

    def drop_element_map(self):
        """Free the map of element entries (``valid``, ``edof``) once the component map
        (:meth:`component_map`) is made: a problem assembles from that and ``slot``
        alone (228 + 71 B per particle at paper density)."""
        self.valid = self.edof = None
        self._graph = None

    def assemble_components(self, k, take, coef, extra_values=None, diag_shift=0.0, out=None) -> np.ndarray:
        """CSR values from the stiffness components ``k`` (b, 3) of the bonds and a
        :meth:`component_map`: the same numbers as :meth:`values` of their tangents.
        ``out``: the array to write them into (a matrix's own values: no array of the
        values is made beside it), returned."""
        w = k.reshape(-1).take(take)
        w *= coef
        if self._nodes is None:
            data = self.assemble(w, extra_values, diag_shift)
            if out is None:
                return data
            out[:] = data
            return out
        nd = self._nodes
        idx = nd["bond_nodes"].reshape(-1)
        # the node entries' sums of the three components first, then the value array: the
        # bonds' signed products (and bincount's copy of the node indices) are gone before
        # it is made (at 300^2 the assembly's peak is 107 B per particle lower; the same
        # numbers, written in the same order)
        sums = [np.bincount(idx, weights=np.multiply.outer(k[:, c], BLOCK_SIGN).reshape(-1), minlength=nd["count"])
                for c in range(3)]
        if out is None:
            data = np.zeros(self.nnz)
        else:
            data = out
            data.fill(0.0)
        if len(self._lslots):
            data[self._lslots] = np.bincount(self.slot, weights=w, minlength=len(self._lslots))
        s, step = nd["full_slot"], nd["full_step"]
        nf = len(s)
        for c, (rest_slot, rest_node) in enumerate(nd["rest"]):
            full = sums[c][:nf]
            if c == 0:
                data[s] = full
            elif c == 1:
                data[s + 1] = full
                data[s + step] = full
            else:
                data[s + step + 1] = full
            data[rest_slot] = sums[c][rest_node]
            sums[c] = full = None
        return self._finish(data, extra_values, diag_shift)

    def values(self, ke: np.ndarray, extra_values=None, diag_shift=0.0) -> np.ndarray:
        """CSR value array from element tangents ``ke`` (b, 5, 5)."""
        return self.assemble(ke.reshape(-1)[self.valid], extra_values, diag_shift)

    def assemble(self, weights, extra_values=None, diag_shift=0.0) -> np.ndarray:
        """CSR value array from the values of the element entries that land in the
        matrix (``weights``, one per entry of ``valid``, in its order)."""
        return self._finish(np.bincount(self.slot, weights=weights, minlength=self.nnz), extra_values, diag_shift)

    def _finish(self, data, extra_values, diag_shift):
        if extra_values is not None and len(self.extra_slot):
            # the load coupling's few slots only (a bincount of every slot would hold a second
            # value array; the sums are the same: nothing else is added, and no value is -0)
            if self._extra_slots is None:
                self._extra_slots = np.unique(self.extra_slot, return_inverse=True)
            u, inv = self._extra_slots
            data[u] += np.bincount(inv, weights=extra_values, minlength=len(u))
        if diag_shift:
            data[self.diag_slot] += diag_shift
        return data

    def to_scipy(self, data):
        from scipy.sparse import csr_matrix

        return csr_matrix((data, self.cols, self.indptr), shape=(self.ndof, self.ndof))


def _entries(edof, lo=None, hi=None) -> int:
    """The number of element entries of ``edof`` that land in a matrix (both DOFs free),
    in the rows [lo, hi) if given: what ``len(valid)`` of the full element map is."""
    ve = edof >= 0
    rows = ve if lo is None else ve & (edof >= lo) & (edof < hi)
    return int((rows.sum(1, dtype=np.int64) * ve.sum(1, dtype=np.int64)).sum())


class _NodeGraph:
    """The particle graph of a bond set and the CSR layout of its 2 × 2 blocks (the work
    of :meth:`Pattern.from_bonds`). Node entries (p, q) are the particle pairs of the
    bonds both ways and every particle with DOFs with itself, sorted by (p, q)."""

    def __init__(self, bi, bj, gdof, ndof, ldof):
        self.bi, self.bj, self.gdof, self.ndof, self.ldof = bi, bj, gdof, ndof, ldof
        n = self.n = len(gdof)
        self.b = len(bi)
        self.has0, self.has1 = gdof[:, 0] >= 0, gdof[:, 1] >= 0
        self.nv = self.has0.astype(np.int64) + self.has1          # DOFs per particle
        self.nodes = np.flatnonzero(self.nv > 0)
        pi = np.concatenate([bi, bj, self.nodes])
        pj = np.concatenate([bj, bi, self.nodes])
        uniq, self.inv = np.unique(pi * n + pj, return_inverse=True)
        self.nr, self.nc = uniq // n, uniq % n
        # the layout's indices in int32 where they fit (bounded by the matrix's entries)
        self.it = it = index_dtype(8 * len(uniq) + 2 * ndof)
        self.nptr = np.concatenate([[0], np.cumsum(np.bincount(self.nr, minlength=n))]).astype(it)
        self.w = self.nv[self.nc]                                  # DOF columns of each node entry
        self.cw = np.concatenate([[0], np.cumsum(self.w)]).astype(it)
        self.off = self.cw[:-1] - self.cw[self.nptr[self.nr]]      # first column of the entry in its row
        self.width = self.cw[self.nptr[1:]] - self.cw[self.nptr[:-1]]  # particle columns of each node row
        self.node_of = np.full(ndof, -1, it)
        for c in (0, 1):
            ok = gdof[:, c] >= 0
            self.node_of[gdof[ok, c]] = np.flatnonzero(ok)
        self.nfree = ndof - (1 if ldof >= 0 else 0)
        self.prow = self.node_of[: self.nfree]                     # particle of each particle DOF row

    def period_columns(self, edof, extra):
        """Which particles' rows carry a period column (the structure is symmetric), and
        the sorted particle columns of the period's row."""
        has_l = np.zeros(self.n, bool)
        lcols = np.empty(0, np.int64)
        ldof = self.ldof
        if ldof >= 0:
            seam = edof[:, 4] >= 0
            has_l[self.bi[seam]] = True
            has_l[self.bj[seam]] = True
            has_l[self.node_of[extra[(extra[:, 1] == ldof) & (extra[:, 0] != ldof), 0]]] = True
            has_l[self.node_of[extra[(extra[:, 0] == ldof) & (extra[:, 1] != ldof), 1]]] = True
            has_l &= self.nv > 0
            lp = np.flatnonzero(has_l)
            lcols = np.sort(self.gdof[lp][self.gdof[lp] >= 0])
        return has_l, lcols

    def layout(self, has_l, lcols):
        """(indptr, cols) of the CSR pattern: each DOF row holds the particle columns of
        its node row, then the period's (columns in :func:`index_dtype`)."""
        gdof, nc, w, cw, ldof, ndof = self.gdof, self.nc, self.w, self.cw, self.ldof, self.ndof
        first = np.where(self.has0[nc], gdof[nc, 0], gdof[nc, 1])
        it = self.it
        cn = np.empty(int(cw[-1]), it)                             # the columns of every node entry
        cn[cw[:-1][w >= 1]] = first[w >= 1]
        cn[cw[:-1][w == 2] + 1] = gdof[nc[w == 2], 1]
        lens = np.empty(ndof, np.int64)
        lens[: self.nfree] = self.width[self.prow] + has_l[self.prow]
        if ldof >= 0:
            lens[ldof] = len(lcols) + 1
        indptr = np.concatenate([[0], np.cumsum(lens)])
        nnz = int(indptr[-1])
        rows = np.repeat(np.arange(ndof, dtype=it), lens)
        t = np.arange(nnz, dtype=it) - indptr.astype(it)[rows]
        cols = np.empty(nnz, it)
        pe = slice(0, int(indptr[self.nfree]))
        rp = self.prow[rows[pe]]
        tp = t[pe]
        src = cw[self.nptr[rp]] + tp
        cols[pe] = np.where(tp < self.width[rp], cn[np.minimum(src, len(cn) - 1)] if len(cn) else 0, ldof)
        if ldof >= 0:
            cols[indptr[ldof]:] = np.concatenate([lcols, [ldof]])
        return indptr, cols

    def element_slots(self, edof, indptr, lcols, period_only=False):
        """(valid, slot): the flat indices of the element entries (b, 5, 5) that land in
        the matrix and their CSR slots — row start + the column block's offset in the row
        + the coordinate within the block, broadcast over the four particle blocks.
        ``period_only``: those in the period's row and column only (of the seam bonds)."""
        b, inv = self.b, self.inv
        self.e_pp = e_pp = np.full(self.n, -1, np.int64)
        e_pp[self.nodes] = inv[2 * b:]
        if not period_only:
            return self._slots(edof, indptr, lcols, self.bi, self.bj, inv[:b], inv[b:2 * b])
        seam = np.flatnonzero(edof[:, 4] >= 0)
        valid, slot = self._slots(edof[seam], indptr, lcols, self.bi[seam], self.bj[seam], inv[:b][seam],
                                  inv[b:2 * b][seam], period_only=True)
        valid = seam[valid // 25] * 25 + valid % 25      # (in the order of the flat indices still)
        return valid.astype(index_dtype(25 * b)), slot

    def _slots(self, edof, indptr, lcols, bi, bj, e_ij, e_ji, period_only=False):
        """:meth:`element_slots` of the bonds (rows of ``edof``) given."""
        b, ldof, e_pp = len(edof), self.ldof, self.e_pp
        it = self.it                                               # slots, and the offsets within rows
        off4 = self.off[np.stack([e_pp[bi], e_ij, e_ji, e_pp[bj]], axis=1)].reshape(b, 2, 2)
        off4 = np.repeat(np.repeat(off4, 2, axis=1), 2, axis=2)
        cshift = np.zeros((b, 4), it)
        cshift[:, 1] = self.has0[bi]
        cshift[:, 3] = self.has0[bj]
        indptr = indptr.astype(it)
        S = np.empty((b, 5, 5), it)
        S[:, :4, :4] = indptr[edof[:, :4]][:, :, None] + off4 + cshift[:, None, :]
        S[:, :4, 4] = indptr[edof[:, :4] + 1] - 1        # period column: last in the row
        if ldof >= 0:
            S[:, 4, :4] = indptr[ldof] + np.searchsorted(lcols, edof[:, :4])
            S[:, 4, 4] = indptr[ldof + 1] - 1
        ve = edof >= 0
        on = ve[:, :, None] & ve[:, None, :]
        if period_only:
            on[:, :4, :4] = False
        valid = np.flatnonzero(on.ravel()).astype(index_dtype(25 * b))
        return valid, S.reshape(-1)[valid]

    def diagonal_slots(self, indptr):
        """The CSR slot of every diagonal entry (after :meth:`element_slots`)."""
        prow, nfree, ldof = self.prow, self.nfree, self.ldof
        dg = np.empty(self.ndof, np.int64)
        r = np.arange(nfree)
        dg[:nfree] = indptr[r] + self.off[self.e_pp[prow]] + ((self.gdof[prow, 1] == r) & self.has0[prow])
        if ldof >= 0:
            dg[ldof] = indptr[ldof + 1] - 1
        return dg


# compress_into copies this many entries at a time
COMPRESS_CHUNK = 1 << 18


def compress_into(out, src, keep):
    """``out[:] = src[keep]`` by chunks of :data:`COMPRESS_CHUNK` entries, ``keep(a, b)``
    the mask of ``src[a:b]``: no mask, index array or copy of ``src``'s size (``np.compress``
    of the whole makes ~2 of them: 550 B per particle at the Jacobian's peak at 300^2).
    (Under MPI; one process's nest is assembled in its own layout instead.)"""
    o = 0
    for a in range(0, len(src), COMPRESS_CHUNK):
        b = min(a + COMPRESS_CHUNK, len(src))
        k = keep(a, b)
        m = int(np.count_nonzero(k))
        np.compress(k, src[a:b], out=out[o:o + m])
        o += m
    if o != len(out):
        raise ValueError(f"compress_into: {o} entries kept for an output of {len(out)}")


class _SplitRows:
    """An MPIAIJ matrix on this object's own arrays (``MatCreateMPIAIJWithSplitArrays``:
    PETSc uses them, no copy): local CSR rows with global columns cut into the diagonal
    block (columns [c0, c1), this process's) and the rest, each entry's part kept as one
    byte (``code``: 0 diagonal, 1 off-diagonal, 2 not in the matrix). ``set_values``
    writes a CSR value array of those rows into the two value arrays in place."""

    def __init__(self, indptr, cols, c0, c1, size, comm, drop=None, buf=None):
        """``buf``: the array whose first entries are the two blocks' values (the diagonal
        block's, then the rest's), written in place by its owner; else arrays of their own."""
        PETSc = get_petsc()
        it = PETSc.IntType
        indptr = np.asarray(indptr, np.int64)
        m = len(indptr) - 1
        end = int(indptr[-1])
        cols = np.asarray(cols[:end])
        code = np.where((cols >= c0) & (cols < c1), 0, 1).astype(np.uint8)
        if drop is not None:
            code[cols == drop] = 2
        rows = np.repeat(np.arange(m, dtype=it), np.diff(indptr))
        parts = []
        at = 0
        for c in (0, 1):
            on = code == c
            ptr = np.concatenate([[0], np.cumsum(np.bincount(rows[on], minlength=m))]).astype(it)
            j = cols[on].astype(it)
            if c == 0:
                j -= it(c0)
            parts.append((ptr, j, np.zeros(len(j)) if buf is None else buf[at:at + len(j)]))
            at += len(j)
        del rows
        self.code, self.end = code, end
        (_, _, self._da), (_, _, self._oa) = parts
        self.mat = PETSc.Mat().createAIJWithArrays(size, csr=tuple(parts), comm=comm)
        self.mat.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        self._keep = parts        # (PETSc reads these arrays; the off-diagonal columns it compacts in place)

    def set_values(self, data):
        code = self.code
        compress_into(self._da, data[: self.end], lambda a, b: code[a:b] == 0)
        compress_into(self._oa, data[: self.end], lambda a, b: code[a:b] == 1)
        self.mat.assemble()


def _row_start(comm, local_rows: int) -> int:
    """The first global row of this process's ``local_rows`` (an exclusive scan)."""
    lo = comm.tompi4py().exscan(int(local_rows))
    return int(lo or 0)


class PetscMatrix:
    """A PETSc AIJ matrix with a fixed pattern, filled from CSR value arrays."""

    def __init__(self, pattern: Pattern, comm=None, local_rows=None):
        """``local_rows``: under MPI, the number of rows this process owns; the pattern
        then holds those rows only (local CSR with global column indices)."""
        PETSc = get_petsc()
        comm = comm or PETSc.COMM_SELF
        self.pattern = pattern
        it = PETSc.IntType
        n = pattern.ndof
        if local_rows is not None:
            # distributed: an MPIAIJ on this object's split arrays (no copy by PETSc)
            m = int(local_rows)
            lo = _row_start(comm, m)
            self._split = _SplitRows(pattern.indptr, pattern.cols, lo, lo + m, ((m, n), (m, n)), comm)
            self._data = None
            self.mat = self._split.mat
            pattern.cols = None       # (the split arrays hold the columns)
            return
        self._split = None
        self._indptr = pattern.indptr.astype(it)
        self._indices = pattern.cols.astype(it, copy=False)
        # one process: a SeqAIJ on this object's own CSR arrays (PETSc uses them, no copy;
        # 375 B per particle at paper density), its values written in place
        self._data = np.zeros(pattern.nnz)
        self.mat = PETSc.Mat().createAIJWithArrays((n, n), csr=(self._indptr, self._indices, self._data), comm=comm)
        self.mat.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)

    def value_buffer(self):
        """None: this matrix's values are written by :meth:`set_values` (the nest's, on
        one process or strips, can be assembled in place: BorderedMatrix.value_buffer)."""
        return None

    def set_values(self, data: np.ndarray) -> None:
        if self._data is not None:
            self._data[:] = data
            self.mat.stateIncrease()       # (PETSc's solvers see new values)
        else:
            self._split.set_values(data)

    def destroy(self):
        if self.mat is not None:
            self.mat.destroy()
            self.mat = None


class _CSR:
    """A CSR pattern of local rows (indptr, global cols) for :class:`PetscMatrix`."""

    def __init__(self, indptr, cols, ndof):
        self.indptr, self.cols, self.ndof = indptr, cols, int(ndof)
        self.nnz = int(indptr[-1])


class BorderedMatrix:
    """The Jacobian of a problem with the period L free, under GAMG, as PETSc's MATNEST
    [[A, b], [c, d]]: A the particle block (AIJ), b its column and c its row of L, d the
    (L, L) entry. The field split then hands GAMG the block A itself instead of a copy of
    it (MatCreateSubMatrix of a nest returns its block): 12 B per matrix entry less, and
    no CSR of the whole Jacobian is kept (A's own arrays, the border's few entries).

    ``set_values`` takes the CSR values of the Jacobian's pattern (``pattern``: its rows
    [lo, hi) of ``rows``, global columns, L = ``ldof`` the last unknown) like
    :class:`PetscMatrix`. :meth:`to_aij` makes an AIJ of the whole Jacobian instead (the
    fallback to MUMPS, which factors AIJ only)."""

    bordered = True

    def __init__(self, pattern, ldof: int, comm=None, rows=None):
        PETSc = get_petsc()
        self.comm = comm = comm or PETSc.COMM_SELF
        it = PETSc.IntType
        n = int(pattern.ndof)
        lo, hi = (0, n) if rows is None else (int(rows[0]), int(rows[1]))
        self.local_rows, self.distributed = hi - lo, rows is not None and comm.getSize() > 1
        indptr = np.asarray(pattern.indptr, np.int64)
        cols = pattern.cols
        self.ldof, self.n = int(ldof), n
        self.owns_l = lo <= ldof < hi
        mu = (hi - lo) - int(self.owns_l)                  # this process's particle rows
        self.mu, self.end = mu, int(indptr[mu])
        on_l = np.flatnonzero(cols[: self.end] == ldof)    # b: the last entry of a row, if any
        brow = np.searchsorted(indptr, on_l, side="right") - 1
        self._bpos = on_l
        lrow = np.arange(self.end, int(indptr[-1]))        # the L row (its owner only)
        self._dpos = lrow[cols[lrow] == ldof]
        self._cpos = lrow[cols[lrow] != ldof]
        bcount = np.bincount(brow, minlength=mu)
        self._aptr = np.concatenate([[0], np.cumsum(np.diff(indptr[: mu + 1]) - bcount)]).astype(it)
        if not self.distributed:
            keep = np.ones(self.end, bool)
            keep[on_l] = False
            self._acols = cols[: self.end][keep].astype(it)
            del keep
        self._bptr = np.concatenate([[0], np.cumsum(bcount)]).astype(it)
        nl = int(self.owns_l)
        self._cptr = np.array([0, len(self._cpos)] if nl else [0], it)
        self._ccols = np.asarray(cols[self._cpos]).astype(it)
        self._dptr = np.array([0, 1] if nl else [0], it)
        u, l = (mu, n - 1), (nl, 1)
        self._code = None
        if self.distributed:        # A on split arrays (no copy by PETSc), written from the rows in place
            self._adata = None
            # a problem whose pattern can write its values in another order (a strip's,
            # StripProblem) has them in the split arrays' own: the diagonal block's, the
            # rest's, the period's column, L's row (relayout), and assembles them in place
            relayout = getattr(pattern, "relayout", None)
            self._buf = np.zeros(int(indptr[-1])) if relayout is not None else None
            self._relaid = len(self._buf) if relayout is not None else 0   # (values in the nest's layout)
            self._asplit = _SplitRows(indptr[: mu + 1], cols, lo, lo + mu, (u, u), comm, drop=ldof, buf=self._buf)
            A = self._asplit.mat
            self._acols = None
            border_pos = (on_l, self._cpos, self._dpos)
            if relayout is not None:
                self._code = self._asplit.code
                perm = self._layout()
                border_pos = (perm[on_l], perm[self._cpos], perm[self._dpos])
                relayout(perm)
                del perm
        else:
            # one process: the Jacobian's values in the nest's own layout, A's (PETSc's array
            # of block A itself) first, then b's, c's and d's; the pattern writes them there
            # (relayout), so a Jacobian is assembled into the matrix with no value array beside
            self._buf, self._asplit = np.zeros(int(indptr[-1])), None
            self._relaid = len(self._buf)
            self._adata = self._buf[: len(self._acols)]
            A = PETSc.Mat().createAIJWithArrays((u, u), csr=(self._aptr, self._acols, self._adata), comm=comm)
            perm = self._layout()
            border_pos = (perm[on_l], perm[self._cpos], perm[self._dpos])
            pattern.relayout(perm)
            del perm
        # the border's blocks: (CSR row pointers, columns, where their values are in the rows)
        self._border = ((self._bptr, np.zeros(len(on_l), it), border_pos[0]), (self._cptr, self._ccols, border_pos[1]),
                        (self._dptr, np.zeros(nl, it), border_pos[2]))
        b, c, d = (PETSc.Mat().createAIJ(sz, csr=(ptr, cols), comm=comm)
                   for sz, (ptr, cols, _) in zip(((u, l), (l, u), (l, l)), self._border))
        self._blocks = [A, b, c, d]
        for m in self._blocks:
            m.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        self._nest = PETSc.Mat().createNest([[A, b], [c, d]], comm=comm)
        self._aij = None
        pattern.cols = None       # (not kept twice: to_aij makes the Jacobian's columns again)

    @property
    def mat(self):
        return self._aij.mat if self._aij is not None else self._nest

    def _layout(self) -> np.ndarray:
        """Where each CSR slot of the Jacobian's rows goes in the nest's layout: A's
        entries in their order (under MPI the diagonal block's, then the rest's), then the
        period's column (b), then L's row."""
        nnz, end, on_l = self._relaid, self.end, self._bpos
        it = index_dtype(nnz + 1)
        perm = np.empty(nnz, it)
        if self._code is None:
            in_a = np.ones(end, bool)
            in_a[on_l] = False
            perm[:end][in_a] = np.arange(end - len(on_l), dtype=it)
            perm[on_l] = end - len(on_l) + np.arange(len(on_l), dtype=it)
        else:
            at = 0
            for c in (0, 1, 2):
                on = np.flatnonzero(self._code == c)
                perm[on] = at + np.arange(len(on), dtype=it)
                at += len(on)
        perm[end:] = np.arange(end, nnz, dtype=it)
        return perm

    def value_buffer(self):
        """The array a Jacobian can be assembled into in place (the matrix's own values, in
        the nest's layout), or None (a pattern that cannot write it, or after :meth:`to_aij`)."""
        return self._buf if self._aij is None else None

    def standard_values(self, data):
        """Values in the nest's layout as CSR values of the Jacobian's rows."""
        return data if not self._relaid else data[self._layout()]

    def split_is(self):
        """The nest's index sets of the particle unknowns and of L (this process's rows)."""
        rows, _ = self._nest.getNestISs()
        return rows[0], rows[1]

    def set_values(self, data: np.ndarray) -> None:
        """Set the values: in the nest's layout where the problem's pattern writes it (one
        process, strips), else the CSR values of this process's rows. After :meth:`to_aij`
        the nest's buffer is freed and the values go to the AIJ in CSR order."""
        if self._aij is not None:
            return self._aij.set_values(self.standard_values(data))
        A, b, c, d = self._blocks
        if self._buf is not None:
            if data is not self._buf:        # (else assembled in place)
                self._buf[:] = data
            if self._asplit is None:
                A.stateIncrease()
            else:
                self._asplit.mat.assemble()
        else:
            self._asplit.set_values(data)
        for m, (ptr, cols, pos) in zip((b, c, d), self._border):
            m.setValuesCSR(ptr, cols, data[pos])
            m.assemble()
        self._nest.assemble()
        self._nest.stateIncrease()

    def to_aij(self):
        """Go on with an AIJ of the whole Jacobian (its values set by the next
        :meth:`set_values`); the nest is destroyed."""
        if self._aij is not None:
            return
        PETSc = get_petsc()
        it = PETSc.IntType
        mu, ldof = self.mu, self.ldof
        acols = self._acols
        if acols is None:         # (MPI: the split arrays' off-diagonal columns are PETSc's now)
            acols = self._blocks[0].getValuesCSR()[1].astype(it)
        counts = np.diff(self._aptr.astype(np.int64))
        has_b = np.diff(self._bptr.astype(np.int64)) > 0
        jcount = counts + has_b
        indptr = np.concatenate([[0], np.cumsum(jcount)])
        cols = np.empty(int(indptr[-1]) + (len(self._cpos) + 1 if self.owns_l else 0), it)
        rows = np.repeat(np.arange(mu), counts)
        t = np.arange(len(acols)) - self._aptr.astype(np.int64)[rows]
        cols[indptr[rows] + t] = acols
        cols[indptr[1:][has_b] - 1] = ldof
        if self.owns_l:
            cols[indptr[-1]:] = np.append(self._ccols, ldof)
            indptr = np.append(indptr, len(cols))
        pattern = _CSR(indptr.astype(it), cols, self.n)
        self._aij = PetscMatrix(pattern, comm=self.comm, local_rows=self.local_rows if self.distributed else None)
        self._nest.destroy()
        for m in self._blocks:
            m.destroy()
        self._blocks, self._adata, self._asplit, self._buf = [], None, None, None

    def destroy(self):
        if self._aij is not None:
            self._aij.destroy()
            self._aij = None
        for m in self._blocks:
            m.destroy()
        self._blocks = []
        if self._nest is not None:
            self._nest.destroy()
            self._nest = None
