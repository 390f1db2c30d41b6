#!/usr/bin/env python
"""Cost of one Newton iteration and of one load increment, by phase, against its floor and
a scipy baseline, at 10 x 10, 100 x 100, 1000 x 1000 particles (lambda = 0.5, defaults).
The phases are the package's PETSc log events (``ncdtruss._petsc.event_times``).

newton    rounds of ``solver.solve`` (``topology.build`` of the initial bonds) at sigma =
          -0.005 (1000 x 1000: -1.5e-4, one round): per Newton iteration kernels, CSR values,
          PETSc fill (callbacks less both), linear solve (PCSetUp + KSPSolve), the rest.
floor     kernels of a residual + a tangent + an LU factor + solve (``solver.linear_solve``)
          against the full iteration (goal <= 3 at 10 x 10).
baseline  plain Newton, ``spsolve`` on ``problem.pattern.to_scipy``, same kernels and
          tolerances (taking turns with the SNES solves; above 100 x 100: --baseline-large).
increment ``driver.Run`` with an observer reading the events per increment (the default
          cycle; 100 x 100: load.increments = 4; larger: one increment); search and output
          on the last state alone.  cycle: that run's wall time split by the events.

    python benchmarks/newton_cost.py --csv output/bench/newton_cost   # 10, 100, 1000 (~10 min, 6 GB)
    python benchmarks/newton_cost.py --quick                          # 10 x 10 only (seconds)
"""
import glob
import os
import tempfile

import numpy as np
from common import Load, Table, Timed, config, events, fmt, fmt_ms, load_note, median, parser, peak_rss_gb, perf, \
    petsc, progress, specimen, timed, write_tables
from scipy.sparse.linalg import spsolve

SIGMA = -0.005
INC = -0.015 / 100     # the default cycle's first loading increment
LARGE = 100            # above: one increment, every piece once
REDUCED = 4            # increments per branch of the 100 x 100 cycle (unless --full-cycle)
GOAL = 3.0
SOLVERS = {"lu": "PETSc LU", "gamg": "GMRES+GAMG", "mumps": "MUMPS"}


def rel(a, ref):
    return float(np.abs(a - ref).max() / max(np.abs(ref).max(), 1e-300))


def snes_round(solver, q0, sigma):
    with Timed() as t:
        its = max(solver.solve(q0, sigma)[3], 1)
    s = {k: v / its for k, v in t.s.items()}
    return {"full": t.wall / its, "snes": s["snes"], "kernels": s["kernels"], "values": s["assembly"],
            "fill": s["function"] + s["jacobian"] - s["kernels"] - s["assembly"], "linear": s["ksp"] + s["pc_setup"],
            "its": its, "nF": t.n["function"], "nJ": t.n["jacobian"], "lu_mean": t.s["lu_num"] / max(t.n["lu_num"], 1)}


def floor_round(problem, solver, q0, sigma):
    with Timed() as t:  # the kernels' and the LU's events are apart
        data, R = problem.jacobian_values(q0, sigma), problem.residual(q0, sigma)
        solver.linear_solve(data, -R)
    return {"floor_kernels": t.s["kernels"], "floor_lu": t.s["ksp"] + t.s["pc_setup"]}


def scipy_newton(problem, q0, sigma):
    """Plain Newton, spsolve on Pattern.to_scipy, SNES's tolerances; (q, phases per iteration)."""
    from ncdtruss.newton import SNES_MAX_IT, SNES_RTOL

    q, its, t_csr, t_lin = q0.copy(), 0, 0.0, 0.0
    with Timed() as t:
        R = problem.residual(q, sigma)
        tol = max(getattr(problem, "atol", 1e-12), SNES_RTOL * np.linalg.norm(R))
        while np.linalg.norm(R) > tol and its < SNES_MAX_IT:
            data, t0 = problem.jacobian_values(q, sigma), perf()
            A, t1 = problem.pattern.to_scipy(data), perf()
            q += spsolve(A, -R)
            t_csr, t_lin = t_csr + t1 - t0, t_lin + perf() - t1
            R = problem.residual(q, sigma)
            its += 1
    n = max(its, 1)
    return q, {"b_its": its, "b_full": t.wall / n, "b_kernels": t.s["kernels"] / n,
               "b_assembly": (t.s["assembly"] + t_csr) / n, "b_linear": t_lin / n}


def newton_column(n, reps, baseline):
    """The newton, floor and baseline tables' column of size n."""
    from ncdtruss.topology import build

    cfg, t0 = config(n), perf()
    sp, bonds = specimen(cfg)
    t_spec, sigma, so = perf() - t0, SIGMA if n <= LARGE else INC, cfg.solver

    def topology():
        return build(sp, bonds, sp.positions, sp.period0, "stress", cfg.material.c0, linear=so.linear,
                     direct_max_dofs=so.direct_max_dofs)

    def first_solve():  # a new topology and its first solve (symbolic factorization, AMG setup)
        with Timed() as t:
            s = topology()[1]
            s.solve(q0, sigma)
        s.destroy()
        return t.wall

    with Timed() as tb:
        problem, solver = topology()
        q0 = problem.pack(sp.positions, sp.period0)
        solver.solve(q0, sigma)
    lu = solver.kind == "lu"
    t_first = median([tb.wall] + [first_solve() for _ in range(min(reps, 5) - 1)])
    rounds = []
    with Load():
        for _ in range(reps):
            r = snes_round(solver, q0, sigma)
            r.update(floor_round(problem, solver, q0, sigma) if lu else {})
            r.update(scipy_newton(problem, q0, sigma)[1] if baseline else {})
            rounds.append(r)
    o = {k: median(r[k] for r in rounds) for k in rounds[0]}
    o.update(particles=sp.n, bonds=len(bonds), ndof=problem.ndof, nnz=problem.pattern.nnz, kind=solver.kind,
             spec=t_spec, topo=t_first - o["full"] * o["its"], reps=reps,
             assembly=o["values"] + o["fill"], solver=SOLVERS.get(solver.kind, solver.kind),
             its_FJ=f"{o['its']:.0f} / {o['nF']:.0f} / {o['nJ']:.0f}", krylov="1 (direct)" if solver.kind in
             ("lu", "mumps") else np.nan)
    o["rest"] = o["full"] - o["kernels"] - o["assembly"] - o["linear"]
    if lu:
        o["floor"] = o["floor_kernels"] + o["floor_lu"]
        o.update(ratio_floor=o["full"] / o["floor"], goal="met" if o["full"] / o["floor"] <= GOAL else "NOT met")
    if baseline:
        o["b_rest"] = o["b_full"] - o["b_kernels"] - o["b_assembly"] - o["b_linear"]
        o.update({f"ratio_{k}": o[k] / o["b_" + k] for k in ("full", "linear", "assembly")})
    if lu or baseline:  # the solutions against each other
        q_snes = solver.solve(q0, sigma)[0]
        data, R = problem.jacobian_values(q0, sigma), problem.residual(q0, sigma)
        dq = solver.linear_solve(data, -R, newton_ksp=True)
        if lu:
            o["floor_dq"] = rel(solver.linear_solve(data, -R), dq)
        if baseline:
            o["b_dq"] = float(np.abs(scipy_newton(problem, q0, sigma)[0] - q_snes).max())
            o["lin_diff"] = rel(spsolve(problem.pattern.to_scipy(data), -R), dq)
    solver.destroy()
    return o


def builds(run):  # Verlet list rebuilds so far
    return getattr(getattr(run, "verlet", None), "builds", np.nan)


class PerIncrement:
    """Run observer: wall time, Newton its, Verlet rebuilds and the events of every increment."""

    def __init__(self):
        self.incs = []

    def _mark(self, run):
        st = run.state
        self.e, self.its, self.load, self.builds, self.t = events(), st.newton_total, st.load, builds(run), perf()

    def on_state(self, run, row):
        if row["state"] == 0:
            self._mark(run)

    def on_increment(self, run, done, total):
        wall, e, st = perf() - self.t, events(), run.state
        self.incs.append(dict({k: e[k][1] - self.e[k][1] for k in e}, wall=wall, its=st.newton_total - self.its,
                              dload=st.load - self.load, topologies=e["topology"][0] - self.e["topology"][0],
                              updates=e["rules"][0] - self.e["rules"][0], rebuilds=builds(run) - self.builds))
        self._mark(run)


def run_column(n, full_cycle, reps):
    """The increment and cycle tables' column: a Run (the cycle, or one increment above LARGE)."""
    from ncdtruss import Result, interaction_radius
    from ncdtruss.bonds import VerletList, pairs_within
    from ncdtruss.driver import Run
    from ncdtruss.io.files import write_records
    from ncdtruss.io.series import VTU_DIR, SeriesWriter

    sets = ["load.targets=[0,-0.00015]", "load.increments=1"] if n > LARGE else \
        [f"load.increments={REDUCED}"] if n >= 100 and not full_cycle else []
    cfg, obs = config(n, *sets, "scheme.name=relaxed"), PerIncrement()  # the docs' tables: the relaxed scheme
    with Load(), Timed() as t:
        run = Run(cfg, observers=[obs])
        res = run.run()
    s, incs = res.summary, obs.incs
    o = {"wall": s["wall_time_s"], "its_topo": f"{s['newton_iterations']} / {t.n['topology']}", "blank": "",
         "outcome": res.outcome, "increments": cfg.load.increments, "lu_num": t.s["lu_num"] + t.s["ksp"],
         "lu_sym": t.s["pc_setup"] - t.s["lu_num"], "callbacks": t.s["function"] + t.s["jacobian"],
         "lu_mean": t.s["lu_num"] / max(t.n["lu_num"], 1), "n_inc": len(incs), "dload": incs[0]["dload"],
         "rebuilds": f"{sum(i['rebuilds'] for i in incs):.0f} / {sum(i['updates'] for i in incs)}"}
    o["other"] = o["wall"] - o["lu_num"] - o["lu_sym"] - o["callbacks"]
    for key in (r[1] for r in INCREMENT if r and str(r[-1])[0] == "~"):  # median (mean) over the increments
        v = np.array([eval(key, {"nan": np.nan}, i) for i in incs], float)  # of an expression of their events
        v = v[np.isfinite(v)]
        o["~" + key], o["~~" + key] = (median(v), float(v.mean())) if len(v) else (None, None)
    st, sp = run.state, res.specimen
    x, L, R = st.x, st.period, interaction_radius(cfg.specimen.connectivity, sp.ax, sp.ay)
    vl = VerletList(R)
    vl.pairs_within(x, L)
    o.update(tree=timed(lambda: pairs_within(x, L, R), reps)[0], rebuild=timed(lambda: pairs_within(x, L, R + vl.skin),
                                                                              reps)[0],
             verlet=timed(lambda: vl.pairs_within(x, L), reps)[0])
    last = Result({k: v[-1:] for k, v in res.records.items()}, {k: v[:0] for k, v in res.events.items()}, s)
    with tempfile.TemporaryDirectory(prefix="newton_cost_") as tmp:
        writer = SeriesWriter(tmp, ["vtu"])
        o["records_out"] = timed(lambda: write_records(last, tmp), min(reps, 50))[0]
        o["vtu"] = timed(lambda: writer.on_state(run, st.records[-1]), min(reps, 50))[0]
        o["vtu_mb"] = max(os.path.getsize(f) for f in glob.glob(os.path.join(tmp, VTU_DIR, "*.vtu"))) / 1e6
    return dict(o, rss=peak_rss_gb(), with_output=o["~wall"] + o["records_out"] + o["vtu"])


# the tables' rows: (label, key of the column dicts, format: str by default; "%total": ms and
# share of the column's total, "s%total": s and share, "~f": median (mean) over the increments
# of the expression ``key`` of an increment's events)
NEWTON = [("particles", "particles"), ("bonds", "bonds"), ("unknowns", "ndof"), ("matrix nonzeros", "nnz"),
          ("SNES solve: its / F evals / J evals", "its_FJ"), ("linear solver (solver.linear = auto)", "solver"),
          ("  Krylov its per Newton it", "krylov"), None,
          ("element kernels (forces, K_e, residual)", "kernels", "%full"),
          ("assembly (CSR values + PETSc fill)", "assembly", "%full"),
          ("  of which PETSc fill (setValuesCSR, vectors)", "fill", "%full"),
          ("linear solve (PCSetUp + KSPSolve)", "linear", "%full"),
          ("the rest (SNES, line search, Python)", "rest", "%full"),
          ("full Newton iteration (wall of solve / its)", "full", "%full"),
          ("check: SNESSolve event / its", "snes", fmt_ms), None,
          ("per topology: build() + first-solve setup", "topo", fmt_ms), ("specimen + initial bonds", "spec", fmt_ms),
          ("rounds (medians over)", "reps")]
FLOOR = [("element kernels: 1 residual + 1 tangent", "floor_kernels", fmt_ms),
         ("PETSc LU factor + solve (linear_solve)", "floor_lu", fmt_ms), ("floor", "floor", fmt_ms),
         ("full Newton iteration (wall of solve / its)", "full", fmt_ms), ("full / floor", "ratio_floor", ".2f"),
         (f"goal full / floor <= {GOAL:g}", "goal"), ("max |dq_floor - dq_newton_ksp| / max |dq|", "floor_dq", ".1e")]
BASELINE = [("Newton its (plain Newton, same tol)", "b_its", ".0f"),
            ("element kernels (same code)", "b_kernels", "%b_full"),
            ("assembly (CSR values + to_scipy)", "b_assembly", "%b_full"),
            ("linear solve (spsolve)", "b_linear", "%b_full"), ("the rest (Python loop, norms)", "b_rest", "%b_full"),
            ("full Newton iteration", "b_full", "%b_full"), ("max |q_scipy - q_snes|", "b_dq", ".1e"),
            ("max |dq_scipy - dq_petsc| / max |dq|", "lin_diff", ".1e"), None,
            ("ratio ncdtruss / baseline: full iteration", "ratio_full", ".2f"),
            ("ratio ncdtruss / baseline: linear solve", "ratio_linear", ".2f"),
            ("ratio ncdtruss / baseline: assembly", "ratio_assembly", ".2f")]
INCREMENT = [("increments measured", "n_inc"), ("load step per increment (sigma22, c0/ax)", "dload", ".3g"),
             ("linear solver (auto)", "solver"), ("Newton iterations per increment", "its", "~.3g"),
             ("topologies built per increment", "topologies", "~.3g"), None, ("increment wall time", "wall", "~"),
             ("  Newton solves (SNESSolve)", "snes", "~"),
             ("    SNES callbacks: kernels + assembly", "function + jacobian", "~"),
             ("    linear solve: PCSetUp + KSPSolve", "pc_setup + ksp", "~"),
             ("      of which PCSetUp (LU factor / AMG setup)", "pc_setup", "~"),
             ("    rest of the solves (SNES)", "snes - function - jacobian - pc_setup - ksp", "~"),
             ("  topology setup (topology event)", "topology", "~"), ("  attach-detach rules", "rules", "~"),
             ("    of which neighbour search (search event)", "search", "~"), ("  records", "records", "~"),
             ("  other (observers, halvings, ...)", "wall - snes - topology - rules - records - events - descent", "~"),
             ("Newton solve / its (increments with its > 0)", "snes / its if its else nan", "~"),
             ("Verlet rebuilds / updates (all increments)", "rebuilds"), None,
             ("isolated, per call, on the last state:", "blank"),
             ("  neighbour search: k-d tree pairs_within(R)", "tree", fmt_ms),
             ("  neighbour search: Verlet list, no rebuild", "verlet", fmt_ms),
             ("  Verlet rebuild (k-d tree at R + skin)", "rebuild", fmt_ms),
             ("  output: write_records of one state", "records_out", fmt_ms),
             ("  output: one VTU state (SeriesWriter)", "vtu", fmt_ms), ("    VTU file (MB)", "vtu_mb", ".3g"),
             ("increment (median) + records + VTU state", "with_output", fmt_ms),
             ("peak RSS of the process so far (GB)", "rss", ".2f")]
CYCLE = [("load.increments per branch", "increments"), ("wall time (s)", "wall", ".2f"),
         ("Newton iterations / topologies built", "its_topo"), ("LU numeric factor + solve", "lu_num", "s%wall"),
         ("LU symbolic + ordering", "lu_sym", "s%wall"), ("SNES callbacks: kernels+assembly", "callbacks", "s%wall"),
         ("everything else", "other", "s%wall"), ("mean LU factorization: cycle / t = 0 (ms)", "lu_means")]


def fill(t, c, spec):
    """Rows of ``spec`` from the column dicts ``c`` (None: a size without them)."""
    for row in spec:
        if row is None:
            t.rule()
            continue
        label, key, f = (row + (str,))[:3]
        if isinstance(f, str) and "%" in f:
            unit, tot = f.split("%")
            f = [lambda v, x=x, tot=tot, unit=unit: f"{v:.2f} s {100 * v / x[tot]:3.0f}%" if unit else
                 f"{fmt_ms(v)} {100 * v / x[tot]:5.1f} %" for x in c]
        elif isinstance(f, str) and f[0] == "~":
            g, key = fmt(f[1:] or fmt_ms), "~" + key
            f = [lambda v, x=x, k=key: g(v) if x["n_inc"] == 1 else f"{g(v)} ({g(x['~' + k])})" for x in c]
        t.add(label, [x.get(key) if x else None for x in c], f, key)


def main(argv=None):
    ap = parser(__doc__, "10 x 10 only, 30 rounds (seconds)", "also write DIR/<table>.csv")
    ap.add_argument("--sizes", default="10,100,1000", help="specimen sizes n (n x n particles; default 10,100,1000)")
    ap.add_argument("--full-cycle", action="store_true", help=f"the 100 x 100 cycle with 100 increments, not {REDUCED}")
    ap.add_argument("--no-cycle", action="store_true", help="no runs (no increment and cycle tables) at sizes <= 100")
    ap.add_argument("--baseline-large", action="store_true", help=f"the scipy baseline above {LARGE} x {LARGE} too")
    ap.add_argument("--repeats", type=int, help="rounds per size (default 200 at 10, 10 at 100, 1 above; 30 --quick)")
    a = ap.parse_args(argv)
    sizes = [10] if a.quick else [int(s) for s in a.sizes.split(",")]
    petsc()
    t0, res, runs = perf(), {}, {}
    for n in sizes:
        reps = a.repeats or (1 if n > LARGE else 30 if a.quick else 200 if n <= 10 else 10)
        progress("newton_cost", f"{n} x {n}: {reps} rounds of SNES solves, floor, baseline ...")
        r = res[n] = newton_column(n, reps, n <= LARGE or a.baseline_large)
        if n > LARGE or not a.no_cycle:
            progress("newton_cost", f"{n} x {n}: a run, timed per increment ...")
            u = runs[n] = dict(run_column(n, a.full_cycle, reps if n <= LARGE else 1), solver=r["solver"])
            u["lu_means"] = f"{1e3 * u['lu_mean']:.3g} / {1e3 * r['lu_mean']:.3g}"
    head, per_it = ["quantity"] + [f"{n} x {n}" for n in sizes], "ms per iteration, s where marked"
    small = {n: x for n, x in runs.items() if n <= LARGE}
    ended = [f"* {n} x {n}: the cycle ended {x['outcome']!r}" for n, x in small.items() if x["outcome"] != "completed"]
    tables = [
        Table("newton", f"ONE NEWTON ITERATION, by phase: {per_it} (share); medians over the rounds", head,
              [f"* SNES solves at sigma = {SIGMA} from the initial state (above {LARGE}: {INC:g}) after the topology's "
               f"first; phases from the event log; above {LARGE} x {LARGE} the field split's nested KSP events count "
               "twice."]),
        Table("floor", f"FLOOR RATIO: full Newton iteration / bare floor, {per_it}", head,
              ["* the gap full - floor: assembly, the line search's residuals, SNES/Python (newton table)."]),
        Table("baseline", f"SCIPY BASELINE: the same Newton iteration with scipy.sparse + spsolve (SuperLU), {per_it} "
              "(share); goal: ratio < 1", head),
        Table("increment", "ONE LOAD INCREMENT, by phase: ms per increment, s where marked; median (mean) over the "
              "increments of a driver.Run (relaxed scheme)", head,
              [f"* 100 x 100: a shortened cycle ({REDUCED} increments per branch); larger: one increment. The search "
               "event is the event scheme's only (the relaxed scheme's Verlet list is in the rules)."]),
        Table("cycle", "DEFAULT CYCLE, relaxed scheme: driver.Run wall time, split by PETSc's event log (share)", head,
              [f"* 100 x 100 with load.increments = {REDUCED} unless --full-cycle; all LU of the run."] + ended)]
    for t, data, spec in zip(tables, (res, res, res, runs, small), (NEWTON, FLOOR, BASELINE, INCREMENT, CYCLE)):
        fill(t, [data.get(n) for n in sizes], spec)
    write_tables(tables, a.csv)
    print(f"\n{load_note()}\ntotal wall time {perf() - t0:.1f} s, peak RSS {peak_rss_gb():.2f} GB")


if __name__ == "__main__":
    main()
