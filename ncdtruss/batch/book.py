"""A lane's bookkeeping: its records, the attach–detach update and its events, and how it
leaves the batch (finished, or handed to the scalar path)."""
from __future__ import annotations

import numpy as np

from ..dofs import build_dofmap, components, rigid_at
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
            force = top_reaction(self.pairs, self.solve_mask, self.d, self.nx, self.ny, self.c0, self.specimen.top)
            sigma = force / st.period
        u = lane_energy(self.d, self.pairs.d0, self.solve_idx, self.c0)
        row = make_row(self.run, st, branch, increment, rnd, elastic, force, sigma, u,
                       self.solver.n_rattlers, self.nbonds)
        if self.run.observers:  # observers read the state's bonds (in the scalar path's order)
            st.bonds = self.pairs.scalar_bonds()
        append_row(self.run, st, row)

    def update(self) -> bool:
        """The attach–detach rules at the current state; True if the bond set changed.
        With no event due (g < 0), no rattler bond (whose rest length follows) and no
        blocked pair (which may leave the block list), the rules change nothing: skipped."""
        st, pairs = self.st, self.pairs
        if self.g < 0.0 and not len(st.blocked) and not self.rattler_bonds:
            st.last_detached = False
            return False
        state = len(st.records) - 1
        det, lengths, e_det, att, st.blocked = lane_update(
            pairs, self.solve_mask, self.d, self.radius, self.run.detach_strain, self.c0, max(state, 0),
            st.blocked, self.run.reattach)
        st.last_detached = len(det) > 0
        if not (len(det) or len(att)):
            return False
        if len(det) > 1:      # logged in the scalar path's bond order (the attached are in it: key order)
            o = pairs.scalar_order(det)
            det, lengths = det[o], lengths[o]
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
        self.run.budget.check(st)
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
        bring it back; a detachment can only loosen its two particles and cut a cluster
        loose: if both are still held (build_dofmap's rigidity test) and every particle
        in the solve still has a path to the bottom, the map is the same; else it is built
        again and compared (a rattler's loss can loosen its neighbours)."""
        act = self.solver.dm.active
        p = self.pairs
        if len(att) and not (act[p.i[att]] & act[p.j[att]]).all():
            return True
        if not len(det):
            return False
        solve = self.solve_after_update()
        ends = np.unique(np.concatenate([p.i[det], p.j[det]]))
        at_end = np.zeros(self.specimen.n, bool)
        at_end[ends] = True
        near = np.flatnonzero(solve & (at_end[p.i] | at_end[p.j]))     # the bonds that hold the ends
        ni, nj = p.i[near], p.j[near]
        w = self.c0 / p.d0[near]
        nx, ny = self.nx[near], self.ny[near]
        ok = rigid_at(ends, ni, nj, w * nx * nx, w * nx * ny, w * ny * ny, self.fix_y)
        if ok.all() and (_still_joined(p.i[det], p.j[det], ni, nj)
                         or self._grounded(p.i[solve], p.j[solve], act)):
            return False
        dm = build_dofmap(self.specimen, self.st.x, self.st.period, p.bonds(), c0=self.c0, control=self.control.name)
        return not (np.array_equal(dm.active, act) and np.array_equal(dm.free_flat, self.solver.dm.free_flat))

    def _grounded(self, i, j, active) -> bool:
        """Every particle in the solve still has a bond path (bonds i, j) to the bottom row."""
        label = components(self.specimen.n, i, j)
        bottom = self.specimen.bottom
        grounded = np.zeros(self.specimen.n, bool)
        grounded[label[bottom[active[bottom]]]] = True
        return bool(grounded[label[active]].all())

    def solve_after_update(self):
        return self.pairs.bond & self.solver.in_pattern

    # -- the end -------------------------------------------------------------------------
    def finish(self, outcome, reason):
        st = self.st
        st.outcome, st.reason = outcome, reason
        st.bonds = self.pairs.scalar_bonds()          # (the final bonds as the scalar path has them)
        self.done = True
        self.solver.destroy()

    def sync(self):
        """The state as the scalar path keeps it (bonds as arrays, in its order; no live
        topology)."""
        st = self.st
        st.bonds = self.pairs.scalar_bonds()
        st.topology_x = None
        return st

    def fail(self, error: RunEnded):
        self.finish(error.outcome, error.reason)


def _still_joined(a, b, i, j) -> bool:
    """Each detached pair (a, b) still has a common neighbour over the bonds (i, j) (the
    bonds at the pairs' ends are enough): the graph stays connected (a cheap test that
    holds in a dense network)."""
    seen = np.zeros(max(int(i.max(initial=-1)), int(j.max(initial=-1)), int(a.max()), int(b.max())) + 1, bool)
    for p, q in zip(a.tolist(), b.tolist()):
        seen[:] = False                      # the neighbours of p (a mask: np.isin costs more here)
        seen[j[i == p]] = True
        seen[i[j == p]] = True
        if not (seen[j[i == q]].any() or seen[i[j == q]].any()):
            return False
    return True
