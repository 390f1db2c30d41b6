#!/usr/bin/env python
"""Cost of one ncdtruss Newton iteration, split by phase, against a scipy baseline.

For 10 x 10 and 100 x 100 specimens (lambda = 0.5, default config otherwise) this
builds the ``Equilibrium`` of the initial bond set and measures, at a small
compressive load sigma = -0.005 from the initial state q0:

* the full Newton iteration: repeated SNES solves from q0 (about 3 iterations each),
  time per solve / its iterations;
* the phases in isolation on the same state, many times:
    element kernels  geometry + axial forces + element force vectors (residual) and
                     geometry + element tangents (Jacobian), the numpy work before
                     any scatter;
    assembly         the residual bincount, ``Pattern.values`` (bincount into the
                     CSR values) and ``PetscMatrix.set_values`` (setValuesCSR +
                     assemble);
    linear solve     ``ksp.solve`` of the SNES's own KSP (preonly + LU: numeric
                     factorization + triangular solves) on the assembled matrix;
  each scaled by how often one SNES iteration calls it (residual evaluations and
  Jacobian evaluations per iteration are counted on a real solve);
* the rest = full iteration - the three phases (SNES, line search, Python callbacks,
  Vec get/set, norms);
* a baseline Newton iteration with the same kernels, ``Pattern.to_scipy`` and
  ``scipy.sparse.linalg.spsolve`` (plain Newton, same tolerances), and the ratio;
* the setup cost of one topology (``Equilibrium()`` + the symbolic LU of the first
  solve), paid each time the bond set changes;
* the wall time of the default load cycle (``ncdtruss.run``), split with PETSc's event
  log into LU numeric factorization + solves, symbolic LU + ordering, the SNES
  callbacks (kernels + assembly) and everything else, and the mean LU factorization
  time over the cycle against the one at the initial state.

PETSc's logging is switched on only after the per-iteration timings (it cannot be
switched off again); a few more SNES solves then cross-check the isolated LU time
against PETSc's own PCSetUp + KSPSolve events, and the cycles run with it on.

All figures are medians on a shared 2-core machine; expect 10-20 % noise.

    .venv/bin/python benchmarks/newton_cost.py            # both sizes (~3-4 min)
    .venv/bin/python benchmarks/newton_cost.py --quick    # 10 x 10 only (a few seconds)
"""
from __future__ import annotations

import argparse
import os
import sys
import time

# as `make` does: one BLAS/OpenMP thread, so that timings are not thread-scheduling noise
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.sparse.linalg import spsolve  # noqa: E402

import ncdtruss  # noqa: E402
from ncdtruss import Config  # noqa: E402
from ncdtruss._petsc import get_petsc  # noqa: E402
from ncdtruss.bonds import initial_bonds, interaction_radius  # noqa: E402
from ncdtruss.element import element_forces, element_tangents  # noqa: E402
from ncdtruss.solver import SNES_ATOL, SNES_MAX_IT, SNES_RTOL, Equilibrium  # noqa: E402
from ncdtruss.specimen import generate  # noqa: E402

SIGMA = -0.005
DISORDER = 0.5
# the full 100 x 100 default cycle takes far longer than the ~3 min budget of a
# benchmark run; it is run with fewer increments per branch unless --full-cycle
REDUCED_INCREMENTS = 4

perf = time.perf_counter


def median_time(fn, reps, before=None):
    """Median wall time of ``fn()`` over ``reps`` calls; ``before()`` runs untimed."""
    ts = np.empty(reps)
    for k in range(reps):
        if before is not None:
            before()
        t0 = perf()
        fn()
        ts[k] = perf() - t0
    return float(np.median(ts))


def make_config(n):
    cfg = Config()
    cfg.specimen.nx = cfg.specimen.ny = n
    cfg.specimen.disorder = DISORDER
    return cfg.validate()


class Case:
    """One specimen, its initial Equilibrium and the state q0 the timings use."""

    def __init__(self, n):
        self.n = n
        self.cfg = cfg = make_config(n)
        s = cfg.specimen
        self.sp = generate(s.nx, s.ny, s.disorder, s.seed, s.ax, s.ay)
        self.radius = interaction_radius(s.connectivity, s.ax, s.ay)
        self.bonds = initial_bonds(self.sp.positions, self.sp.period0, self.radius)
        self.c0 = cfg.material.c0
        self.eq = self.new_eq()
        self.q0 = self.eq.pack(self.sp.positions, self.sp.period0)

    def new_eq(self):
        return Equilibrium(self.sp, self.bonds, self.sp.positions, self.sp.period0,
                           self.cfg.load.control, self.c0)


# -- the phases, written out as Equilibrium.residual / jacobian_values do them ------
def kernel_residual(eq, q):
    x, period = eq.unpack(q)
    d, n, f = eq._bond_state(x, period)
    return element_forces(n, f, eq.bs).reshape(-1), period


def scatter_residual(eq, fe, period, sigma):
    R = np.bincount(eq._fdofs, weights=fe[eq._fvalid], minlength=eq.ndof)
    R[eq._ty] -= sigma * period / eq.ntop
    return R


def kernel_jacobian(eq, q):
    x, period = eq.unpack(q)
    d, n, f = eq._bond_state(x, period)
    return element_tangents(n, d, eq.bd0, f, eq.bs, eq.c0)


def load_extra(eq, sigma):
    if len(eq._load_rows):
        return np.full(len(eq._load_rows), -sigma / eq.ntop)
    return None


def count_evaluations(eq, q0, sigma):
    """(iterations, residual evaluations, Jacobian evaluations) of one SNES solve."""
    counts = {"F": 0, "J": 0}
    res, jac = eq.residual, eq.jacobian_values

    def residual(q, s=None):
        counts["F"] += 1
        return res(q, s)

    def jacobian_values(q, s=None, **kw):
        counts["J"] += 1
        return jac(q, s, **kw)

    eq.residual, eq.jacobian_values = residual, jacobian_values
    try:
        q, ok, reason, its = eq.solve(q0, sigma)
    finally:
        del eq.residual, eq.jacobian_values
    if not ok:
        raise RuntimeError(f"SNES did not converge (reason {reason})")
    return its, counts["F"], counts["J"], q


def scipy_newton(eq, q0, sigma):
    """Plain Newton with scipy.sparse + spsolve, SNES's fnorm tolerances."""
    q = q0.copy()
    R = eq.residual(q, sigma)
    r0 = np.linalg.norm(R)
    tol = max(SNES_ATOL * eq.c0, SNES_RTOL * r0)
    its = 0
    while np.linalg.norm(R) > tol and its < SNES_MAX_IT:
        A = eq.pattern.to_scipy(eq.jacobian_values(q, sigma))
        q += spsolve(A, -R)
        R = eq.residual(q, sigma)
        its += 1
    return q, its


# -- measurements -------------------------------------------------------------------
def measure(case, reps, solve_reps):
    eq, q0, sigma = case.eq, case.q0, SIGMA
    out = {"particles": case.sp.n, "bonds": int(len(eq.bi)), "ndof": eq.ndof, "nnz": eq.pattern.nnz}

    # one topology's setup: Equilibrium() + the first solve's extra (symbolic LU, ...)
    eq.solve(q0, sigma)  # warm up caches / imports
    t_steady = median_time(lambda: eq.solve(q0, sigma), max(3, solve_reps // 2))
    builds, firsts = [], []
    for _ in range(max(3, solve_reps // 2)):
        t0 = perf()
        e = case.new_eq()
        t1 = perf()
        e.solve(q0, sigma)
        t2 = perf()
        e.destroy()
        builds.append(t1 - t0)
        firsts.append(t2 - t1)
    out["setup"] = float(np.median(builds)) + max(float(np.median(firsts)) - t_steady, 0.0)

    # full Newton iteration through SNES
    its, nF, nJ, q_snes = count_evaluations(eq, q0, sigma)
    out.update(its=its, nF=nF, nJ=nJ)
    per_it = np.empty(solve_reps)
    for k in range(solve_reps):
        t0 = perf()
        _, ok, _, k_its = eq.solve(q0, sigma)
        per_it[k] = (perf() - t0) / k_its
    out["full"] = float(np.median(per_it))

    # phases in isolation on the state q0
    fe, period = kernel_residual(eq, q0)
    ke = kernel_jacobian(eq, q0)
    extra = load_extra(eq, sigma)
    t_kF = median_time(lambda: kernel_residual(eq, q0), reps)
    t_kJ = median_time(lambda: kernel_jacobian(eq, q0), reps)
    t_aF = median_time(lambda: scatter_residual(eq, fe, period, sigma), reps)
    data = eq.pattern.values(ke, extra)
    t_values = median_time(lambda: eq.pattern.values(ke, extra), reps)
    t_fill = median_time(lambda: eq.A.set_values(data), reps)
    out["kernels"] = (nF * t_kF + nJ * t_kJ) / its
    out["assembly"] = (nF * t_aF + nJ * (t_values + t_fill)) / its
    out["assembly_petsc"] = nJ * t_fill / its

    ksp = eq._snes.getKSP()
    ksp.setOperators(eq.A.mat)
    b = eq._rv.duplicate()
    xv = eq._rv.duplicate()
    R0 = eq.residual(q0, sigma)
    b.setArray(-R0)
    # set_values (untimed) bumps the matrix state, so each ksp.solve refactors
    t_lin = median_time(lambda: ksp.solve(b, xv), reps, before=lambda: eq.A.set_values(data))
    out["linear"] = t_lin  # one linear solve per Newton iteration
    out["rest"] = out["full"] - out["kernels"] - out["assembly"] - out["linear"]
    dq_petsc = xv.getArray(readonly=True).copy()
    b.destroy()
    xv.destroy()

    # baseline: scipy.sparse assembly + spsolve
    q_sp, b_its = scipy_newton(eq, q0, sigma)
    out["b_its"] = b_its
    out["b_dq"] = float(np.abs(q_sp - q_snes).max())
    per_it = np.empty(solve_reps)
    for k in range(solve_reps):
        t0 = perf()
        _, k_its = scipy_newton(eq, q0, sigma)
        per_it[k] = (perf() - t0) / k_its
    out["b_full"] = float(np.median(per_it))
    bF = b_its + 1  # residual evaluations per baseline solve
    t_csr = median_time(lambda: eq.pattern.to_scipy(data), reps)
    # a fresh matrix each time, as in the loop (spsolve's canonical-format check is cached)
    fresh = [None]
    t_sps = median_time(lambda: spsolve(fresh[0], -R0), reps,
                        before=lambda: fresh.__setitem__(0, eq.pattern.to_scipy(data)))
    dq_scipy = spsolve(eq.pattern.to_scipy(data), -R0)
    out["b_kernels"] = (bF * t_kF + b_its * t_kJ) / b_its
    out["b_assembly"] = (bF * t_aF + b_its * (t_values + t_csr)) / b_its
    out["b_linear"] = t_sps
    out["b_rest"] = out["b_full"] - out["b_kernels"] - out["b_assembly"] - out["b_linear"]
    out["lin_diff"] = float(np.abs(dq_petsc - dq_scipy).max() / max(np.abs(dq_scipy).max(), 1e-300))
    return out


def petsc_log_check(case, solves):
    """LU time per Newton iteration and per factorization from PETSc's own events
    (logging is on by now)."""
    PETSc = get_petsc()
    names = ("PCSetUp", "KSPSolve", "MatLUFactorNum")
    ev = {n: PETSc.Log.Event(n) for n in names}

    def snap():
        return {n: (ev[n].getPerfInfo()["time"], ev[n].getPerfInfo()["count"]) for n in names}

    case.eq.solve(case.q0, SIGMA)
    t0 = snap()
    its = 0
    for _ in range(solves):
        its += case.eq.solve(case.q0, SIGMA)[3]
    t1 = snap()
    d = {n: (t1[n][0] - t0[n][0], t1[n][1] - t0[n][1]) for n in names}
    return {"lu": (d["PCSetUp"][0] + d["KSPSolve"][0]) / its,
            "lu_num_mean": d["MatLUFactorNum"][0] / max(d["MatLUFactorNum"][1], 1)}


CYCLE_EVENTS = ("MatLUFactorNum", "MatSolve", "MatLUFactorSym", "MatGetOrdering",
                "SNESFunctionEval", "SNESJacobianEval", "SNESSolve")


def run_cycle(cfg):
    """The default cycle, with PETSc logging on and a counting Equilibrium in the runner's
    module: wall time, Newton iterations, topologies and the PETSc event totals."""
    PETSc = get_petsc()
    ev = {n: PETSc.Log.Event(n) for n in CYCLE_EVENTS}

    def snap():
        return {n: (ev[n].getPerfInfo()["time"], ev[n].getPerfInfo()["count"]) for n in CYCLE_EVENTS}

    nrun = sys.modules[ncdtruss.run.__module__]  # the module that holds the Runner
    count = [0]
    orig = nrun.Equilibrium

    class Counting(orig):
        def __init__(self, *a, **kw):
            count[0] += 1
            super().__init__(*a, **kw)

    nrun.Equilibrium = Counting
    before = snap()
    try:
        res = ncdtruss.run(cfg)
    finally:
        nrun.Equilibrium = orig
    after = snap()
    d = {n: (after[n][0] - before[n][0], after[n][1] - before[n][1]) for n in CYCLE_EVENTS}
    out = {"wall": res.summary["wall_time_s"], "its": res.summary["newton_iterations"], "topo": count[0],
           "outcome": res.summary["outcome"], "increments": cfg.load.increments}
    out["lu_num"] = d["MatLUFactorNum"][0] + d["MatSolve"][0]
    out["lu_num_mean"] = d["MatLUFactorNum"][0] / max(d["MatLUFactorNum"][1], 1)
    out["lu_sym"] = d["MatLUFactorSym"][0] + d["MatGetOrdering"][0]
    out["callbacks"] = d["SNESFunctionEval"][0] + d["SNESJacobianEval"][0]
    out["snes"] = d["SNESSolve"][0]
    out["other"] = out["wall"] - out["lu_num"] - out["lu_sym"] - out["callbacks"]
    return out


# -- output ---------------------------------------------------------------------------
def ms(t):
    return f"{1e3 * t:9.3f}"


def print_table(sizes, results, cycles, checks):
    W = 44
    cols = len(sizes)
    line = "-" * (W + 18 * cols)

    def row(label, vals):
        print(f"{label:<{W}}" + "".join(f"{v:>18}" for v in vals))

    def phase(label, key, full_key):
        row(label, [f"{1e3 * r[key]:8.3f} {100 * r[key] / r[full_key]:5.1f} %" for r in results])

    print()
    print(f"ncdtruss Newton-iteration cost: lambda = {DISORDER}, default config, sigma = {SIGMA} "
          "from the initial state")
    print("median times on a shared 2-core machine (expect 10-20 % noise); ms per Newton iteration "
          "unless marked")
    print(line)
    row("specimen", [f"{n} x {n}" for n in sizes])
    row("particles", [r["particles"] for r in results])
    row("active bonds", [r["bonds"] for r in results])
    row("unknowns / matrix nonzeros", [f"{r['ndof']} / {r['nnz']}" for r in results])
    row("SNES solve: its / F evals / J evals", [f"{r['its']} / {r['nF']} / {r['nJ']}" for r in results])
    print(line)
    row("ncdtruss (PETSc)", ["ms/it  share" for _ in results])
    phase("  element kernels (geometry, forces, K_e)", "kernels", "full")
    phase("  assembly (bincount + PETSc fill)", "assembly", "full")
    phase("    of which setValuesCSR + assemble", "assembly_petsc", "full")
    phase("  linear solve (PETSc LU factor + solve)", "linear", "full")
    phase("  the rest (SNES, line search, callbacks)", "rest", "full")
    phase("  full Newton iteration (SNES solve / its)", "full", "full")
    if checks:
        row("  check: PETSc log PCSetUp + KSPSolve", [f"{1e3 * c['lu']:8.3f}        " for c in checks])
    print(line)
    row("baseline (scipy.sparse + spsolve/SuperLU)", ["ms/it  share" for _ in results])
    row("  Newton its (plain Newton, same tol)", [r["b_its"] for r in results])
    phase("  element kernels (same code)", "b_kernels", "b_full")
    phase("  assembly (bincount + csr_matrix)", "b_assembly", "b_full")
    phase("  linear solve (spsolve)", "b_linear", "b_full")
    phase("  the rest (Python loop, norms)", "b_rest", "b_full")
    phase("  full Newton iteration", "b_full", "b_full")
    row("  max |q_scipy - q_snes|", [f"{r['b_dq']:.1e}" for r in results])
    print(line)
    row("ratio ncdtruss / baseline: full iteration", [f"{r['full'] / r['b_full']:8.2f}        " for r in results])
    row("                           linear solve", [f"{r['linear'] / r['b_linear']:8.2f}        " for r in results])
    row("                           assembly", [f"{r['assembly'] / r['b_assembly']:8.2f}        " for r in results])
    print(line)
    row("per topology: Equilibrium() + symbolic LU", [f"{ms(r['setup'])} ms    " for r in results])
    print(line)
    row("default cycle, ncdtruss.run(cfg), PETSc log", ["" for _ in results])
    row("  load.increments per branch", [c["increments"] if c else "-" for c in cycles])
    row("  wall time", [f"{c['wall']:9.2f} s     " if c else "-" for c in cycles])
    row("  Newton iterations / topologies built", [f"{c['its']} / {c['topo']}" if c else "-" for c in cycles])

    def share(label, key):
        row(label, [f"{c[key]:8.2f} s {100 * c[key] / c['wall']:4.0f}%" if c else "-" for c in cycles])

    share("  LU numeric factor + solve (share)", "lu_num")
    share("  LU symbolic + ordering (share)", "lu_sym")
    share("  SNES callbacks: kernels+assembly (share)", "callbacks")
    share("  everything else (share)", "other")
    row("  mean LU factorization: cycle / t = 0",
        [f"{1e3 * c['lu_num_mean']:.3g} / {1e3 * c['lu0']:.3g} ms" if c else "-" for c in cycles])
    print(line)
    notes = []
    if any(c and c["reduced"] for c in cycles):
        notes.append(f"* 100 x 100 cycle run with load.increments = {REDUCED_INCREMENTS} instead of 100 "
                     "(the full one takes far longer than ~3 min; --full-cycle runs it); wall time as measured, "
                     "not rescaled.")
    notes.append("* phases are timed in isolation on the initial state and scaled by the evaluations per "
                 "SNES iteration; 'the rest' is the full iteration minus them.")
    notes.append("* cycle split from PETSc's event log (all LU, incl. the moduli and descent solves); "
                 "'everything else' = SNES internals, Equilibrium() setup, attach/detach rules, records.")
    for n in notes:
        print(n)
    print()


def main(argv=None):
    ap = argparse.ArgumentParser(
        description="Median cost of one ncdtruss Newton iteration, split into element kernels, assembly, "
                    "PETSc LU solve and the rest, against a scipy.sparse + spsolve baseline; plus the "
                    "wall time of the default load cycle. 10 x 10 and 100 x 100 specimens, lambda = 0.5.")
    ap.add_argument("--quick", action="store_true",
                    help="10 x 10 only, fewer repetitions (a few seconds)")
    ap.add_argument("--full-cycle", action="store_true",
                    help=f"run the 100 x 100 default cycle with the default 100 increments per branch "
                         f"(long) instead of {REDUCED_INCREMENTS}")
    ap.add_argument("--no-cycle", action="store_true", help="skip the default-cycle wall times")
    args = ap.parse_args(argv)

    if args.quick:
        plan = [(10, 30, 20)]
    else:
        plan = [(10, 200, 100), (100, 15, 10)]
    sizes = [p[0] for p in plan]

    results, cases = [], []
    for n, reps, solve_reps in plan:
        print(f"[newton_cost] {n} x {n}: timing phases ...", file=sys.stderr, flush=True)
        case = Case(n)
        cases.append(case)
        results.append(measure(case, reps, solve_reps))

    # PETSc's logging from here on (once on, it cannot be switched off): the cross-check
    # of the LU time inside SNES, and the split of the cycles' wall time
    get_petsc().Log.begin()
    checks = [petsc_log_check(c, 20 if c.n <= 10 else 3) for c in cases]
    for c in cases:
        c.eq.destroy()

    cycles = []
    for (n, _, _), chk in zip(plan, checks):
        if args.no_cycle:
            cycles.append(None)
            continue
        cfg = make_config(n)
        reduced = n >= 100 and not args.full_cycle
        if reduced:
            cfg.load.increments = REDUCED_INCREMENTS
        print(f"[newton_cost] {n} x {n}: default cycle (load.increments = {cfg.load.increments}) ...",
              file=sys.stderr, flush=True)
        cyc = run_cycle(cfg)
        cyc.update(reduced=reduced, lu0=chk["lu_num_mean"])
        cycles.append(cyc)

    print_table(sizes, results, cycles, checks)
    for n, c in zip(sizes, cycles):
        if c and c["outcome"] != "completed":
            print(f"note: the {n} x {n} cycle ended with outcome {c['outcome']!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
