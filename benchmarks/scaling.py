#!/usr/bin/env python
"""Time per loading increment against the number of particles, 10^3 -> 10^6, per solver
configuration; peak RSS, fitted exponents, strong scaling on 1 and 2 MPI ranks.

One run: the first loading increment (sigma22 0 -> -1.5e-4) of a lambda = 0.5 n x n
specimen (n = 32, 100, 316, 1000), ``ncdtruss run --set specimen.nx=n --set specimen.ny=n
--set 'load.targets=[0,-0.00015]' --set load.increments=1 --set scheme.name=relaxed [options]``
as ``driver.Run``
in a subprocess of its own (``common.py --child``; peak RSS from wait4): setup = Run()
until state 0 is recorded (first topology, t = 0 moduli, Newton at 0), of which moduli =
its linear solve (events); incr = state 0 -> increment 1; run = summary wall_time_s;
proc = the subprocess. Medians of --repeats runs, configurations interleaved; a failed or
timed-out configuration is not run at larger sizes, direct solvers not at 1e6 (--all).

    python benchmarks/scaling.py --configs lu,mumps,gamg,cg-gamg --csv output/bench/scaling
    python benchmarks/scaling.py --quick        # 32, 100; gamg + lu; strong scaling at 100 (~1 min)
"""
import math
import shlex

from common import Table, fit_exponent, fmt_n, fmt_s, load_note, local_slopes, median, parser, perf, progress, \
    run_child, write_tables

SIGMA = -0.00015
SIZES, QUICK_SIZES = "32,100,316,1000", "32,100"
GOAL = 1.2
REF = "gamg"
BASE = ["specimen.disorder=0.5", "specimen.connectivity=1.1", f"load.targets=[0,{SIGMA}]", "load.increments=1",
        "scheme.name=relaxed"]  # one increment of the history is the unit of work (not so for the event scheme)
CONFIGS = {"lu": "--set solver.linear=lu", "lu-nd": "--set solver.linear=lu -ncd_pc_factor_mat_ordering_type nd",
           "mumps": "--set solver.linear=mumps", "gamg": "--set solver.linear=gamg",  # options appended verbatim
           "cg-gamg": "--set solver.linear=gamg -ncd_ksp_type cg",
           "gamg-thr": "--set solver.linear=gamg -ncd_pc_gamg_threshold 0.01",
           # the same increment with topology changes: at S = 1e-4 it detaches and attaches
           # bonds (200^2: 1 + 10 events over 3 states; 10^6: see docs/scaling.md)
           "gamg-events": "--set solver.linear=gamg --set material.detach_strain=1e-4"}


def direct(opts):
    return "solver.linear=lu" in opts or "solver.linear=mumps" in opts


def one(n, opts, a, ranks=None):
    """One run in a subprocess: status, the phases (s), Newton its, fallbacks, peak RSS."""
    args = ["--set", f"specimen.nx={n}", "--set", f"specimen.ny={n}"] + [x for s in BASE for x in ("--set", s)]
    r = run_child(args + shlex.split(opts), ranks, a.mpiexec, a.timeout)
    out = {"proc": r["wall"], "rss": r["rss_kb"] / 2**20, "other": r["other"]}
    if r["timeout"] or r["rc"] != 0 or not r["ranks"]:
        tail = " | ".join(r["stderr"].strip().splitlines()[-2:])[-200:]
        return dict(out, status="timeout" if r["timeout"] else "failed", why="" if r["timeout"] else tail)
    m, s = r["ranks"][0]["marks"], r["ranks"][0]["summary"]
    if "state0" not in m:  # no equilibrium at zero load
        return dict(out, status=s["outcome"], why=s.get("reason", ""))
    out.update(status="ok" if s["outcome"] == "completed" else s["outcome"], run=s["wall_time_s"],
               fb=s["linear_fallbacks"], events=s.get("detachments", 0) + s.get("attachments", 0),
               setup=m["state0"][0] - m["init"][0], its0=m["state0"][2],
               moduli=sum(m["state0"][3][k][1] - m["start"][3][k][1] for k in ("ksp", "pc_setup")),
               rank_rss=[x["marks"]["end"][1] / 2**20 for x in r["ranks"]])
    if "increment1" in m:
        out.update(increment=m["increment1"][0] - m["state0"][0], its_inc=m["increment1"][2] - m["state0"][2])
    return out


def combine(runs):
    """Median of every number over the runs that ended 'ok' (else over all)."""
    use = [r for r in runs if r["status"] == "ok"] or runs
    out = {k: median(r.get(k) for r in use) for k in ("setup", "moduli", "increment", "run", "proc", "its0",
                                                      "its_inc", "fb", "rss", "other", "events")}
    out["rank_rss"] = [median(v) for v in zip(*[r.get("rank_rss", []) for r in use])]
    bad = [r for r in runs if r["status"] != "ok"]
    return dict(out, repeats=len(use), status=bad[0]["status"] if bad else "ok", why=bad[0].get("why") if bad else "")


def measure(cells, reps, a):
    """Every cell {key: (n, options, ranks)} run ``reps`` times, the cells taking turns (a cell
    whose run timed out or failed is not run again); the medians per cell."""
    runs = {k: [] for k in cells}
    for i in range(reps):
        for k, (n, opts, ranks) in cells.items():
            if not runs[k] or runs[k][-1]["status"] not in ("timeout", "failed"):
                r = one(n, opts, a, ranks)
                runs[k].append(r)
                progress("scaling", f"{n} x {n} {k} {i + 1}/{reps}: {r['status']}, increment "
                                    f"{r.get('increment', 0):.3g} s, proc {r['proc']:.1f} s, RSS {r['rss']:.2f} GB")
    return {k: combine(v) for k, v in runs.items()}


def its(r):
    return f"{r['its0']:.0f}+{r['its_inc']:.0f}" if math.isfinite(r["its0"] + r["its_inc"]) else "n/a"


def crossover(pts):
    """First N where gamg gets faster than the direct solver, from (N, t_direct, t_gamg)."""
    if not pts:
        return "n/a"
    if pts[0][2] < pts[0][1]:
        return f"below {fmt_n(pts[0][0])} ({REF} already faster)"
    for (n1, a1, b1), (n2, a2, b2) in zip(pts, pts[1:]):
        if b2 < a2:  # log-log interpolation of the ratio
            r1, r2 = math.log(b1 / a1), math.log(b2 / a2)
            return f"N ~ {fmt_n(n1 * (n2 / n1) ** (r1 / (r1 - r2)))} (between {fmt_n(n1)} and {fmt_n(n2)})"
    return f"not within the sizes run (direct still faster at {fmt_n(pts[-1][0])})"


def main(argv=None):
    ap = parser(__doc__, f"sizes {QUICK_SIZES}, gamg + lu, strong scaling at 100 (about a minute)",
                "write runs.csv, best.csv, fits.csv, strong.csv to DIR", mpi=True)
    ap.add_argument("--sizes", help=f"comma-separated n (n x n specimens; default {SIZES})")
    ap.add_argument("--configs", help=f"configurations (default all: {','.join(CONFIGS)})")
    ap.add_argument("--repeats", type=int, help="runs per cell (default 3 below 1e5 particles, 1 from 1e5 up)")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per run before it is killed (900)")
    ap.add_argument("--all", action="store_true", help="also the direct solvers at 1e6 particles")
    ap.add_argument("--no-strong", action="store_true", help="no strong scaling")
    ap.add_argument("--strong-size", type=int, help="n of the strong-scaling specimen (1000; 100 with --quick)")
    ap.add_argument("--strong-config", default=REF, choices=sorted(CONFIGS),
                    help=f"configuration of the strong-scaling runs ({REF}; gamg-events: an increment with "
                         "topology changes)")
    a = ap.parse_args(argv)
    sizes = [int(s) for s in (a.sizes or (QUICK_SIZES if a.quick else SIZES)).split(",")]
    configs = a.configs.split(",") if a.configs else ["gamg", "lu"] if a.quick else list(CONFIGS)

    def reps(n):
        return a.repeats or (3 if n * n < 0.5e5 else 1)

    t0, table, dead = perf(), {}, {}
    for n in sizes:
        for c in configs:
            if c in dead:
                table[(n, c)] = {"status": "skipped", "why": f"{dead[c]} at a smaller size"}
            elif direct(CONFIGS[c]) and n * n >= 0.5e6 and not a.all:
                table[(n, c)] = {"status": "skipped", "why": "direct solver at 1e6 particles (--all runs it)"}
        done = measure({c: (n, CONFIGS[c], None) for c in configs if (n, c) not in table}, reps(n), a)
        table.update({(n, c): r for c, r in done.items()})
        dead.update({c: r["status"] for c, r in done.items() if r["status"] in ("timeout", "failed")})

    print(f"one loading increment 0 -> sigma22 = {SIGMA} c0/ax, lambda = 0.5, C = 1.1, relaxed; configurations "
          "(options appended verbatim to the ncdtruss run command):")
    for c in configs:
        print(f"  {c:<10} {CONFIGS[c]}" + ("   [direct]" if direct(CONFIGS[c]) else ""))
    ok = {k: r for k, r in table.items() if r["status"] == "ok" and math.isfinite(r.get("increment", math.nan))}
    runs_t = Table("runs", "per size x configuration, medians over 'rep' runs (s; RSS = peak resident set, fb = "
                   "linear fallbacks to MUMPS, other = cores busy with other processes)",
                   ["n x n", "N", "config", "setup s", "moduli", "incr s", "run s", "proc s", "its 0+1", "RSS GB",
                    "fb", "rep", "other", "status"])
    for n in sizes:
        for c in configs:
            r = table[(n, c)]
            if r["status"] == "skipped":
                runs_t.add(f"{n} x {n}", [fmt_n(n * n), c] + [""] * 10 + [f"skipped: {r['why']}"])
                continue
            runs_t.add(f"{n} x {n}", [fmt_n(n * n), c, r["setup"], r["moduli"], r["increment"], r["run"], r["proc"],
                                      its(r), r["rss"], r["fb"], r["repeats"], r["other"],
                                      r["status"] + (f" ({r['why']})" if r["why"] else "")],
                       [str, str] + [fmt_s] * 5 + [str, ".2f", ".0f", str, ".2f", str])
        if n != sizes[-1]:
            runs_t.rule()
    best_t = Table("best", "best configuration per size (by increment time)",
                   ["n x n", "N", "best", "incr s", "setup s", "run s", "RSS GB", "runner-up (x slower)",
                    "best by run s"])
    best = []
    for n in sizes:
        cand = sorted((ok[(n, c)]["increment"], c) for c in configs if (n, c) in ok)
        if cand:
            r, by_run = ok[(n, cand[0][1])], min((ok[(n, c)]["run"], c) for _, c in cand)[1]
            best.append((n * n, r))
            up = f"{cand[1][1]} x{cand[1][0] / cand[0][0]:.2f}" if len(cand) > 1 else "-"
            best_t.add(f"{n} x {n}", [fmt_n(n * n), cand[0][1], r["increment"], r["setup"], r["run"], r["rss"], up,
                                      by_run], [str, str, fmt_s, fmt_s, fmt_s, ".2f", str, str])
    fits = Table("fits", f"exponent p of time ~ N^p (least squares on log-log; goal for the increment: p <= {GOAL})",
                 ["series", "time", "sizes", "p", "goal", "local slopes"])
    for label, pts in [("best per size", best)] + [(c, [(n * n, ok[(n, c)]) for n in sizes if (n, c) in ok])
                                                   for c in configs]:
        for key, name in (("increment", "increment"), ("setup", "setup"), ("run", "run (summary)")):
            ns, ts = [p[0] for p in pts], [p[1][key] for p in pts]
            p = fit_exponent(ns, ts)
            goal = "" if p is None or key != "increment" else "meets" if p <= GOAL else "misses"
            fits.add(label, [name, len(ts), p, goal, local_slopes(ns, ts)], [str, str, ".2f", str, str])
    tables = [runs_t, best_t, fits]
    if not a.no_strong:
        sn = a.strong_size or (100 if a.quick else 1000)
        sc = a.strong_config
        strong = measure({f"mpiexec -n {k}": (sn, CONFIGS[sc], k) for k in (1, 2)}, reps(sn), a)
        st = Table("strong", f"strong scaling: {sn} x {sn} ({fmt_n(sn * sn)} particles), {sc} ({CONFIGS[sc]}), "
                   "mpiexec -n K; S = T(1)/T(K), E = S / K; medians over 'rep'",
                   ["ranks", "setup s", "incr s", "run s", "proc s", "S incr", "E incr", "S run", "E run", "its 0+1",
                    "events", "RSS/rank max GB", "sum GB", "rep", "other", "status"],
                   ["RSS/rank: each rank's own ru_maxrss; sum: over the ranks"])
        base = strong["mpiexec -n 1"]
        for ranks, r in enumerate(strong.values(), 1):
            rr, sp = r["rank_rss"], [base[k] / r[k] for k in ("increment", "run")]
            st.add(str(ranks), [r["setup"], r["increment"], r["run"], r["proc"], sp[0], sp[0] / ranks, sp[1],
                                sp[1] / ranks, its(r), r["events"], max(rr, default=math.nan),
                                sum(rr) if rr else math.nan, r["repeats"], r["other"], r["status"]],
                   [fmt_s] * 4 + [".2f"] * 4 + [str, ".0f", ".2f", ".2f", str, ".2f", str])
        tables.append(st)
    write_tables(tables, a.csv)
    print()
    for c in (c for c in configs if direct(CONFIGS[c])):
        pts = [(n * n, ok[(n, c)]["increment"], ok[(n, REF)]["increment"]) for n in sizes
               if (n, c) in ok and (n, REF) in ok]
        print(f"crossover {c} -> {REF} (increment time): {crossover(pts)}")
    print(f"{load_note()}\ntotal benchmark time {perf() - t0:.0f} s")


if __name__ == "__main__":
    main()
