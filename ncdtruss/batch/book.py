"""A lane's bookkeeping: its records, the attach–detach update and its events, and how it
leaves the batch (finished, or handed to the scalar path)."""
from __future__ import annotations

import numpy as np

from ..dofs import build_dofmap
from ..records import append_row, make_row
from ..state import RunEnded
from .rules import lane_energy, lane_update, top_reaction


class LaneBook:
    """Mixin of :class:`~ncdtruss.batch.scheme.Lane`: records, rules, the end."""

    def record(self, branch, increment, rnd, elastic):
        st = self.st
        if self.control.name == "stress":
            sigma = self.control.sigma(st.load)
            force = sigma * st.period
        else:
            force = top_reaction(self.pairs, self.solve_mask, self.d, self.n, self.c0, self.specimen.top)
            sigma = force / st.period
        u = lane_energy(self.d, self.pairs.d0, self.solve_mask, self.c0)
        row = make_row(self.run, st, branch, increment, rnd, elastic, force, sigma, u,
                       self.solver.dm.n_rattlers, int(self.pairs.bond.sum()))
        if self.run.observers:  # observers read the state's bonds
            st.bonds = self.pairs.bonds()
        append_row(self.run, st, row)

    def update(self) -> bool:
        """The attach–detach rules at the current state; True if the bond set changed."""
        st, pairs = self.st, self.pairs
        state = len(st.records) - 1
        det, lengths, e_det, att, st.blocked = lane_update(
            pairs, self.solve_mask, self.d, self.radius, self.run.detach_strain, self.c0, max(state, 0),
            st.blocked, self.run.reattach)
        st.last_detached = len(det) > 0
        if not (len(det) or len(att)):
            return False
        if st.new_avalanche:
            st.avalanche += 1
            st.new_avalanche = False
        st.detachments += len(det)
        st.attachments += len(att)
        st.e_det += e_det
        for kind, idx, d, d0 in ((0, det, lengths, pairs.d0[det]), (1, att, pairs.d0[att], pairs.d0[att])):
            if len(idx):
                m = len(idx)
                st.events.append((np.full(m, state), np.full(m, st.load), np.full(m, kind, int), pairs.i[idx],
                                  pairs.j[idx], pairs.s[idx], d.copy(), d0.copy(), np.full(m, st.avalanche)))
        if self.run.observers:  # (the detached bonds keep their rest lengths, lane_update does not touch them)
            if len(det):
                st.detached_since.append(self._bonds_of(det))
            if len(att):
                st.attached_since.append(self._bonds_of(att))
        self.refresh = True
        self.prev = None
        if self._dofs_may_change(det, att):
            self.build()          # a particle became a rattler or joined again: a new DOF map
            self.q = self.unknowns()
        else:
            self._masks()
        return True

    def _bonds_of(self, idx):
        from ..bonds import Bonds

        p = self.pairs
        return Bonds(p.i[idx], p.j[idx], p.s[idx], p.d0[idx].copy(), p.born[idx].copy())

    def _dofs_may_change(self, det, att) -> bool:
        """Whether the DOF map (which particles are in the solve) may differ after these
        events: built again only then. An attachment to a particle out of the solve may
        bring it back; a detachment can only loosen its two particles, so their own
        rigidity (as build_dofmap tests it) decides, and a particle left with three
        bonds or fewer (a cluster may come loose) has the whole map checked."""
        act = self.solver.dm.active
        p = self.pairs
        if len(att) and not (act[p.i[att]] & act[p.j[att]]).all():
            return True
        if not len(det):
            return False
        ends = np.unique(np.concatenate([p.i[det], p.j[det]]))
        solve = p.bond & self.solver.in_pattern
        deg = np.bincount(np.concatenate([p.i[solve], p.j[solve]]), minlength=self.specimen.n)
        if (deg[ends] <= 3).any():
            dm = build_dofmap(self.specimen, self.st.x, self.st.period, p.bonds(), c0=self.c0,
                              control=self.control.name)
            return not (np.array_equal(dm.active, act) and np.array_equal(dm.free_flat, self.solver.dm.free_flat))
        return False

    # -- the end -------------------------------------------------------------------------
    def finish(self, outcome, reason):
        st = self.st
        st.outcome, st.reason = outcome, reason
        st.bonds = self.pairs.bonds()
        self.done = True
        self.solver.destroy()

    def sync(self):
        """The state as the scalar path keeps it (bonds as arrays; no live topology)."""
        st = self.st
        st.bonds = self.pairs.bonds()
        st.topology_x = None
        return st

    def fail(self, error: RunEnded):
        self.finish(error.outcome, error.reason)
