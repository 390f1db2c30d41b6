#!/usr/bin/env python
"""A plain numpy/scipy implementation of the NCD truss model: the speed baseline.

The project's goal is >= 20x faster per specimen than "a plain numpy/scipy
implementation of the same model (straightforward scipy.sparse + spsolve, the same
model and rules), relaxed scheme, 100 increments per branch". This file is that
implementation, written independently of ``ncdtruss`` (nothing of the model is
imported from it; it is imported only by ``--compare``), so that agreement between the
two is a real check of both. It follows the model of docs/model.md:

* specimen: nx x ny cells, particle p = j nx + i at x = (i + 1/2 + lam (xi - 1/2)) ax,
  y likewise with eta; ``rng = default_rng(seed)``, xi for all cells, then eta; a
  hard-core exclusion (the larger index of every pair closer than ``min_distance``
  min(ax, ay) redraws xi, then eta, from the same stream, until no such pair is left);
* periodic in x with period L (an unknown, dU/dL = 0: no net horizontal force across
  the seam); bonds are the pairs within R = C sqrt(ax^2 + ay^2) (minimum image, a
  periodic k-d tree), rest length = initial length, f = c0 (d - d0)/d0;
* bottom row y fixed, bottom-left particle x fixed too; stress control: the total
  vertical force F = sigma L shared equally by the top-row particles;
* history 0 -> sigma_c -> 0, ``increments`` per branch, each branch ending exactly on
  its target; after each converged equilibrium the attach-detach update with positions
  fixed (detach strain > S, attach non-bonded pairs within R with d0 = d, both tested
  against the bond set from before the update; a pair detached now may re-attach at the
  next update: the literal "immediate" reading);
* relaxed scheme: after an update that detached something, re-solve at the same load
  and update again until nothing detaches;
* Newton: full Newton steps (no line search), exact tangent (material + geometric
  stiffness, eq 19, the period's row and column, the load coupling -sigma/n_top in the
  top rows' L column), COO -> CSR assembly, ``scipy.sparse.linalg.spsolve`` (SuperLU);
  converged when |R|_2 <= 1e-10 |R0|_2 or <= 1e-12 c0; at most 50 iterations.

Rattlers and floppy modes, the straightforward way: a particle with no bond is taken
out of the solve (it keeps its position until a pair comes within R again); anything
else (a particle held by a single bond, collinear bonds, a loose cluster) stays in, and
a singular factorization or a Newton that does not converge ends the specimen with the
outcome ``singular`` / ``newton_failure`` (reported, not hidden). The run counts, per
state, the particles in the solve whose free directions are not held by the material
stiffness of their bonds (``weak`` column: what ncdtruss calls rattlers and takes out).
There is no step-halving or descent ladder; |eps22| > 0.1 ends the run as ``runaway``.

Command line::

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/baseline_scipy.py --specimens 5
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/baseline_scipy.py --specimens 5 --compare

runs specimens k = 0..K-1 of the default ensemble (``SeedSequence(seed, spawn_key=(k,))``,
as ``ncdtruss.runner.specimen_seed``), prints the median time per specimen over
``--repeats`` and the results; ``--compare`` also runs ``ncdtruss.run`` on the same
specimens in the same process (relaxed, 100 increments, specimen.index = k) and prints
both side by side, their differences, both times and the ratio. Times on a shared
machine are noisy: re-measure on a quiet one.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
import scipy.sparse as sps  # noqa: E402
from scipy.sparse.linalg import MatrixRankWarning, spsolve  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

# defaults of the model (docs/model.md §17)
DISORDER = 0.5
CONNECTIVITY = 1.1
DETACH_STRAIN = 0.005
SIGMA_C = -0.015          # in c0/ax
INCREMENTS = 100
MIN_DISTANCE = 1e-3       # in units of min(ax, ay)
RUNAWAY_STRAIN = 0.1
NEWTON_RTOL = 1e-10
NEWTON_ATOL = 1e-12       # times c0
NEWTON_MAX_IT = 50
MAX_ROUNDS = 10000


class SpecimenFailed(Exception):
    """The run cannot go on: ``outcome`` names why."""

    def __init__(self, outcome, reason):
        super().__init__(reason)
        self.outcome = outcome
        self.reason = reason


# ---------------------------------------------------------------------------
# geometry
# ---------------------------------------------------------------------------
def periodic_pairs(pos, period, radius):
    """Pairs (i < j, s) whose nearest image is within ``radius``: the image of j shifted
    by s*period in x. Returns (i, j, s, d). A cKDTree periodic in x; y is given a box
    large enough never to wrap."""
    xw = np.mod(pos[:, 0], period)
    xw[xw >= period] = 0.0
    y = pos[:, 1] - pos[:, 1].min()
    tree = cKDTree(np.column_stack([xw, y]), boxsize=[period, y.max() + 2.0 * radius + 1.0])
    p = tree.query_pairs(radius * (1.0 + 1e-9), output_type="ndarray")
    if len(p) == 0:
        e = np.zeros(0, np.int64)
        return e, e, e, np.zeros(0)
    i = p.min(axis=1).astype(np.int64)
    j = p.max(axis=1).astype(np.int64)
    s = -np.rint((pos[j, 0] - pos[i, 0]) / period).astype(np.int64)
    r = pos[j] - pos[i]
    r[:, 0] += s * period
    d = np.hypot(r[:, 0], r[:, 1])
    keep = d <= radius
    return i[keep], j[keep], s[keep], d[keep]


def generate(nx, ny, disorder=DISORDER, seed=0, ax=1.0, ay=1.0, min_distance=MIN_DISTANCE):
    """Particle positions (n, 2), p = j nx + i. ``seed``: int or SeedSequence.
    ``min_distance`` in units of min(ax, ay)."""
    rng = np.random.default_rng(seed)
    n = nx * ny
    j, i = np.divmod(np.arange(n), nx)
    xi = rng.random(n)
    eta = rng.random(n)
    pos = np.column_stack([(i + 0.5 + disorder * (xi - 0.5)) * ax,
                           (j + 0.5 + disorder * (eta - 0.5)) * ay])
    dmin = min_distance * min(ax, ay)
    if dmin > 0 and disorder > 0:
        for _ in range(1000):
            a, b, _s, d = periodic_pairs(pos, nx * ax, dmin)
            close = d < dmin
            if not close.any():
                break
            k = np.unique(b[close])          # the later particle of each close pair
            pos[k, 0] = (i[k] + 0.5 + disorder * (rng.random(len(k)) - 0.5)) * ax
            pos[k, 1] = (j[k] + 0.5 + disorder * (rng.random(len(k)) - 0.5)) * ay
        else:
            raise ValueError(f"no arrangement with all pairs farther apart than {dmin}")
    return pos


# ---------------------------------------------------------------------------
# the truss
# ---------------------------------------------------------------------------
class Truss:
    """Positions, period, bond set and the equilibrium solve of one specimen.

    Unknowns z = (x0, y0, x1, y1, ..., L), 2n + 1 of them; ``free`` are those in the
    solve (not prescribed, not of a particle without bonds).
    """

    def __init__(self, positions, nx, ny, ax=1.0, ay=1.0, c0=1.0, connectivity=CONNECTIVITY):
        self.n = n = nx * ny
        assert positions.shape == (n, 2)
        self.nx, self.ny, self.ax, self.ay, self.c0 = nx, ny, ax, ay, c0
        self.x = np.array(positions, dtype=float)
        self.L0 = self.L = nx * ax
        self.R = connectivity * math.hypot(ax, ay)
        if not self.R < self.L0 / 2:
            raise ValueError(f"R = {self.R} must be below L/2 = {self.L0 / 2}: more cells in x")
        self.bottom = np.arange(nx)
        self.top = np.arange((ny - 1) * nx, n)
        self.ntop = len(self.top)
        bi, bj, bs, d = periodic_pairs(self.x, self.L, self.R)
        self.bi, self.bj, self.bs, self.d0 = bi, bj, bs, d.copy()
        self.H0 = self.height()
        self.topology_changed()

    # -- bookkeeping ------------------------------------------------------------
    def height(self):
        return float(self.x[self.top, 1].mean() - self.x[self.bottom, 1].mean())

    def keys(self, i, j, s):
        return (i * self.n + j) * 3 + (s + 1)

    def topology_changed(self):
        """The DOF map and the element DOF table for the current bond set."""
        n = self.n
        nb = np.bincount(np.concatenate([self.bi, self.bj]), minlength=n)
        self.removed = nb == 0                         # no bond: out of the solve
        if self.removed[self.top].any():
            p = int(self.top[self.removed[self.top]][0])
            raise SpecimenFailed("separation", f"top-row particle {p} has no bond left")
        fixed = np.zeros(2 * n + 2, bool)
        fixed[2 * self.bottom + 1] = True              # bottom row: u_y = 0
        fixed[0] = True                                # bottom-left particle: u_x = 0
        fixed[0:2 * n:2] |= self.removed
        fixed[1:2 * n:2] |= self.removed
        fixed[2 * n + 1] = True                        # a dummy slot for "no L entry"
        self.free = np.flatnonzero(~fixed)
        self.gmap = np.full(2 * n + 2, -1, np.int64)
        self.gmap[self.free] = np.arange(len(self.free))
        lcol = np.where(self.bs != 0, 2 * n, 2 * n + 1)
        self.edof = np.column_stack([2 * self.bi, 2 * self.bi + 1, 2 * self.bj, 2 * self.bj + 1, lcol])
        self.top_y = 2 * self.top + 1

    def unknowns(self):
        z = np.empty(2 * self.n + 2)
        z[:2 * self.n] = self.x.ravel()
        z[2 * self.n] = self.L
        z[2 * self.n + 1] = 0.0
        return z

    def set_unknowns(self, z):
        self.x = z[:2 * self.n].reshape(self.n, 2).copy()
        self.L = float(z[2 * self.n])

    # -- kernels ------------------------------------------------------------------
    def bond_geometry(self, x, L):
        r = x[self.bj] - x[self.bi]
        r[:, 0] += self.bs * L
        d = np.hypot(r[:, 0], r[:, 1])
        return r / d[:, None], d

    def residual_full(self, z, sigma):
        x = z[:2 * self.n].reshape(self.n, 2)
        L = z[2 * self.n]
        nv, d = self.bond_geometry(x, L)
        f = self.c0 * (d - self.d0) / self.d0
        fx, fy = f * nv[:, 0], f * nv[:, 1]
        fe = np.column_stack([-fx, -fy, fx, fy, self.bs * fx])
        g = np.bincount(self.edof.ravel(), weights=fe.ravel(), minlength=2 * self.n + 2)
        g[self.top_y] -= sigma * L / self.ntop
        return g

    def residual(self, z, sigma):
        return self.residual_full(z, sigma)[self.free]

    def jacobian(self, z, sigma):
        x = z[:2 * self.n].reshape(self.n, 2)
        L = z[2 * self.n]
        nv, d = self.bond_geometry(x, L)
        f = self.c0 * (d - self.d0) / self.d0
        nn = nv[:, :, None] * nv[:, None, :]
        k2 = (self.c0 / self.d0)[:, None, None] * nn + (f / d)[:, None, None] * (np.eye(2) - nn)
        nb = len(d)
        B = np.zeros((nb, 2, 5))
        B[:, 0, 0] = B[:, 1, 1] = -1.0
        B[:, 0, 2] = B[:, 1, 3] = 1.0
        B[:, 0, 4] = self.bs
        ke = np.transpose(B, (0, 2, 1)) @ k2 @ B            # (b, 5, 5) = B^T K2 B
        rows = self.gmap[np.broadcast_to(self.edof[:, :, None], ke.shape)].ravel()
        cols = self.gmap[np.broadcast_to(self.edof[:, None, :], ke.shape)].ravel()
        vals = ke.ravel()
        # the load F = sigma L on the top row: dR_ytop/dL = -sigma / n_top
        lr = self.gmap[self.top_y]
        lc = np.full(self.ntop, self.gmap[2 * self.n])
        keep = (rows >= 0) & (cols >= 0)
        lkeep = (lr >= 0) & (lc >= 0)
        rows = np.concatenate([rows[keep], lr[lkeep]])
        cols = np.concatenate([cols[keep], lc[lkeep]])
        vals = np.concatenate([vals[keep], np.full(int(lkeep.sum()), -sigma / self.ntop)])
        m = len(self.free)
        return sps.coo_matrix((vals, (rows, cols)), shape=(m, m)).tocsr()

    def energy(self):
        _, d = self.bond_geometry(self.x, self.L)
        return float((0.5 * self.c0 * (d - self.d0) ** 2 / self.d0).sum())

    def weak_particles(self):
        """Particles in the solve whose free directions the material stiffness of their
        bonds does not hold (fewer than two non-collinear bonds; a bottom particle with
        only vertical bonds). A diagnostic only: they stay in the solve."""
        nv, d = self.bond_geometry(self.x, self.L)
        w = self.c0 / self.d0
        ends = np.concatenate([self.bi, self.bj])
        m = [np.bincount(ends, weights=np.concatenate([k, k]), minlength=self.n)
             for k in (w * nv[:, 0] ** 2, w * nv[:, 0] * nv[:, 1], w * nv[:, 1] ** 2)]
        tr = m[0] + m[2]
        det = m[0] * m[2] - m[1] ** 2
        weak = det <= 1e-8 * tr ** 2
        weak[self.bottom] = m[0][self.bottom] <= 1e-8 * tr[self.bottom]
        weak[self.removed] = False
        return int(weak.sum())

    # -- equilibrium ------------------------------------------------------------------
    def solve(self, sigma, rtol=NEWTON_RTOL, atol=NEWTON_ATOL, max_it=NEWTON_MAX_IT):
        """Full Newton from the current state; on success the state is the equilibrium.
        Returns the number of iterations; raises SpecimenFailed otherwise."""
        z = self.unknowns()
        R = self.residual(z, sigma)
        r0 = float(np.linalg.norm(R))
        tol = max(rtol * r0, atol * self.c0)
        its = 0
        rn = r0
        while rn > tol:
            if its >= max_it:
                raise SpecimenFailed("newton_failure", f"Newton did not converge in {max_it} iterations "
                                                       f"at sigma = {sigma:.6g} (|R| = {rn:.3g})")
            K = self.jacobian(z, sigma)
            with warnings.catch_warnings():
                warnings.simplefilter("error", MatrixRankWarning)
                try:
                    dq = spsolve(K, -R)
                except (MatrixRankWarning, RuntimeError) as e:
                    raise SpecimenFailed("singular", f"singular tangent at sigma = {sigma:.6g}: {e}") from None
            if not np.isfinite(dq).all():
                raise SpecimenFailed("singular", f"non-finite Newton step at sigma = {sigma:.6g}")
            z[self.free] += dq
            its += 1
            R = self.residual(z, sigma)
            rn = float(np.linalg.norm(R))
            if not math.isfinite(rn):
                raise SpecimenFailed("newton_failure", f"non-finite residual at sigma = {sigma:.6g}")
        self.set_unknowns(z)
        return its

    def moduli(self):
        """E22 and nu from the tangent at the current (stress-free) state: K dz = df_ext/dsigma."""
        z = self.unknowns()
        K = self.jacobian(z, 0.0)
        rhs = np.zeros(2 * self.n + 2)
        rhs[self.top_y] = self.L / self.ntop
        dz = np.zeros(2 * self.n + 2)
        dz[self.free] = spsolve(K, rhs[self.free])
        dy = dz[self.top_y].mean() - dz[2 * self.bottom + 1].mean()
        return self.H0 / dy, -(dz[2 * self.n] / self.L) / (dy / self.H0)

    # -- attach / detach ------------------------------------------------------------------
    def update(self, S):
        """Detach bonds with strain > S, attach non-bonded pairs within R (d0 = d); both
        against the bond set from before the update. Returns (detached, attached, E_det)."""
        _, d = self.bond_geometry(self.x, self.L)
        strain = (d - self.d0) / self.d0
        det = strain > S
        e_det = float((0.5 * self.c0 * (d[det] - self.d0[det]) ** 2 / self.d0[det]).sum())
        ci, cj, cs, cd = periodic_pairs(self.x, self.L, self.R)
        new = ~np.isin(self.keys(ci, cj, cs), self.keys(self.bi, self.bj, self.bs))
        nd, na = int(det.sum()), int(new.sum())
        if nd or na:
            keep = ~det
            self.bi = np.concatenate([self.bi[keep], ci[new]])
            self.bj = np.concatenate([self.bj[keep], cj[new]])
            self.bs = np.concatenate([self.bs[keep], cs[new]])
            self.d0 = np.concatenate([self.d0[keep], cd[new]])
            self.topology_changed()
        return nd, na, e_det


# ---------------------------------------------------------------------------
# the load history
# ---------------------------------------------------------------------------
COLUMNS = ("state", "branch", "increment", "round", "sigma22", "F", "L", "H", "eps11", "eps22",
           "bonds", "detachments", "attachments", "U", "W", "D", "E_det", "newton_its", "removed", "weak")


def run_relaxed(positions, nx, ny, ax=1.0, ay=1.0, c0=1.0, connectivity=CONNECTIVITY,
                detach_strain=DETACH_STRAIN, sigma_c=SIGMA_C, increments=INCREMENTS,
                targets=None, runaway_strain=RUNAWAY_STRAIN, max_rounds=MAX_ROUNDS) -> dict:
    """Run the specimen at ``positions`` through the stress history 0 -> sigma_c -> 0
    (``sigma_c`` in c0/ax; or ``targets``, a list of stress levels starting at 0) with
    the relaxed scheme. Returns {"records": {column: array}, "summary": {...}}."""
    t0 = time.perf_counter()
    if targets is None:
        targets = [0.0, sigma_c * c0 / ax, 0.0]
    tr = Truss(positions, nx, ny, ax, ay, c0, connectivity)
    rows = []
    tot = dict(det=0, att=0, e_det=0.0, its=0, W=0.0)
    outcome, reason = "completed", ""
    e22, nu = tr.moduli()

    def record(branch, inc, rnd, sigma, its):
        F = sigma * tr.L
        H = tr.height()
        U = tr.energy()
        if rows:
            tot["W"] += 0.5 * (rows[-1]["F"] + F) * (H - rows[-1]["H"])
        rows.append(dict(state=len(rows), branch=branch, increment=inc, round=rnd, sigma22=sigma, F=F,
                         L=tr.L, H=H, eps11=math.log(tr.L / tr.L0), eps22=math.log(H / tr.H0),
                         bonds=len(tr.bi), detachments=tot["det"], attachments=tot["att"], U=U,
                         W=tot["W"], D=tot["W"] - U, E_det=tot["e_det"], newton_its=its,
                         removed=int(tr.removed.sum()), weak=tr.weak_particles()))
        if abs(rows[-1]["eps22"]) > runaway_strain:
            raise SpecimenFailed("runaway", f"runaway at sigma22 = {sigma:.6g}: |eps22| > {runaway_strain}")

    def solve(sigma):
        its = tr.solve(sigma)
        tot["its"] += its
        return its

    try:
        record(0, 0, 0, 0.0, solve(0.0))
        for b in range(len(targets) - 1):
            a, z = targets[b], targets[b + 1]
            for k in range(1, increments + 1):
                sigma = z if k == increments else a + (z - a) * k / increments
                record(b, k, 0, sigma, solve(sigma))
                rnd = 0
                while True:
                    nd, na, ed = tr.update(detach_strain)
                    tot["det"] += nd
                    tot["att"] += na
                    tot["e_det"] += ed
                    if nd == 0:
                        break
                    rnd += 1
                    if rnd > max_rounds:
                        raise SpecimenFailed("no_arrest", f"avalanche at sigma = {sigma:.6g} did not stop")
                    record(b, k, rnd, sigma, solve(sigma))
    except SpecimenFailed as e:
        outcome, reason = e.outcome, e.reason
    records = {c: np.array([r[c] for r in rows]) for c in COLUMNS}
    last = rows[-1] if rows else None
    summary = dict(
        outcome=outcome, reason=reason, particles=tr.n, initial_bonds=int(rows[0]["bonds"]) if rows else None,
        final_bonds=len(tr.bi), E22=float(e22), nu=float(nu), detachments=tot["det"], attachments=tot["att"],
        states=len(rows), newton_iterations=tot["its"],
        states_with_removed=int((records["removed"] > 0).sum()) if rows else 0,
        states_with_weak=int((records["weak"] > 0).sum()) if rows else 0,
        wall_time_s=time.perf_counter() - t0)
    if last is not None:
        summary.update(final_sigma22=last["sigma22"], residual_eps11=last["eps11"], residual_eps22=last["eps22"],
                       plastic_energy=last["W"] - last["U"], E_det=last["E_det"],
                       plastic_poisson=-last["eps11"] / last["eps22"] if last["eps22"] else float("nan"))
    return {"records": records, "summary": summary}


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------
def specimen_seed(seed, k):
    """Specimen k of the ensemble seeded by ``seed`` (= SeedSequence(seed).spawn(k + 1)[k])."""
    return np.random.SeedSequence(seed, spawn_key=(k,))


def baseline_specimen(k, args):
    pos = generate(args.nx, args.ny, args.disorder, specimen_seed(args.seed, k))
    return run_relaxed(pos, args.nx, args.ny, increments=args.increments)


def ncdtruss_config(k, args):
    from ncdtruss import Config

    cfg = Config()
    cfg.scheme.name = "relaxed"
    cfg.specimen.index = k
    cfg.specimen.seed = args.seed
    cfg.specimen.nx, cfg.specimen.ny = args.nx, args.ny
    cfg.specimen.disorder = args.disorder
    cfg.load.increments = args.increments
    return cfg.validate()


def timed(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, statistics.median(times), times


def rel(a, b):
    if a == b:
        return 0.0
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


QUANTITIES = ("outcome", "detachments", "attachments", "states", "residual_eps11", "residual_eps22",
              "plastic_energy", "E_det", "E22", "nu", "newton_iterations")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--specimens", type=int, default=5, help="specimens k = 0..K-1 of the ensemble")
    ap.add_argument("--first", type=int, default=0, help="index of the first specimen")
    ap.add_argument("--seed", type=int, default=0, help="the ensemble's seed (specimen.seed)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per specimen and code (median)")
    ap.add_argument("--increments", type=int, default=INCREMENTS)
    ap.add_argument("--nx", type=int, default=10)
    ap.add_argument("--ny", type=int, default=10)
    ap.add_argument("--disorder", type=float, default=DISORDER)
    ap.add_argument("--compare", action="store_true", help="also run ncdtruss on the same specimens")
    args = ap.parse_args(argv)

    print(f"baseline_scipy: {args.nx} x {args.ny}, lambda = {args.disorder}, C = {CONNECTIVITY}, "
          f"S = {DETACH_STRAIN}, sigma_c = {SIGMA_C} c0/ax, relaxed, {args.increments} increments/branch, "
          f"specimens {args.first}..{args.first + args.specimens - 1} of seed {args.seed}, "
          f"{args.repeats} repeat(s), OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}")
    if args.compare:
        from ncdtruss import run

        cfg = ncdtruss_config(args.first, args)
        print("\nncdtruss config (specimen.index = k for specimen k; everything else as below):")
        print(cfg.to_toml())
        run(ncdtruss_config(args.first, args))    # warm-up: PETSc initialisation, imports
    sumb, sumn, ratios = [], [], []
    bad = []
    for k in range(args.first, args.first + args.specimens):
        b, tb, _ = timed(lambda: baseline_specimen(k, args), args.repeats)
        s = b["summary"]
        sumb.append(tb)
        print(f"\n== specimen {k}: baseline {tb:.3f} s (median of {args.repeats}), outcome {s['outcome']}"
              + (f" ({s['reason']})" if s["reason"] else "")
              + f", states with a weak particle {s['states_with_weak']}, with a removed one {s['states_with_removed']}")
        if not args.compare:
            for q in QUANTITIES:
                print(f"   {q:18s} {s.get(q)}")
            continue
        res, tn, _ = timed(lambda: run(ncdtruss_config(k, args)), args.repeats)
        sumn.append(tn)
        ratios.append(tb / tn)
        ns = res.summary
        ratt = int(res["rattlers"].max()) if len(res["rattlers"]) else 0
        print(f"   ncdtruss {tn:.3f} s (median of {args.repeats}), baseline / ncdtruss = {tb / tn:.2f}; "
              f"ncdtruss rattlers (max over states) {ratt}, rungs {ns['rungs']}")
        print(f"   {'quantity':18s} {'ncdtruss':>24s} {'baseline':>24s} {'rel. diff':>10s}")
        worst = 0.0
        for q in QUANTITIES:
            a, c = ns.get(q), s.get(q)
            if isinstance(a, str) or isinstance(c, str) or a is None or c is None:
                d = "" if a == c else "DIFFER"
            else:
                r = rel(float(a), float(c))
                d = f"{r:.1e}"
                if q in ("residual_eps11", "residual_eps22", "plastic_energy", "E_det", "E22", "nu"):
                    worst = max(worst, r)
                elif q in ("detachments", "attachments", "states") and a != c:
                    worst = math.inf
            print(f"   {q:18s} {a!s:>24s} {c!s:>24s} {d:>10s}")
        if ns["states"] == s["states"]:
            rec = b["records"]
            diffs = {c: float(np.max(np.abs(res[c] - rec[c]))) for c in ("eps11", "eps22", "W", "U", "L")}
            print("   max |ncdtruss - baseline| over all states: "
                  + ", ".join(f"{c} {v:.1e}" for c, v in diffs.items()))
        if worst > 1e-8 or ns["outcome"] != s["outcome"]:
            bad.append(k)
    print(f"\nbaseline: median {statistics.median(sumb):.3f} s per specimen over {len(sumb)} specimen(s)")
    if args.compare:
        print(f"ncdtruss: median {statistics.median(sumn):.3f} s per specimen; ratio baseline / ncdtruss: "
              f"median {statistics.median(ratios):.2f} (per specimen {', '.join(f'{r:.2f}' for r in ratios)}); "
              f"goal >= 20")
        print("agreement (events equal, strains / energies to 1e-8): "
              + ("all specimens" if not bad else f"NOT on specimen(s) {bad}"))
        print("(timings on a shared machine are noisy: re-measure on a quiet one)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
