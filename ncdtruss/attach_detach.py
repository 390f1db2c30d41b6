"""The attach–detach update (paper section 2.3 and 3.2, eq 14–18; docs/model.md §8).

After a converged equilibrium, with positions held fixed:

* detach (eq 14–15): a bond whose strain (d − d0)/d0 exceeds S is removed;
* attach (eq 16, 18): a non-bonded pair (any periodic image) with d ≤ R gets a bond
  with d0 = d (zero strain, no energy added).

Both tests use the bond set from *before* the update (eq 17): a pair detached in this
update cannot re-attach in the same update. Read literally, it re-attaches at the
next update if still within R, with its stretched length as d0 (a slip); that is the
default, ``reattach="immediate"``. ``reattach="after_leaving"`` lets a detached pair
re-attach only after it has been seen outside R at an update.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bonds import Bonds, bond_lengths, pair_keys, pairs_within
from .element import energy



@dataclass
class Update:
    bonds: Bonds           # the bond set after the update
    detached: Bonds        # removed bonds (with their rest length)
    detached_length: np.ndarray   # their length d at detachment
    detached_energy: float        # their elastic energy at detachment (E_det increment)
    attached: Bonds        # new bonds (d0 = d)
    blocked: np.ndarray    # sorted keys of pairs barred from re-attaching
    kept: np.ndarray = None  # (b,) bool: the bonds of before that stay (in front of ``bonds``)

    @property
    def changed(self) -> bool:
        return len(self.detached) > 0 or len(self.attached) > 0


def update(x, period, bonds: Bonds, active_bonds, radius, detach_strain, c0=1.0,
           state_index=0, blocked=None, reattach="immediate", candidates=None) -> Update:
    """Apply the detachment and attachment rules at positions ``x`` (n, 2), period L.

    active_bonds : (b,) bool, bonds in the solve; inactive ones (rattlers) are not
                   tested for detachment and their rest length follows their length.
    blocked      : sorted int64 keys of pairs not allowed to attach (reattach rule).
    candidates   : a :class:`~ncdtruss.bonds.VerletList` of the radius (same answer as
                   a fresh search, without one per update); None: search.
    """
    n = len(x)
    blocked = np.zeros(0, np.int64) if blocked is None else blocked
    # the pairs within R first: the search's transients are not beside the bonds' arrays
    if candidates is not None:
        ci, cj, cs, cd = candidates.pairs_within(x, period)
    else:
        ci, cj, cs, cd = pairs_within(x, period, radius)
    d = bond_lengths(x, period, bonds.i, bonds.j, bonds.shift)
    strain = (d - bonds.d0) / bonds.d0
    detach = active_bonds & (strain > detach_strain)
    del strain
    detached = bonds.take(detach)
    e_det = float(energy(d[detach], bonds.d0[detach], c0).sum())

    old_keys = np.sort(bonds.keys(n))
    cand_keys = pair_keys(ci, cj, cs, n)
    new = ~_sorted_isin(cand_keys, old_keys)
    del old_keys
    if reattach == "after_leaving" and len(blocked):
        blocked = blocked[np.isin(blocked, cand_keys)]      # pairs seen outside R leave the list
        new &= ~np.isin(cand_keys, blocked)
    attached = Bonds(ci[new], cj[new], cs[new], cd[new].copy(),
                     np.full(int(new.sum()), state_index, np.int64))
    if reattach == "after_leaving" and len(detached):
        blocked = np.union1d(blocked, detached.keys(n))

    keep = ~detach
    inactive = ~active_bonds[keep]
    if not (len(detached) or len(attached) or inactive.any()):
        return Update(bonds, detached, d[detach], e_det, attached, blocked, keep)   # (no copy of the same bonds)
    kept = bonds.take(keep)
    # rattler bonds follow their particles without strain
    if inactive.any():
        kept.d0[inactive] = d[keep][inactive]
    return Update(kept.concat(attached), detached, d[detach], e_det, attached, blocked, keep)


def _sorted_isin(keys, sorted_keys) -> np.ndarray:
    """np.isin(keys, sorted_keys) for a sorted ``sorted_keys``, by binary search: no sort
    of both together (~260 B per particle at the update's peak at 300^2)."""
    if not len(sorted_keys):
        return np.zeros(len(keys), bool)
    at = np.searchsorted(sorted_keys, keys)
    np.minimum(at, len(sorted_keys) - 1, out=at)
    return sorted_keys[at] == keys
