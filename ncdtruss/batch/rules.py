"""The attach–detach update and the records of a lane, from its pair set and geometry.

The same rules as :mod:`ncdtruss.attach_detach` (detach a bond in the solve whose strain
exceeds S; attach a non-bonded pair within R with d0 = d; both tested on the bond set
from before the update; the after_leaving variant's block list; the rest lengths of
rattler bonds follow their lengths), on the lane's pair flags instead of bond arrays.
"""
from __future__ import annotations

import numpy as np

from ..element import energy


def lane_update(pairs, solve, d, radius, detach_strain, c0, state_index, blocked, reattach):
    """Apply the rules to a lane's pairs at bond lengths ``d``; returns (detached pair
    indices, their lengths, their energy, attached pair indices, the new block list).
    ``solve``: (p,) the pairs whose bond is in the solve (rattler bonds are not)."""
    bond = pairs.bond
    strain = (d - pairs.d0) / pairs.d0
    detach = np.flatnonzero(solve & (strain > detach_strain))
    e_det = float(energy(d[detach], pairs.d0[detach], c0).sum())
    within = d <= radius
    new = within & ~bond
    if reattach == "after_leaving" and len(blocked):
        blocked = blocked[np.isin(blocked, pairs.key[within])]   # pairs seen outside R leave the list
        new &= ~np.isin(pairs.key, blocked)
    attach = np.flatnonzero(new)
    if reattach == "after_leaving" and len(detach):
        blocked = np.union1d(blocked, pairs.key[detach])
    lengths = d[detach].copy()
    follow = bond & ~solve                                        # rattler bonds follow without strain
    pairs.d0[follow] = d[follow]
    bond[detach] = False
    bond[attach] = True
    pairs.d0[attach] = d[attach]
    pairs.born[attach] = state_index
    pairs.made[attach] = state_index + 1        # (their place in the scalar bond order: PairSet)
    pairs.rank[attach] = pairs.key[attach]
    return detach, lengths, e_det, attach, blocked


def lane_energy(d, d0, solve_idx, c0) -> float:
    """U (c0 ax) of the bonds in the solve (``solve_idx``: their pair indices): the sum of
    :func:`~ncdtruss.element.energy`, the same operations in place (bit for bit)."""
    dd0 = d0.take(solve_idx)
    e = d.take(solve_idx)
    e -= dd0
    np.square(e, out=e)
    e *= 0.5 * c0
    e /= dd0
    return float(e.sum())


def top_reaction(pairs, solve, d, nx, ny, c0, top) -> float:
    """Σ over the top row of the y internal force (c0): the reaction under strain control
    (the force of a bond in tension pulls I towards J: −f n_y on I, +f n_y on J). Only
    the pairs with an end on the top row are summed (``pairs.near_top``, kept with the
    pair set), in the order of all pairs, so each particle's sum is the same."""
    if pairs.near_top is None:
        on_top = np.zeros(len(pairs.x_ref), bool)
        on_top[top] = True
        pairs.near_top = np.flatnonzero(on_top[pairs.i] | on_top[pairs.j])
    b = pairs.near_top[solve[pairs.near_top]]
    i, j, d0 = pairs.i[b], pairs.j[b], pairs.d0[b]
    fy = c0 * (d[b] - d0) / d0 * ny[b]
    on = np.bincount(np.concatenate([i, j]), weights=np.concatenate([-fy, fy]), minlength=len(pairs.x_ref))
    return float(on[top].sum())


def event_values(pairs, solve, d, radius, detach_strain, blocked_mask) -> float:
    """The lane's event value: max over the bonds in the solve of strain − S and over the
    non-bonded, not blocked pairs of (R − d)/R (negative: no event due)."""
    g = -np.inf
    if solve.any():
        g = float(np.max((d[solve] - pairs.d0[solve]) / pairs.d0[solve])) - detach_strain
    cand = ~pairs.bond & ~blocked_mask
    if cand.any():
        g = max(g, float(np.max((radius - d[cand]) / radius)))
    return g
