#!/usr/bin/env python
"""Ensemble throughput (specimens per second): serial, a local process pool, MPI ranks.

Runs ``ncdtruss ensemble`` on the default configuration (default load cycle, 10 x 10
specimens, one disorder lambda = 0.5) three ways, each as a whole command in a
subprocess, so that the wall time is what a user waits for:

    serial   ncdtruss ensemble --lambdas 0.5 --specimens N -o DIR
    pool     ncdtruss ensemble ... --jobs 2                 (spawned worker processes)
    mpi      mpiexec -n 2 ncdtruss ensemble ...             (a rank per core; rank 0 aggregates)

Each mode runs ``--repeats`` times, the modes interleaved (serial, pool, mpi, serial, ...)
so that a change in the machine's load hits all of them alike, every run into a fresh
temporary directory (ensembles resume, so a reused directory would skip the work).

For every mode the table gives the median wall time of the command, the median raw
throughput N / wall and its ratio to serial, the spread (min-max) of the wall times, and
a start-up-corrected throughput. The start-up cost of a mode is measured, ``--repeats``
times, as the wall time of the same command with one specimen per worker (1 serial, 2
pool / mpi) less the time those specimens took inside the run (their ``wall_time_s`` in
``summary.json``; the longest one for the parallel modes, which run them side by side).
It is the interpreter, numpy / petsc4py / ncdtruss imports, PETSc initialisation,
``mpiexec``'s launch, the pool's worker spawn and their imports, the aggregation and the
exit. The corrected throughput is N / (wall - median start-up). The table also gives the
median time of one specimen inside each mode: on 2 cores two concurrent specimens are
each slower than one alone, which caps the ratio below 2 whatever the start-up. The
column ``other`` is the number of cores that other processes kept busy during the runs
(from /proc/stat less this command's CPU time): another job on the machine shows there.

The goal is a ratio >= 1.8 on 2 workers. The aggregate tables (``aggregate/*.csv``) of
every run are compared with those of the first serial run; they must be byte-identical
(numerically equal is reported as such, with the largest difference, if they are not).

All figures are medians on a shared, noisy 2-core machine; expect 10-20 % noise, more on
the start-up-corrected figures (a difference of two noisy times). The script sets
``OMP_NUM_THREADS=OPENBLAS_NUM_THREADS=1`` and, for ``mpiexec`` as root, Open MPI's
``OMPI_ALLOW_RUN_AS_ROOT*`` and oversubscribe variables unless they are set, as ``make`` does.

    .venv/bin/python benchmarks/throughput.py                   # 60 specimens x 3 repeats (~3 min)
    .venv/bin/python benchmarks/throughput.py --quick           # 6 specimens, 1 repeat (~15 s)
    .venv/bin/python benchmarks/throughput.py --csv output/bench/throughput.csv
"""
from __future__ import annotations

import argparse
import csv
import glob
import json
import math
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

# as `make` does: one BLAS/OpenMP thread per process, and mpiexec allowed to run as root
for _k, _v in (("OMP_NUM_THREADS", "1"), ("OPENBLAS_NUM_THREADS", "1"), ("OMPI_ALLOW_RUN_AS_ROOT", "1"),
               ("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1"), ("OMPI_MCA_rmaps_base_oversubscribe", "1")):
    os.environ.setdefault(_k, _v)

DISORDER = 0.5
GOAL = 1.8  # throughput ratio against serial wanted on 2 workers
DEFAULT_SPECIMENS = 60
DEFAULT_REPEATS = 3
QUICK_SPECIMENS = 6
MODES = ("serial", "pool", "mpi")
# the run_ensemble wall time that `ncdtruss ensemble` prints (excludes imports, PETSc init, exit)
WALL_RE = re.compile(r"^wall time ([0-9.eE+-]+) s", re.M)

perf = time.perf_counter
CLK_TCK = os.sysconf("SC_CLK_TCK")


def busy_cpu_s():
    """CPU seconds the whole machine has spent busy since boot (all processes, all cores)."""
    with open("/proc/stat") as fh:
        f = [int(x) for x in fh.readline().split()[1:]]
    return (sum(f[:8]) - f[3] - f[4]) / CLK_TCK  # all but idle and iowait


def children_cpu_s():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def ncdtruss_command():
    """The ncdtruss entry point next to this interpreter (the venv's), else the one on PATH."""
    here = os.path.join(os.path.dirname(sys.executable), "ncdtruss")
    if os.access(here, os.X_OK):
        return [here]
    found = shutil.which("ncdtruss")
    if found:
        return [found]
    return [sys.executable, "-c", "import sys; from ncdtruss.cli import main; sys.exit(main())"]


def mpi_check(mpiexec, workers):
    """None if ``mpiexec -n workers`` gives mpi4py a COMM_WORLD of that size, else why not."""
    if mpiexec is None:
        return "not available (no mpiexec on PATH)"
    # rank 0 alone writes, in one call: the ranks' outputs are interleaved by mpiexec
    code = ("import sys; from mpi4py import MPI; c = MPI.COMM_WORLD; s = c.gather(c.Get_size()); "
            "c.Get_rank() or sys.stdout.write(' '.join(map(str, s)) + chr(10))")
    try:
        p = subprocess.run([mpiexec, "-n", str(workers), sys.executable, "-c", code],
                           capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"not available ({type(e).__name__}: {e})"
    sizes = p.stdout.split()
    if p.returncode != 0 or sizes != [str(workers)] * workers:
        last = (p.stderr.strip().splitlines() or ["?"])[-1]
        return f"not available (mpiexec -n {workers} + mpi4py: rc {p.returncode}, sizes {sizes}, {last[:80]})"
    return None


class Runner:
    def __init__(self, base, workers, mpiexec, keep):
        self.base = base
        self.workers = workers
        self.mpiexec = mpiexec
        self.keep = keep
        self.ncd = ncdtruss_command()
        self.dirs = []

    def command(self, mode, n, out):
        args = ["ensemble", "--lambdas", str(DISORDER), "--specimens", str(n), "-o", out, "--no-progress"]
        if mode == "serial":
            return self.ncd + args
        if mode == "pool":
            return self.ncd + args + ["--jobs", str(self.workers)]
        return [self.mpiexec, "-n", str(self.workers)] + self.ncd + args

    def run(self, mode, n):
        """One whole command in a fresh directory: dict of wall, in-run wall, specimen times, dir."""
        out = tempfile.mkdtemp(prefix=f"{mode}_n{n}_", dir=self.base)
        self.dirs.append(out)
        cmd = self.command(mode, n, out)
        b0, c0, t0 = busy_cpu_s(), children_cpu_s(), perf()
        p = subprocess.run(cmd, capture_output=True, text=True, stdin=subprocess.DEVNULL)
        wall = perf() - t0
        # cores kept busy meanwhile by other processes than this command (another user's job)
        other = max(0.0, (busy_cpu_s() - b0) - (children_cpu_s() - c0)) / wall
        if p.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} exited with {p.returncode}:\n{p.stderr.strip()[-2000:]}")
        m = WALL_RE.search(p.stdout)
        spec = []
        for f in sorted(glob.glob(os.path.join(out, "runs", "*", "*", "summary.json"))):
            with open(f) as fh:
                s = json.load(fh)
            if s.get("outcome") == "failed":
                raise RuntimeError(f"{f}: specimen failed: {s.get('reason')}")
            spec.append(float(s["wall_time_s"]))
        if len(spec) != n:
            raise RuntimeError(f"{out}: {len(spec)} specimen summaries, expected {n}")
        return {"wall": wall, "in_run": float(m.group(1)) if m else math.nan, "spec": spec, "dir": out,
                "other": other}

    def cleanup(self):
        if not self.keep:
            shutil.rmtree(self.base, ignore_errors=True)


def startup_cost(r, parallel):
    """Wall time of a 1-specimen-per-worker command less the time its specimens ran."""
    busy = max(r["spec"]) if parallel else sum(r["spec"])
    return r["wall"] - busy


def compare_aggregates(ref_dir, other_dir):
    """'identical', 'equal' (numerically, not byte for byte) or a description of the difference."""
    a_dir, b_dir = os.path.join(ref_dir, "aggregate"), os.path.join(other_dir, "aggregate")
    names = sorted(os.listdir(a_dir))
    if names != sorted(os.listdir(b_dir)):
        return f"different file sets: {names} vs {sorted(os.listdir(b_dir))}"
    worst, verdict = 0.0, "identical"
    for name in names:
        with open(os.path.join(a_dir, name), "rb") as fa, open(os.path.join(b_dir, name), "rb") as fb:
            a, b = fa.read(), fb.read()
        if a == b:
            continue
        ra = [ln for ln in a.decode().splitlines() if not ln.startswith("#")]
        rb = [ln for ln in b.decode().splitlines() if not ln.startswith("#")]
        if len(ra) != len(rb) or (ra and ra[0] != rb[0]):
            return f"{name}: different rows or columns"
        for la, lb in zip(ra[1:], rb[1:]):
            for x, y in zip(la.split(","), lb.split(",")):
                if x == y:
                    continue
                try:
                    fx, fy = float(x), float(y)
                except ValueError:
                    return f"{name}: {x!r} vs {y!r}"
                if not (math.isnan(fx) and math.isnan(fy)):
                    worst = max(worst, abs(fx - fy) / max(abs(fx), abs(fy), 1e-300))
        verdict = "equal"
    if verdict == "equal" and worst > 1e-12:
        return f"differ (largest relative difference {worst:.3g})"
    return verdict


def spread(xs):
    return f"{min(xs):.2f}-{max(xs):.2f}"


def main(argv=None):
    ap = argparse.ArgumentParser(
        description="Ensemble throughput (specimens/s) of `ncdtruss ensemble` on the default config "
                    f"(lambda = {DISORDER}, 10 x 10): serial, --jobs W (process pool) and mpiexec -n W, "
                    "wall time of the whole command, raw and start-up-corrected, medians over repeats; "
                    "checks that the three modes write identical aggregate tables.")
    ap.add_argument("--specimens", type=int, default=None,
                    help=f"specimens per run (default {DEFAULT_SPECIMENS}; {QUICK_SPECIMENS} with --quick)")
    ap.add_argument("--repeats", type=int, default=None,
                    help=f"runs of each mode (default {DEFAULT_REPEATS}; 1 with --quick)")
    ap.add_argument("--workers", type=int, default=2, help="--jobs and mpiexec -n (default 2, one per core)")
    ap.add_argument("--quick", action="store_true",
                    help=f"smoke run: {QUICK_SPECIMENS} specimens, 1 repeat (about 15 s)")
    ap.add_argument("--csv", metavar="PATH", help="also write the table as CSV to PATH")
    ap.add_argument("--mpiexec", default=shutil.which("mpiexec"),
                    help="the mpiexec to use (default: the one on PATH)")
    ap.add_argument("--keep", action="store_true", help="keep the ensemble directories (their path is printed)")
    args = ap.parse_args(argv)
    n = args.specimens or (QUICK_SPECIMENS if args.quick else DEFAULT_SPECIMENS)
    repeats = args.repeats or (1 if args.quick else DEFAULT_REPEATS)
    w = args.workers
    if n < w or repeats < 1 or w < 2:
        ap.error("need --specimens >= --workers >= 2 and --repeats >= 1")

    t_start = perf()
    mpi_reason = mpi_check(args.mpiexec, w)
    modes = [m for m in MODES if m != "mpi" or mpi_reason is None]
    runner = Runner(tempfile.mkdtemp(prefix="ncd_throughput_"), w, args.mpiexec, args.keep)
    big = {m: [] for m in modes}
    small = {m: [] for m in modes}
    try:
        for rep in range(repeats):
            for m in modes:
                print(f"[throughput] repeat {rep + 1}/{repeats}: {m}, {n} specimens ...", file=sys.stderr, flush=True)
                big[m].append(runner.run(m, n))
                small[m].append(runner.run(m, 1 if m == "serial" else w))
        ref = big["serial"][0]["dir"]
        checks = {m: [compare_aggregates(ref, r["dir"]) for r in big[m]] for m in modes}
    finally:
        if args.keep:
            print(f"[throughput] ensemble directories kept in {runner.base}", file=sys.stderr)
        runner.cleanup()

    rows = []
    for m in MODES:
        label = {"serial": "serial", "pool": f"--jobs {w}", "mpi": f"mpiexec -n {w}"}[m]
        if m not in modes:
            rows.append({"mode": label, "note": mpi_reason})
            continue
        walls = [r["wall"] for r in big[m]]
        startup = statistics.median(startup_cost(r, m != "serial") for r in small[m])
        corr = [n / (t - startup) for t in walls]
        rows.append({"mode": label, "wall_s": statistics.median(walls), "wall_min_s": min(walls),
                     "wall_max_s": max(walls), "spec_per_s": statistics.median(n / t for t in walls),
                     "startup_s": startup, "spec_per_s_corr": statistics.median(corr),
                     "corr_min": min(corr), "corr_max": max(corr),
                     "in_run_s": statistics.median(r["in_run"] for r in big[m]),
                     "specimen_s": statistics.median(x for r in big[m] for x in r["spec"]),
                     "other_cores": statistics.median(r["other"] for r in big[m]),
                     "aggregate": "reference" if m == "serial" and repeats == 1 else
                     ", ".join(sorted(set(checks[m])))})
    base = rows[0]
    for r in rows:
        if "wall_s" in r:
            r["ratio"] = r["spec_per_s"] / base["spec_per_s"]
            r["ratio_corr"] = r["spec_per_s_corr"] / base["spec_per_s_corr"]

    print(f"\nEnsemble throughput, `ncdtruss ensemble`, default config, lambda = {DISORDER}, 10 x 10: "
          f"{n} specimens per run, median of {repeats} run(s) per mode")
    print(f"goal: ratio vs serial >= {GOAL} on {w} workers (raw = whole command; corrected = start-up "
          f"subtracted)\n")
    head = (f"{'mode':<14} {'wall s':>7} {'min-max s':>11} {'spec/s':>7} {'ratio':>6} {'start-up s':>10} "
            f"{'spec/s corr':>11} {'ratio':>6} {'in-run s':>8} {'s/specimen':>10} {'other':>5}  aggregate vs serial")
    print(head)
    print("-" * len(head))
    for r in rows:
        if "wall_s" not in r:
            print(f"{r['mode']:<14} {r['note']}")
            continue
        print(f"{r['mode']:<14} {r['wall_s']:7.2f} {spread([r['wall_min_s'], r['wall_max_s']]):>11} "
              f"{r['spec_per_s']:7.2f} {r['ratio']:6.2f} {r['startup_s']:10.2f} {r['spec_per_s_corr']:11.2f} "
              f"{r['ratio_corr']:6.2f} {r['in_run_s']:8.2f} {r['specimen_s']:10.3f} {r['other_cores']:5.2f}  "
              f"{r['aggregate']}")
    print("\nstart-up s: 1-specimen-per-worker command less its specimens' own time; spec/s corr = "
          "N / (wall - start-up)\nin-run s: the wall time the command prints (run_ensemble only, no imports "
          "/ PETSc init / exit); s/specimen: median time of one specimen inside the run\nother: cores kept busy "
          "by other processes during the runs (median; > 0.1 means the machine was not quiet)")
    ok = [r for r in rows[1:] if "ratio" in r]
    for r in ok:
        verdict = "meets" if r["ratio"] >= GOAL else "misses"
        print(f"{r['mode']}: raw ratio {r['ratio']:.2f} {verdict} the goal {GOAL} "
              f"(corrected {r['ratio_corr']:.2f}; ideal with the measured per-specimen slow-down "
              f"{w * base['specimen_s'] / r['specimen_s']:.2f})")
    same = all(c in ("identical", "equal") for m in modes for c in checks[m])
    nruns = sum(len(big[m]) for m in modes)
    print(f"aggregate tables of all {nruns} runs: " + ("MATCH (" + ", ".join(sorted({c for m in modes for c in checks[m]}))
                                                      + ")" if same else "DIFFER (see the last column)"))
    print(f"total benchmark time {perf() - t_start:.0f} s")

    if args.csv:
        keys = ["mode", "wall_s", "wall_min_s", "wall_max_s", "spec_per_s", "ratio", "startup_s",
                "spec_per_s_corr", "corr_min", "corr_max", "ratio_corr", "in_run_s", "specimen_s", "other_cores",
                "aggregate", "note"]
        os.makedirs(os.path.dirname(os.path.abspath(args.csv)), exist_ok=True)
        with open(args.csv, "w", newline="") as fh:
            fh.write(f"# ensemble throughput, lambda = {DISORDER}, {n} specimens, {repeats} repeats, "
                     f"{w} workers; medians\n")
            wr = csv.DictWriter(fh, fieldnames=keys, restval="")
            wr.writeheader()
            for r in rows:
                wr.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items() if k in keys})
        print(f"wrote {args.csv}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
