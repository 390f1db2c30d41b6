#!/usr/bin/env python
"""Ensemble throughput (specimens per second): serial, ``--jobs 2``, ``mpiexec -n 2``.

``ncdtruss ensemble --lambdas 0.5 --specimens N`` (defaults, 10 x 10), each a whole command
in a subprocess into a fresh directory, the modes taking turns; medians over --repeats.
Start-up = the command with one specimen per worker less its specimens' own time;
corrected throughput = N / (wall - start-up). Goal: ratio >= 1.8 on 2 workers. Every run's
aggregate tables must equal the first serial run's.

    python benchmarks/throughput.py --csv output/bench/throughput.csv   # 60 specimens x 3 (~3 min)
    python benchmarks/throughput.py --quick                             # 6 specimens, 1 repeat
"""
import glob
import json
import math
import os
import re
import shutil
import tempfile

from common import NCDTRUSS, Table, load_note, median, parser, perf, progress, run_cmd, write_tables

GOAL = 1.8


def command(mode, n, out, a):
    cmd = NCDTRUSS + ["ensemble", "--lambdas", "0.5", "--specimens", str(n), "-o", out, "--no-progress"]
    cmd += [x for s in a.set for x in ("--set", s)]
    w = str(a.workers)
    return cmd + ["--jobs", w] if mode == "pool" else [a.mpiexec, "-n", w] + cmd if mode == "mpi" else cmd


def one(mode, n, base, a):
    out = tempfile.mkdtemp(prefix=f"{mode}_{n}_", dir=base)
    r = run_cmd(command(mode, n, out, a))
    if r["rc"] != 0:
        return {"error": f"not available (exit {r['rc']}: {r['stderr'].strip()[-120:]})"}
    spec = []
    for f in glob.glob(os.path.join(out, "runs", "*", "*", "summary.json")):
        with open(f) as fh:
            spec.append(json.load(fh)["wall_time_s"])
    m = re.search(r"^wall time ([0-9.eE+-]+) s", r["stdout"], re.M)
    return dict(wall=r["wall"], other=r["other"], dir=out, spec=spec, in_run=float(m.group(1)) if m else None)


def number(text):
    return float(text) if re.fullmatch(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?", text) else None


def compare(ref, other):
    """'identical', 'equal' (to 1e-12, not byte for byte) or how the aggregate tables differ."""
    a, b = (os.path.join(d, "aggregate") for d in (ref, other))
    if sorted(os.listdir(a)) != sorted(os.listdir(b)):
        return "different files"
    worst = 0.0
    for f in os.listdir(a):
        with open(os.path.join(a, f)) as fa, open(os.path.join(b, f)) as fb:
            x, y = ([ln.split(",") for ln in fh.read().splitlines() if not ln.startswith("#")] for fh in (fa, fb))
        if len(x) != len(y) or x[:1] != y[:1]:
            return f"{f}: different rows or columns"
        for u, v in ((u, v) for u, v in zip(sum(x[1:], []), sum(y[1:], [])) if u != v):
            fu, fv = number(u), number(v)
            if fu is None or fv is None or math.isnan(fu - fv):
                return f"{f}: {u!r} vs {v!r}"
            worst = max(worst, abs(fu - fv) / max(abs(fu), abs(fv), 1e-300))
    return "identical" if worst == 0 else "equal" if worst <= 1e-12 else f"differ (largest relative {worst:.3g})"


def main(argv=None):
    ap = parser(__doc__, "6 specimens, 1 repeat (about 30 s)", "write the table as CSV to PATH", mpi=True)
    ap.add_argument("--specimens", type=int, help="specimens per run (default 60; 6 with --quick)")
    ap.add_argument("--repeats", type=int, help="runs of each mode (default 3; 1 with --quick)")
    ap.add_argument("--workers", type=int, default=2, help="--jobs and mpiexec -n (default 2)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a configuration key, e.g. "
                    "scheme.name=relaxed (the docs' numbers; default: the package's defaults)")
    a = ap.parse_args(argv)
    n, reps, w = a.specimens or (6 if a.quick else 60), a.repeats or (1 if a.quick else 3), a.workers
    t0, base = perf(), tempfile.mkdtemp(prefix="ncd_throughput_")
    big, small = {m: [] for m in ("serial", "pool", "mpi")}, {m: [] for m in ("serial", "pool", "mpi")}
    try:
        for k in range(reps):
            for m in big:
                progress("throughput", f"repeat {k + 1}/{reps}: {m}, {n} specimens ...")
                big[m].append(one(m, n, base, a))
                small[m].append(one(m, 1 if m == "serial" else w, base, a))
        same = {m: [compare(big["serial"][0]["dir"], r["dir"]) for r in rs if "dir" in r] for m, rs in big.items()}
    finally:
        shutil.rmtree(base, ignore_errors=True)
    t = Table("throughput", f"Ensemble throughput, `ncdtruss ensemble`, {' '.join(a.set) or 'default config'}, "
              f"lambda = 0.5, 10 x 10: {n} "
              f"specimens per run, median of {reps} run(s) per mode; goal: ratio vs serial >= {GOAL} on {w} workers",
              ["mode", "wall s", "min-max s", "spec/s", "ratio", "start-up s", "spec/s corr", "ratio corr",
               "in-run s", "s/specimen", "other", "aggregate vs serial"],
              ["start-up s: 1-specimen-per-worker command less its specimens' own time; corr = N / (wall - start-up)",
               "in-run s: the wall time the command prints (run_ensemble only); s/specimen: median of one specimen",
               "other: cores kept busy by other processes (median; > 0.1: the machine was not quiet)"])
    rows = {}
    for m, label in (("serial", "serial"), ("pool", f"--jobs {w}"), ("mpi", f"mpiexec -n {w}")):
        bad = [r["error"] for r in big[m] + small[m] if "error" in r]
        if bad:
            t.add(label, [None] * 10 + [bad[0]])
            continue
        walls = [r["wall"] for r in big[m]]
        start = median(r["wall"] - (max(r["spec"]) if m != "serial" else sum(r["spec"])) for r in small[m])
        rows[label] = r = {"speed": median(n / x for x in walls), "corr": median(n / (x - start) for x in walls),
                       "spec": median(s for x in big[m] for s in x["spec"])}
        b = rows.get("serial", r)
        t.add(label, [median(walls), f"{min(walls):.2f}-{max(walls):.2f}", r["speed"], r["speed"] / b["speed"], start,
                      r["corr"], r["corr"] / b["corr"], median(x["in_run"] for x in big[m]), r["spec"],
                      median(x["other"] for x in big[m]), ", ".join(sorted(set(same[m])))],
              [".2f", str, ".2f", ".2f", ".2f", ".2f", ".2f", ".2f", ".3f", ".2f", str])
    write_tables([t], a.csv, one_file=True)
    for m, r in rows.items():
        if m != "serial" and "serial" in rows:
            s = rows["serial"]
            ratio = r["speed"] / s["speed"]
            print(f"{m}: raw ratio {ratio:.2f} {'meets' if ratio >= GOAL else 'misses'}"
                  f" the goal {GOAL} (corrected {r['corr'] / s['corr']:.2f}; ideal with the measured per-specimen "
                  f"slow-down {w * s['spec'] / r['spec']:.2f})")
    ok = all(c in ("identical", "equal") for cs in same.values() for c in cs)
    print(f"aggregate tables of all runs: {'MATCH' if ok else 'DIFFER (see the last column)'}\n{load_note()}\n"
          f"total benchmark time {perf() - t0:.0f} s")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
