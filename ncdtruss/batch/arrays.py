"""The lanes of a batch as concatenated arrays, and the kernels over all of them at once.

Every array over pairs (or particles, or unknowns) of all lanes is the lanes' arrays one
after the other; ``pair_lane`` and the offsets say which lane a row belongs to. One
numpy call then evaluates the bond geometry, the residual, the event functions and the
energies of every specimen of the batch, so the Python cost of a step is shared by the
batch (the element kernels are those of :mod:`ncdtruss.element`).
"""
from __future__ import annotations

import numpy as np

from .._petsc import event
from .lane import moved_past_skin
from ..element import axial_force, geometry_gathered, stiffness_components


def _offsets(sizes):
    return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)


class BatchArrays:
    """Concatenation of the lanes' pair sets and DOF maps (rebuilt when a lane's changes)."""

    def __init__(self, lanes):
        self.lanes = lanes
        B = len(lanes)
        self.po = _offsets([ln.specimen.n for ln in lanes])           # particle offsets
        self.pa = _offsets([len(ln.pairs) for ln in lanes])           # pair offsets
        self.do = _offsets([ln.solver.ndof for ln in lanes])          # unknown offsets
        lane_of = np.repeat(np.arange(B), np.diff(self.pa))
        self.pair_lane = lane_of
        cat = np.concatenate
        self.pi = cat([ln.pairs.i + self.po[k] for k, ln in enumerate(lanes)])
        self.pj = cat([ln.pairs.j + self.po[k] for k, ln in enumerate(lanes)])
        self.ps = cat([ln.pairs.s for ln in lanes]).astype(float)
        self.flat = (2 * self.pi, 2 * self.pi + 1, 2 * self.pj, 2 * self.pj + 1)   # (geometry's gathers)
        self.c0 = np.array([ln.c0 for ln in lanes])
        edof = [ln.solver.edof + np.where(ln.solver.edof >= 0, self.do[k], 0) for k, ln in enumerate(lanes)]
        e = cat(edof) if edof else np.zeros((0, 5), np.int64)
        self.nq = int(self.do[-1])
        # the unknown of each element entry, column by column, fixed ones to a spare bin nq; of
        # the period's column only the seam pairs' entries (the others carry s fx = 0)
        P = len(self.pi)
        self.seam = np.flatnonzero(self.ps != 0)
        self.seam_s = self.ps[self.seam]
        self.seam_lane = lane_of[self.seam]
        dofs = np.where(e >= 0, e, self.nq).T
        self.res_dofs = np.concatenate([dofs[:4].reshape(-1), dofs[4, self.seam]])
        self.res_w = np.empty(4 * P + len(self.seam))
        # unknowns -> positions: particle unknowns and the period
        self.fx_dof = cat([self.do[k] + np.arange(len(ln.solver.dm.free_flat)) for k, ln in enumerate(lanes)])
        self.fx_flat = cat([ln.solver.dm.free_flat + 2 * self.po[k] for k, ln in enumerate(lanes)])
        self.ldof = np.array([self.do[k] + ln.solver.dm.ldof if ln.solver.dm.ldof >= 0 else -1
                              for k, ln in enumerate(lanes)], np.int64)
        # the dead load F = sigma L on the top row's y (stress control)
        self.load_dof = cat([ln.solver.load_dofs + self.do[k] if ln.control.name == "stress" else
                             np.zeros(0, np.int64) for k, ln in enumerate(lanes)])
        self.load_lane = cat([np.full(len(ln.solver.load_dofs), k) if ln.control.name == "stress" else
                              np.zeros(0, np.int64) for k, ln in enumerate(lanes)])
        self.ntop = np.array([len(ln.specimen.top) for ln in lanes], float)
        self.nonempty = np.flatnonzero(np.diff(self.pa) > 0)
        self.detach_strain = np.array([ln.run.detach_strain for ln in lanes])
        # per pair: c0, S and R of its lane (one number when all lanes share it)
        self.pair_c0 = self._per_pair(self.c0)
        self.pair_S = self._per_pair(self.detach_strain)
        self.pair_R = self._per_pair(np.array([ln.radius for ln in lanes]))
        self._share(lanes)

    def _per_pair(self, values):
        """``values`` (B,) of the lanes as a value per pair (P,), or the one value they share."""
        if len(values) and (values == values[0]).all():
            return values[0]
        return values.take(self.pair_lane)

    def _share(self, lanes):
        """The lanes' state arrays become views into concatenated ones (their pair flags and
        rest lengths, masks, iterates, fixed coordinates), so that a lane's updates are the
        batch's without copying per iteration."""
        for name, get, put in (
                ("q", lambda ln: ln.qi, lambda ln, v: setattr(ln, "qi", v)),
                ("base_x", lambda ln: ln.solver_base_x, lambda ln, v: setattr(ln, "solver_base_x", v)),
                ("d0", lambda ln: ln.pairs.d0, lambda ln, v: setattr(ln.pairs, "d0", v)),
                ("bond", lambda ln: ln.pairs.bond, lambda ln, v: setattr(ln.pairs, "bond", v)),
                ("solve", lambda ln: ln.solve_mask, lambda ln, v: setattr(ln, "solve_mask", v)),
                ("blocked", lambda ln: ln.blocked_mask, lambda ln, v: setattr(ln, "blocked_mask", v))):
            parts = [get(ln) for ln in lanes]
            whole = np.concatenate(parts) if parts else np.zeros(0)
            setattr(self, name, whole)
            at = 0
            for ln, p in zip(lanes, parts):
                put(ln, whole[at:at + len(p)])
                at += len(p)
        self.base_period = np.array([ln.solver_base_period for ln in lanes])
        self.sigma = np.array([ln.sigma for ln in lanes])
        # each lane's Newton iteration (the lanes' own copies are kept while they are out
        # of an epoch: see Engine._epoch)
        self.its = np.array([ln.its for ln in lanes], np.int64)
        self.r0 = np.array([ln.r0 for ln in lanes], float)
        self.rprev = np.array([ln.rprev for ln in lanes], float)
        self.small = np.array([ln.small_step for ln in lanes], bool)
        self.atol = np.array([ln.atol for ln in lanes], float)
        self.floor = np.array([ln.floor for ln in lanes], float)
        # right-hand sides and solutions of every lane's linear solve, bound to its PETSc vectors
        self.rhs = np.zeros(self.nq)
        self.sol = np.zeros(self.nq)
        for k, ln in enumerate(lanes):
            ln.solver.bind(self.rhs[self.do[k]:self.do[k + 1]], self.sol[self.do[k]:self.do[k + 1]])
        self.dof_lane = np.repeat(np.arange(len(lanes)), np.diff(self.do))
        self.dof_nonempty = np.flatnonzero(np.diff(self.do) > 0)
        self.dof_nonempty_at = self.do[self.dof_nonempty]      # (where dof_sum's sums start)
        # where each lane's pair set was made (PairSet.stale)
        self.x_ref = np.concatenate([ln.pairs.x_ref for ln in lanes]) if lanes else np.zeros((0, 2))
        self.period_ref = np.array([ln.pairs.period_ref for ln in lanes])
        self.skin = np.array([ln.pairs.skin for ln in lanes])
        self.outer = np.array([ln.pairs.radius + ln.pairs.skin for ln in lanes])
        # (the affine part of the motion since the pair set: lane.affine_split's terms for all lanes)
        self.particle_lane = np.repeat(np.arange(len(lanes)), np.diff(self.po))
        top_at = np.concatenate([ln.specimen.top + self.po[k] for k, ln in enumerate(lanes)]).astype(np.int64)
        self.top_y = 2 * top_at + 1
        self.to = _offsets([len(ln.specimen.top) for ln in lanes])
        self.y_base = np.array([ln.pairs.x_ref[ln.specimen.bottom[0], 1] for ln in lanes])
        self.origin = np.zeros_like(self.x_ref)     # (0, y of the lane's first bottom particle)
        self.origin[:, 1] = self.y_base.take(self.particle_lane)
        self.x_ref_o = self.x_ref - self.origin
        self.h_ref = self.lane_mean(self.x_ref[:, 1].take(top_at)) - self.y_base
        self.particle_nonempty = np.flatnonzero(np.diff(self.po) > 0)

    def save_lanes(self):
        """Copy each lane's Newton counters back to it (before the batch is rebuilt)."""
        for k, ln in enumerate(self.lanes):
            if ln.epoch is self:
                ln.its, ln.r0, ln.rprev = int(self.its[k]), float(self.r0[k]), float(self.rprev[k])
                ln.small_step = bool(self.small[k])

    # -- state -------------------------------------------------------------------------
    def positions(self, q, base_x, base_period):
        """(x of every particle (N, 2), L of every lane (B,)) from the unknowns q and the
        lanes' fixed coordinates ``base_x`` (N, 2) and periods (for a lane without L)."""
        x = base_x.copy()
        x.reshape(-1)[self.fx_flat] = q[self.fx_dof]
        if len(self.ldof) == 1:                 # (one lane)
            k = int(self.ldof[0])
            return x, (q[k:k + 1].copy() if k >= 0 else base_period.copy())
        period = np.where(self.ldof >= 0, q[np.maximum(self.ldof, 0)], base_period)
        return x, period

    def geometry(self, x, period):
        """Lengths d (P,) and unit vector components nx, ny (P,) of every pair (the
        numbers of :func:`~ncdtruss.element.geometry_gathered`; the period term is
        added to the seam pairs only, the others' is 0)."""
        per = period[0] if len(self.lanes) == 1 else period.take(self.seam_lane)
        return geometry_gathered(x.reshape(-1), per, self.flat, None, seam=(self.seam, self.seam_s))

    def lane_max(self, values):
        """The largest of ``values`` (P,) over each lane's pairs (−inf for a lane without)."""
        out = np.full(len(self.lanes), -np.inf)
        if len(values):
            out[self.nonempty] = np.maximum.reduceat(values, self.pa[self.nonempty])
        return out

    def stale(self, x, period):
        """(B,) bool: the lane's particles moved so far from where its pair set was made
        that a pair outside the set could have come within R (PairSet.stale, for all)."""
        a = np.empty((len(self.lanes), 2))          # each lane's affine stretch (L/L_ref, H/H_ref)
        np.divide(period, self.period_ref, out=a[:, 0])
        a[:, 1] = (self.lane_mean(x.reshape(-1).take(self.top_y)) - self.y_base) / self.h_ref
        w = x - self.origin                         # the non-affine displacement
        w -= (a[0] if len(a) == 1 else a.take(self.particle_lane, axis=0)) * self.x_ref_o
        w *= w
        m2 = w[:, 0] + w[:, 1]
        moved = np.zeros(len(self.lanes))
        ne = self.particle_nonempty
        if len(ne):
            moved[ne] = np.sqrt(np.maximum.reduceat(m2, self.po[ne]))
        return moved_past_skin(moved, 1.0 - a.min(axis=1), self.outer, self.skin)

    def lane_mean(self, values):
        """The mean of ``values`` over each lane's top row (``values`` in the order of ``top_y``)."""
        return np.add.reduceat(values, self.to[:-1]) / np.diff(self.to)

    def dof_sum(self, values):
        """The sum of ``values`` (nq,) over each lane's unknowns (0 for a lane without)."""
        out = np.zeros(len(self.lanes))
        if len(self.dof_nonempty):
            out[self.dof_nonempty] = np.add.reduceat(values, self.dof_nonempty_at)
        return out

    def event_values(self, d, d0, solve, bond, blocked):
        """Every lane's event value (B,): max over its bonds in the solve of strain − S and
        over its non-bonded, not blocked pairs of (R − d)/R (:func:`~ncdtruss.batch.rules.event_values`)."""
        with event("events"):
            e = np.where(solve, (d - d0) / d0 - self.pair_S,
                         np.where(~bond & ~blocked, (self.pair_R - d) / self.pair_R, -np.inf))
            return self.lane_max(e)

    # -- kernels --------------------------------------------------------------------------
    def residual(self, d, nx, ny, d0, solve, period, sigma):
        """R (nq,) of every lane: the internal forces of the bonds in the solve (``solve``
        mask over pairs) minus the dead load σ L / n_top on the top rows (stress lanes)."""
        with event("kernels"):
            f = np.where(solve, axial_force(d, d0, self.pair_c0), 0.0)
            P, w = len(f), self.res_w                # w = (-fx, -fy, fx, fy, s fx of the seam pairs)
            fx = np.multiply(f, nx, out=w[2 * P:3 * P])
            np.multiply(f, ny, out=w[3 * P:4 * P])
            np.negative(w[2 * P:4 * P], out=w[:2 * P])
            np.multiply(self.seam_s, fx.take(self.seam), out=w[4 * P:])
            R = np.bincount(self.res_dofs, weights=w, minlength=self.nq + 1)[: self.nq]
            if len(self.load_dof):
                k = self.load_lane
                R[self.load_dof] -= sigma[k] * period[k] / self.ntop[k]
        return R

    def jacobian(self, lane, solver, d, nx, ny, d0, solve, sigma):
        """CSR values of ``lane``'s Jacobian (its ``solver.pattern``) at the pair geometry
        d, n (all lanes' arrays) and load σ: element tangents of the pattern's pairs,
        zero where the pair is not a bond in the solve, and the load coupling −σ/n_top.
        The tangents are made entry by entry from the three stiffness components of
        each bond (the same numbers as :func:`~ncdtruss.element.element_tangents`)."""
        with event("kernels"):
            pp = self.pa[lane] + solver.pp
            on = solve.take(pp)            # the bonds in the solve (the other pairs' entries are zeros)
            dd, dd0 = d.take(pp), d0.take(pp)
            c0 = self.c0[lane]
            k = np.empty((len(pp), 7))             # (k, -k, 0): solver.take7 picks each entry's value
            for c, kc in enumerate(stiffness_components(nx.take(pp), ny.take(pp), dd, dd0, axial_force(dd, dd0, c0),
                                                        c0)):
                k[:, c] = np.where(on, kc, 0.0)
            np.negative(k[:, :3], out=k[:, 3:6])
            k[:, 6] = 0.0
        with event("assembly"):
            extra = None
            if len(solver.pattern.extra_slot):
                extra = np.full(len(solver.pattern.extra_slot), -sigma / solver.ntop)
            return solver.pattern.assemble(k.reshape(-1).take(solver.take7), extra)
