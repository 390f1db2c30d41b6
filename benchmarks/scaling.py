#!/usr/bin/env python
"""Time per loading increment against the number of particles, 10^3 -> 10^6, per solver.

One "increment" is the first loading increment of a λ = 0.5 specimen (C = 1.1, S =
0.005, the defaults otherwise) from its stress-free state to σ22 = -1.5e-4 c0/ax,

    ncdtruss run -q -o TMPDIR --set specimen.nx=n --set specimen.ny=n \\
        --set 'load.targets=[0,-0.00015]' --set load.increments=1 [solver options]

for n = 32, 100, 316, 1000 (N = n^2 ≈ 1e3, 1e4, 1e5, 1e6 particles) and several linear
solvers (the table's first block prints each one's options verbatim; `--config` adds
your own):

    lu          --set solver.linear=lu                 PETSc's serial LU, the package's default
                                                       ordering (AMD since commit 1ce0431)
    lu-nd       ... -ncd_pc_factor_mat_ordering_type nd    PETSc's own default ordering
    lu-amd      ... -ncd_pc_factor_mat_ordering_type amd   (the same as lu: not in the default set)
    mumps       --set solver.linear=mumps              MUMPS LU (its own ordering)
    gamg        --set solver.linear=gamg               GMRES + GAMG, rigid-body near-null space
    cg-gamg     ... -ncd_ksp_type cg                   CG instead of GMRES (the Jacobian is not
                                                       symmetric under stress control: a failed
                                                       solve shows as a MUMPS fallback)
    gamg-thr    ... -ncd_pc_gamg_threshold 0.01        GAMG dropping weak graph edges

Other GAMG variants tried at 1e5 particles (one run each, so within the noise):
``-ncd_pc_gamg_threshold`` 0 / 0.001 / 0.02, ``-ncd_pc_gamg_agg_nsmooths 0``,
``-ncd_pc_gamg_square_graph 0``, ``-ncd_mg_levels_ksp_max_it 1``,
``-ncd_snes_lag_preconditioner 2``, ``-ncd_pc_gamg_coarse_eq_limit 2000``: none was
faster than gamg beyond the noise; nsmooths 0 and square_graph 0 were 2x slower,
``-ncd_mg_levels_pc_type sor`` needed a MUMPS fallback, and ``-ncd_snes_ksp_ew``
(Eisenstat-Walker) makes Newton stall (GMRES stops after one iteration, the line search
fails, the load step is halved and the run goes down the descent path): > 900 s.

Every run is a subprocess of its own, so that its peak RSS is its own (os.wait4's
ru_maxrss). The subprocess is ``ncdtruss run`` itself, started through this file
(``scaling.py --child ...``: it calls ``ncdtruss.cli.main`` on the same arguments after
wrapping ``Runner`` and ``initial_moduli`` with timestamps; nothing else differs), which
splits the run's time without a second run or PETSc's log:

    startup    interpreter, imports, config, PETSc initialisation
    setup      specimen + bonds (Runner()), then all of the run before state 0 is
               recorded: the first topology (DOF map, pattern, matrix, SNES), the t = 0
               moduli ("moduli": one linear solve on the initial tangent; under GAMG on
               Newton's own KSP, whose hierarchy the increment then reuses; for a direct
               solver a factorization on the KSP with prefix ncd_descent_, which the
               ncd_ options above do not reach) and
               Newton at σ = 0 (0 iterations: the stress-free state is in equilibrium)
    increment  state 0 recorded -> increment 1 done: Newton at σ = -1.5e-4 on the
               existing topology plus the attach-detach update (with the records)
    run        summary.json's wall_time_s (moduli + state 0 + increment + bookkeeping)
    proc       the whole subprocess, as a user waits for it (also writes the run folder)

Newton iterations are "state 0 + increment"; fallbacks are topologies whose Krylov
solve failed and went on with MUMPS (summary.json's linear_fallbacks). Each cell is
the median of ``--repeats`` runs (default 3 below 1e5 particles, 1 from 1e5 up, 316 x 316
counting as 1e5), the
configurations interleaved within a size. Each run has a ``--timeout`` (900 s): a run
past it is killed and shown as "timeout", a failing one as "failed", and the
configuration is not run at larger sizes. Direct solvers are not run at 1e6 particles
unless ``--all`` (they are listed as skipped).

Then: the best configuration per size (by increment time), the crossover N between
each direct solver and gamg, and the exponent p of time ∝ N^p, least squares on log-log
over the sizes run, for the best configuration per size and for gamg alone (goal of
the issue: p <= 1.2), with the local slopes between successive sizes.

Strong scaling (``--strong``, default on): the same increment with gamg on ``mpiexec
-n 1`` and ``mpiexec -n 2`` at ``--strong-size`` (1000: 10^6 particles); wall times,
speedup and efficiency, and peak RSS per rank (every rank reports its own ru_maxrss;
the table gives the largest rank and the sum over ranks).

"other" is the number of cores other processes kept busy during a run (from /proc/stat
less this benchmark's children): above ~0.2 the machine was not quiet and the times of
that run are inflated. All figures are medians on a shared, noisy 2-core machine;
expect 10-20 % noise, more on the small sizes and on single runs.

    .venv/bin/python benchmarks/scaling.py                  # the full table, ~20-25 min (estimated)
    .venv/bin/python benchmarks/scaling.py --quick          # 32, 100; gamg + lu (< 1 min)
    .venv/bin/python benchmarks/scaling.py --sizes 32,100,316 --csv output/bench/scaling
    .venv/bin/python benchmarks/scaling.py --sizes 1000 --configs gamg,gamg-thr --no-strong
    .venv/bin/python benchmarks/scaling.py --config 'sor=--set solver.linear=gamg -ncd_mg_levels_pc_type sor'

Run time: ``--sizes 32,100,316 --strong-size 316`` (every configuration, 1e3-1e5, and
the strong scaling at 1e5) took 4.5 min on the shared 2-core machine, ``--quick`` 25 s.
The default adds the 1e6 runs, not measured here: extrapolated from 1e5 (p ≈ 1.1-1.2),
~3 min and 5-8 GB per gamg run and ~5 min for the strong-scaling pair (~12 GB over both
ranks), ~20-25 min in all. Run it on an otherwise idle machine.

The script sets OMP_NUM_THREADS=OPENBLAS_NUM_THREADS=1 and, for mpiexec as root, Open
MPI's OMPI_ALLOW_RUN_AS_ROOT* and oversubscribe variables unless they are set.
"""
from __future__ import annotations

import time

_T0 = time.perf_counter()  # the child's clock starts here (see child())

import argparse  # noqa: E402
import csv  # noqa: E402
import glob  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
import resource  # noqa: E402
import shlex  # noqa: E402
import shutil  # noqa: E402
import signal  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402

for _k, _v in (("OMP_NUM_THREADS", "1"), ("OPENBLAS_NUM_THREADS", "1"), ("OMPI_ALLOW_RUN_AS_ROOT", "1"),
               ("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1"), ("OMPI_MCA_rmaps_base_oversubscribe", "1")):
    os.environ.setdefault(_k, _v)

perf = time.perf_counter
CLK_TCK = os.sysconf("SC_CLK_TCK")

SIGMA = -0.00015            # the increment's target, c0/ax
DISORDER = 0.5
CONNECTIVITY = 1.1
SIZES = (32, 100, 316, 1000)
QUICK_SIZES = (32, 100)
DIRECT_DECADE = 6           # direct solvers skipped from 1e6 particles (1000 x 1000) unless --all
GOAL_P = 1.2
BASE = ["--set", f"specimen.disorder={DISORDER}", "--set", f"specimen.connectivity={CONNECTIVITY}",
        "--set", f"load.targets=[0,{SIGMA}]", "--set", "load.increments=1"]
# name -> (options passed verbatim to ncdtruss run, direct solver?)
CONFIGS = {
    "lu": ("--set solver.linear=lu", True),
    "lu-nd": ("--set solver.linear=lu -ncd_pc_factor_mat_ordering_type nd", True),
    "lu-amd": ("--set solver.linear=lu -ncd_pc_factor_mat_ordering_type amd", True),
    "mumps": ("--set solver.linear=mumps", True),
    "gamg": ("--set solver.linear=gamg", False),
    "cg-gamg": ("--set solver.linear=gamg -ncd_ksp_type cg", False),
    "gamg-thr": ("--set solver.linear=gamg -ncd_pc_gamg_threshold 0.01", False),
}
QUICK_CONFIGS = ("gamg", "lu")
REF = "gamg"                # the configuration fitted on its own and used for strong scaling


# ----------------------------------------------------------------------------------------
# the child: `ncdtruss run` with timestamps
# ----------------------------------------------------------------------------------------
def _maxrss_kb() -> int:
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)  # KB on Linux


def child(prefix, argv) -> int:
    """Run ``ncdtruss.cli.main(argv)`` and write ``prefix.rank<r>.json`` with the times (s,
    from this process's first line), the peak RSS (KB) and the Newton iterations at each
    mark. The wrappers only record; if the package's internals moved, the marks that
    cannot be taken are missing and the parent shows n/a."""
    marks, its = {}, {}

    def mark(name, runner=None):
        if name not in marks:
            marks[name] = (perf() - _T0, _maxrss_kb())
            if runner is not None:
                its[name] = int(getattr(runner, "newton_total", -1))

    mark("start")
    import ncdtruss.cli as cli
    patched = []
    try:
        import ncdtruss.runner as nr

        class _States:
            def on_state(self, runner, row):
                mark("state0", runner)

        def _hook(runner, done, total):
            if done == 1:
                mark("increment1", runner)

        base_runner = nr.Runner

        class TimedRunner(base_runner):
            def __init__(self, *a, **kw):
                mark("init_start")
                super().__init__(*a, **kw)
                mark("init_end")
                self.observers.append(_States())
                self.hooks.insert(0, _hook)  # before the run writer's flush

            def run(self, *a, **kw):
                mark("run_start")
                try:
                    return super().run(*a, **kw)
                finally:
                    mark("run_end", self)

        nr.Runner = TimedRunner
        patched.append("Runner")
        base_moduli = nr.initial_moduli

        def timed_moduli(*a, **kw):
            mark("moduli_start")
            try:
                return base_moduli(*a, **kw)
            finally:
                mark("moduli_end")

        nr.initial_moduli = timed_moduli
        patched.append("initial_moduli")
    except Exception as e:  # pragma: no cover - the package changed: total times only
        print(f"scaling.py --child: no phase timings ({type(e).__name__}: {e})", file=sys.stderr)
    rc = 1
    try:
        rc = cli.main(argv)
    finally:
        mark("end")
        rank = 0
        try:
            from ncdtruss._petsc import get_petsc
            rank = get_petsc().COMM_WORLD.getRank()
        except Exception:
            rank = int(os.environ.get("OMPI_COMM_WORLD_RANK", os.environ.get("PMI_RANK", "0")))
        with open(f"{prefix}.rank{rank}.json", "w") as fh:
            json.dump({"marks": marks, "its": its, "rc": rc, "rank": rank, "patched": patched}, fh)
    return rc


# ----------------------------------------------------------------------------------------
# the parent: one run in a subprocess
# ----------------------------------------------------------------------------------------
def busy_cpu_s():
    """CPU seconds the whole machine has spent busy since boot (all processes, all cores)."""
    with open("/proc/stat") as fh:
        f = [int(x) for x in fh.readline().split()[1:]]
    return (sum(f[:8]) - f[3] - f[4]) / CLK_TCK


def session_pids(sid):
    """Processes of session ``sid`` (the run we started: mpiexec and its ranks)."""
    pids = []
    for d in glob.glob("/proc/[0-9]*/stat"):
        try:
            with open(d) as fh:
                s = fh.read()
            fields = s[s.rindex(")") + 2:].split()
            if int(fields[3]) == sid:
                pids.append(int(d.split("/")[2]))
        except (OSError, ValueError, IndexError):
            continue
    return pids


def kill_session(pid):
    """SIGTERM to the run's process group (mpiexec forwards it to its ranks), then SIGKILL
    to whatever of the run's session is left after 5 s."""
    try:
        os.killpg(pid, signal.SIGTERM)
    except OSError:
        pass
    t = perf()
    while perf() - t < 5:
        if not [p for p in session_pids(pid) if p != pid]:
            break
        time.sleep(0.2)
    for p in session_pids(pid):
        try:
            os.kill(p, signal.SIGKILL)
        except OSError:
            pass


def phases(m):
    """Phase durations (s) from one rank's marks; None where a mark is missing."""
    def t(a, b):
        if a in m and b in m:
            return m[b][0] - m[a][0]
        return None

    build = t("init_start", "init_end")      # Runner(): specimen, bonds, Verlet list
    before0 = t("run_start", "state0")       # first topology, moduli, Newton at 0 (any order)
    moduli = t("moduli_start", "moduli_end")  # initial_moduli's own time (its solve, its topology if any)
    return {"startup": m["init_start"][0] if "init_start" in m else None,
            "build": build, "moduli": moduli,
            "state0": before0 - moduli if before0 is not None and moduli is not None else before0,
            "setup": build + before0 if build is not None and before0 is not None else None,
            "increment": t("state0", "increment1")}


class Bench:
    def __init__(self, timeout, keep, mpiexec):
        self.timeout = timeout
        self.keep = keep
        self.mpiexec = mpiexec
        self.base = tempfile.mkdtemp(prefix="ncd_scaling_")

    def command(self, n, opts, ranks=None, outdir="TMPDIR", timing=None):
        args = ["run", "-q", "-o", outdir, "--set", f"specimen.nx={n}", "--set", f"specimen.ny={n}"] \
            + BASE + shlex.split(opts)
        if timing is None:  # the command a user would type
            cmd = ["ncdtruss"] + args
        else:
            cmd = [sys.executable, os.path.abspath(__file__), "--child", timing, "--"] + args
        if ranks is not None:
            cmd = [self.mpiexec, "-n", str(ranks)] + cmd
        return cmd

    def run(self, n, opts, ranks=None):
        """One run: dict of status, times, Newton iterations, fallbacks, peak RSS."""
        work = tempfile.mkdtemp(dir=self.base)
        outdir, timing = os.path.join(work, "run"), os.path.join(work, "timing")
        cmd = self.command(n, opts, ranks, outdir, timing)
        with open(os.path.join(work, "stdout"), "w") as fo, open(os.path.join(work, "stderr"), "w") as fe:
            b0, t0 = busy_cpu_s(), perf()
            p = subprocess.Popen(cmd, stdout=fo, stderr=fe, stdin=subprocess.DEVNULL, start_new_session=True)
            box = {}
            th = threading.Thread(target=lambda: box.update(r=os.wait4(p.pid, 0)), daemon=True)
            th.start()
            th.join(self.timeout)
            timed_out = th.is_alive()
            if timed_out:
                kill_session(p.pid)
                th.join()
            wall = perf() - t0
            busy = busy_cpu_s() - b0
        _, status, ru = box["r"]
        p.returncode = os.waitstatus_to_exitcode(status)  # reaped here, not by Popen
        own = ru.ru_utime + ru.ru_stime  # CPU of the run (mpiexec and its reaped ranks included)
        res = {"proc": wall, "rss_kb": ru.ru_maxrss, "other": max(0.0, busy - own) / wall if wall > 0 else 0.0,
               "rc": p.returncode}
        ranks_json = []
        for f in sorted(glob.glob(timing + ".rank*.json")):
            with open(f) as fh:
                ranks_json.append(json.load(fh))
        ranks_json.sort(key=lambda r: r["rank"])
        if ranks_json:
            res.update(phases(ranks_json[0]["marks"]))
            r0 = ranks_json[0]
            if "state0" in r0["its"]:
                res["its0"] = r0["its"]["state0"]
                if "increment1" in r0["its"]:
                    res["its_inc"] = r0["its"]["increment1"] - r0["its"]["state0"]
            res["rank_rss_kb"] = [max(v[1] for v in r["marks"].values()) for r in ranks_json]
            if "init_end" in r0["marks"]:
                res["setup_rss_kb"] = max(r["marks"].get("state0", r["marks"]["init_end"])[1] for r in ranks_json)
        summ = os.path.join(outdir, "summary.json")
        if os.path.exists(summ):
            with open(summ) as fh:
                s = json.load(fh)
            res.update(run=s.get("wall_time_s"), its=s.get("newton_iterations"), fallbacks=s.get("linear_fallbacks"),
                       processes=s.get("processes"), particles=s.get("particles"), bonds=s.get("initial_bonds"),
                       outcome=s.get("outcome"))
        if timed_out:
            res["status"] = "timeout"
        elif p.returncode != 0 and res.get("outcome") in (None, "solver_failure", "running"):
            with open(os.path.join(work, "stderr")) as fh:
                tail = fh.read().strip().splitlines()[-3:]
            res["status"] = "failed"
            res["why"] = (f"killed by signal {-p.returncode}, not by this benchmark" if p.returncode < 0
                          else f"exit {p.returncode}: " + " | ".join(tail)[-300:])
        else:
            res["status"] = "ok" if res.get("outcome") == "completed" else str(res.get("outcome"))
        if not self.keep:
            shutil.rmtree(work, ignore_errors=True)
        return res

    def cleanup(self):
        if not self.keep:
            shutil.rmtree(self.base, ignore_errors=True)


NUMERIC = ("proc", "run", "startup", "build", "moduli", "state0", "setup", "increment", "its", "its0",
           "its_inc", "fallbacks", "rss_kb", "setup_rss_kb", "other")


def combine(runs):
    """Median of every numeric field over the repeats (the per-rank RSS lists elementwise)."""
    out = dict(runs[-1])
    ok = [r for r in runs if r["status"] in ("ok",)]
    use = ok or runs
    for k in NUMERIC:
        vals = [r[k] for r in use if r.get(k) is not None]
        out[k] = statistics.median(vals) if vals else None
    if all("rank_rss_kb" in r for r in use):
        out["rank_rss_kb"] = [statistics.median(v) for v in zip(*[r["rank_rss_kb"] for r in use])]
    out["times"] = [r.get("increment") for r in use]
    out["repeats"] = len(use)
    bad = [r for r in runs if r["status"] != "ok"]
    out["status"] = bad[0]["status"] if bad else "ok"
    if bad and bad[0].get("why"):
        out["why"] = bad[0]["why"]
    return out


# ----------------------------------------------------------------------------------------
# analysis and tables
# ----------------------------------------------------------------------------------------
def fit_exponent(ns, ts):
    """p and prefactor of t = a N^p by least squares on log-log; None for < 2 points."""
    pts = [(math.log(n), math.log(t)) for n, t in zip(ns, ts) if t and t > 0]
    if len(pts) < 2:
        return None
    mx = sum(x for x, _ in pts) / len(pts)
    my = sum(y for _, y in pts) / len(pts)
    sxx = sum((x - mx) ** 2 for x, _ in pts)
    if sxx == 0:
        return None
    return sum((x - mx) * (y - my) for x, y in pts) / sxx


def local_slopes(ns, ts):
    out = []
    for (n1, t1), (n2, t2) in zip(zip(ns, ts), list(zip(ns, ts))[1:]):
        if t1 and t2 and t1 > 0 and t2 > 0:
            out.append(f"{fmt_n(n1)}->{fmt_n(n2)} {math.log(t2 / t1) / math.log(n2 / n1):.2f}")
    return ", ".join(out)


def crossover(ns, a, b):
    """First N where b becomes faster than a (log-log interpolation between sizes), as text."""
    pts = [(n, ta, tb) for n, ta, tb in zip(ns, a, b) if ta and tb]
    if len(pts) < 1:
        return "n/a"
    if pts[0][2] < pts[0][1]:
        return f"below {fmt_n(pts[0][0])} (gamg already faster)"
    for (n1, a1, b1), (n2, a2, b2) in zip(pts, pts[1:]):
        if b2 < a2:
            r1, r2 = math.log(b1 / a1), math.log(b2 / a2)
            x = math.log(n1) + r1 / (r1 - r2) * (math.log(n2) - math.log(n1))
            return f"N ≈ {fmt_n(math.exp(x))} (between {fmt_n(n1)} and {fmt_n(n2)})"
    return f"not within the sizes run (direct still faster at {fmt_n(pts[-1][0])})"


def decade(n):
    """The nominal decade of an n x n specimen: 316 x 316 is 1e5."""
    return int(round(math.log10(n * n)))


def fmt_n(n):
    e = int(math.floor(math.log10(n)))
    m = n / 10**e
    if round(m, 1) >= 10:
        m, e = m / 10, e + 1
    return f"{m:.1f}e{e}" if abs(m - round(m)) > 0.05 else f"{int(round(m))}e{e}"


def f_s(v, w=8):
    if v is None:
        return f"{'n/a':>{w}}"
    return f"{v:{w}.3f}" if v < 10 else f"{v:{w}.1f}" if v < 1000 else f"{v:{w}.0f}"


def f_gb(kb, w=6):
    return f"{'n/a':>{w}}" if kb is None else f"{kb / 2**20:{w}.2f}"


def f_i(v, w=4):
    return f"{'n/a':>{w}}" if v is None else f"{int(round(v)):{w}d}"


def print_configs(configs):
    print("solver configurations (options appended verbatim to the ncdtruss run command below):")
    for name in configs:
        opts, direct = CONFIGS[name]
        print(f"  {name:<10} {opts}{'   [direct]' if direct else ''}")
    print()


def print_runs(table, sizes, configs, skipped):
    head = (f"{'n x n':>11} {'N':>7} {'config':<10} {'setup s':>8} {'moduli':>7} {'incr s':>8} {'run s':>8} {'proc s':>8} "
            f"{'its 0+1':>7} {'RSS GB':>6} {'fb':>3} {'rep':>3} {'other':>5}  status")
    print(head)
    print("-" * len(head))
    for n in sizes:
        for c in configs:
            r = table.get((n, c))
            label = f"{n:>4} x {n:<4} {fmt_n(n * n):>7} {c:<10}"
            if r is None:
                why = skipped.get((n, c))
                if why:
                    print(f"{label} {'':>70}  skipped: {why}")
                continue
            its = f"{f_i(r.get('its0'), 2).strip()}+{f_i(r.get('its_inc'), 2).strip()}" \
                if r.get("its0") is not None and r.get("its_inc") is not None else f_i(r.get("its"), 7).strip()
            st = r["status"] + (f" ({r['why']})" if r.get("why") else "")
            print(f"{label} {f_s(r.get('setup'))} {f_s(r.get('moduli'), 7)} {f_s(r.get('increment'))} {f_s(r.get('run'))} {f_s(r.get('proc'))} "
                  f"{its:>7} {f_gb(r.get('rss_kb'))} {f_i(r.get('fallbacks'), 3)} {r['repeats']:>3} "
                  f"{r['other']:5.2f}  {st}")
        print()


def ok(r):
    return r is not None and r["status"] == "ok" and r.get("increment") is not None


def best_per_size(table, sizes, configs):
    rows = []
    for n in sizes:
        cand = sorted(((table[(n, c)]["increment"], c) for c in configs if ok(table.get((n, c)))))
        if not cand:
            continue
        t, c = cand[0]
        r = table[(n, c)]
        runner_up = f"{cand[1][1]} x{cand[1][0] / t:.2f}" if len(cand) > 1 else "-"
        tot = sorted(((table[(n, k)]["run"], k) for k in configs if ok(table.get((n, k)))
                      and table[(n, k)].get("run") is not None))
        rows.append({"n": n, "N": n * n, "config": c, "increment_s": t, "setup_s": r.get("setup"),
                     "run_s": r.get("run"), "rss_gb": (r.get("rss_kb") or 0) / 2**20, "runner_up": runner_up,
                     "best_total": tot[0][1] if tot else "-"})
    return rows


def print_best(rows):
    print("best configuration per size (by increment time):")
    head = f"{'n x n':>11} {'N':>7} {'best':<10} {'incr s':>8} {'setup s':>8} {'run s':>8} {'RSS GB':>6}  " \
           f"{'runner-up (x slower)':<22} best by run s"
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['n']:>4} x {r['n']:<4} {fmt_n(r['N']):>7} {r['config']:<10} {f_s(r['increment_s'])} "
              f"{f_s(r['setup_s'])} {f_s(r['run_s'])} {r['rss_gb']:6.2f}  {r['runner_up']:<22} {r['best_total']}")
    print()


def fits(table, sizes, configs, best):
    out = []

    def add(label, pts):
        ns = [p[0] for p in pts]
        for key, name in (("increment", "increment"), ("setup", "setup"), ("run", "run (summary)")):
            ts = [p[1].get(key) for p in pts]
            p = fit_exponent(ns, ts)
            out.append({"series": label, "time": name, "sizes": len([t for t in ts if t]),
                        "p": p, "local": local_slopes(ns, ts),
                        "goal": "" if p is None or key != "increment" else ("meets" if p <= GOAL_P else "misses")})

    add("best per size", [(r["N"], table[(r["n"], r["config"])]) for r in best])
    for c in configs:
        add(c, [(n * n, table[(n, c)]) for n in sizes if ok(table.get((n, c)))])
    return out


def print_fits(rows):
    print(f"exponent p of time ∝ N^p (least squares on log-log; goal of the issue for the increment: p <= {GOAL_P}):")
    head = f"{'series':<14} {'time':<14} {'sizes':>5} {'p':>6}  {'goal':<6} local slopes"
    print(head)
    print("-" * len(head))
    for r in rows:
        p = "n/a" if r["p"] is None else f"{r['p']:.2f}"
        print(f"{r['series']:<14} {r['time']:<14} {r['sizes']:>5} {p:>6}  {r['goal']:<6} {r['local']}")
    print()


def print_strong(rows, n):
    print(f"strong scaling: {n} x {n} ({fmt_n(n * n)} particles), {REF} ({CONFIGS[REF][0]}), mpiexec -n K; "
          "speedup = T(1)/T(K), efficiency = speedup / K")
    head = (f"{'ranks':>5} {'setup s':>8} {'incr s':>8} {'run s':>8} {'proc s':>8} {'S incr':>6} {'E incr':>6} "
            f"{'S run':>6} {'E run':>6} {'its 0+1':>7} {'RSS/rank max GB':>15} {'sum GB':>6} {'other':>5}  status")
    print(head)
    print("-" * len(head))
    for r in rows:
        rr = r.get("rank_rss_kb") or []
        top = max(rr) if rr else r.get("rss_kb")  # a killed run: wait4's, the largest process of the tree
        its = f"{f_i(r.get('its0'), 2).strip()}+{f_i(r.get('its_inc'), 2).strip()}" \
            if r.get("its0") is not None and r.get("its_inc") is not None else "n/a"

        def g(k, fmt="{:6.2f}"):
            return fmt.format(r[k]) if r.get(k) is not None else f"{'n/a':>6}"

        print(f"{r['ranks']:>5} {f_s(r.get('setup'))} {f_s(r.get('increment'))} {f_s(r.get('run'))} "
              f"{f_s(r.get('proc'))} {g('S_incr')} {g('E_incr')} {g('S_run')} {g('E_run')} {its:>7} "
              f"{f_gb(top, 15)} {f_gb(sum(rr) if rr else None)} {r['other']:5.2f}  "
              f"{r['status']}" + (f" ({r['why']})" if r.get("why") else ""))
    print("RSS/rank: each rank's own ru_maxrss (the subprocess ncdtruss, not mpiexec); sum: over the ranks")
    print()


def write_csv(path, rows, keys, note):
    with open(path, "w", newline="") as fh:
        fh.write(f"# {note}\n")
        wr = csv.DictWriter(fh, fieldnames=keys, restval="", extrasaction="ignore")
        wr.writeheader()
        for r in rows:
            wr.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items() if k in keys})


# ----------------------------------------------------------------------------------------
def parse_args(argv):
    ap = argparse.ArgumentParser(
        description="Time per loading increment (and setup, peak RSS, Newton iterations) against the number "
                    "of particles N = n x n, 1e3 -> 1e6, for several linear solvers; fitted exponents of "
                    "time ~ N^p; strong scaling of gamg on 1 vs 2 MPI ranks. Medians of subprocess runs.",
        epilog="configurations: " + "; ".join(f"{k}: {v[0]}" for k, v in CONFIGS.items()))
    ap.add_argument("--sizes", help="comma-separated n (specimen n x n; default 32,100,316,1000)")
    ap.add_argument("--configs", help=f"comma-separated configurations (default all but lu-amd: {','.join(CONFIGS)})")
    ap.add_argument("--config", action="append", default=[], metavar="NAME=OPTIONS",
                    help="add a configuration, e.g. 'thr02=--set solver.linear=gamg -ncd_pc_gamg_threshold 0.02' "
                         "(an option --set solver.linear=lu|mumps marks it direct)")
    ap.add_argument("--repeats", type=int, help="runs per cell (default 3 below 1e5 particles, 1 from 1e5 up)")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per run before it is killed (default 900)")
    ap.add_argument("--all", action="store_true", help="also run the direct solvers at 1e6 particles")
    ap.add_argument("--strong", dest="strong", action="store_true", default=True,
                    help="strong scaling of gamg on mpiexec -n 1 and -n 2 (default on)")
    ap.add_argument("--no-strong", dest="strong", action="store_false", help="skip the strong scaling")
    ap.add_argument("--strong-size", type=int, help="n of the strong-scaling specimen (default 1000; 100 with --quick)")
    ap.add_argument("--ranks", default="1,2", help="MPI ranks of the strong scaling (default 1,2)")
    ap.add_argument("--quick", action="store_true", help="smoke run: sizes 32,100, gamg + lu, strong scaling at 100")
    ap.add_argument("--csv", metavar="DIR", help="write runs.csv, best.csv, fits.csv, strong.csv to DIR")
    ap.add_argument("--mpiexec", default=shutil.which("mpiexec"), help="the mpiexec to use (default: on PATH)")
    ap.add_argument("--keep", action="store_true", help="keep the run folders (the path is printed)")
    return ap, ap.parse_args(argv)


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--child"]:
        sep = argv.index("--")
        return child(argv[1], argv[sep + 1:])
    ap, args = parse_args(argv)
    for spec in args.config:
        name, _, opts = spec.partition("=")
        if not name or not opts:
            ap.error(f"--config {spec!r}: expected NAME=OPTIONS")
        toks = shlex.split(opts)
        direct = any(t in ("solver.linear=lu", "solver.linear=mumps") for t in toks)
        CONFIGS[name.strip()] = (opts.strip(), direct)
    sizes = [int(s) for s in args.sizes.split(",")] if args.sizes else list(QUICK_SIZES if args.quick else SIZES)
    if args.configs:
        configs = [c.strip() for c in args.configs.split(",")]
    elif args.quick:
        configs = list(QUICK_CONFIGS)
    else:
        configs = [c for c in CONFIGS if c != "lu-amd"]  # lu-amd = lu (AMD is the default)
    configs += [s.partition("=")[0].strip() for s in args.config if s.partition("=")[0].strip() not in configs]
    bad = [c for c in configs if c not in CONFIGS]
    if bad:
        ap.error(f"unknown configuration(s) {bad}; known: {', '.join(CONFIGS)}")
    strong_n = args.strong_size or (100 if args.quick else 1000)
    ranks = [int(k) for k in args.ranks.split(",")]

    t_start = perf()
    bench = Bench(args.timeout, args.keep, args.mpiexec)
    print(f"ncdtruss scaling: one loading increment 0 -> sigma22 = {SIGMA} c0/ax, lambda = {DISORDER}, "
          f"C = {CONNECTIVITY}; {os.cpu_count()} cores, load average at start "
          f"{os.getloadavg()[0]:.2f}; {time.strftime('%Y-%m-%d %H:%M')}")
    print("command: " + shlex.join(bench.command("n", "", None))
          + " [config options]\n")
    print_configs(configs)

    table, skipped, dead = {}, {}, {}
    try:
        for n in sizes:
            reps = args.repeats or (3 if decade(n) < 5 else 1)
            todo = []
            for c in configs:
                if c in dead:
                    skipped[(n, c)] = f"{dead[c]} at n = {[k for k in sizes if (k, c) in table][-1]}"
                elif CONFIGS[c][1] and decade(n) >= DIRECT_DECADE and not args.all:
                    skipped[(n, c)] = "direct solver at 1e6 particles (--all runs it)"
                else:
                    todo.append(c)
            for (nn, c), why in skipped.items():
                if nn == n:
                    print(f"[scaling] {n} x {n} {c}: skipped ({why})", file=sys.stderr, flush=True)
            runs = {c: [] for c in todo}
            for rep in range(reps):
                for c in todo:
                    if runs[c] and runs[c][-1]["status"] in ("timeout", "failed"):
                        continue  # do not repeat a run that timed out or failed
                    r = bench.run(n, CONFIGS[c][0])
                    runs[c].append(r)
                    print(f"[scaling] {n} x {n} {c} {rep + 1}/{reps}: {r['status']}, setup {f_s(r.get('setup')).strip()} s, "
                          f"increment {f_s(r.get('increment')).strip()} s, proc {r['proc']:.1f} s, "
                          f"RSS {f_gb(r.get('rss_kb')).strip()} GB", file=sys.stderr, flush=True)
            for c in todo:
                table[(n, c)] = combine(runs[c])
                if table[(n, c)]["status"] in ("timeout", "failed"):
                    dead[c] = table[(n, c)]["status"]

        strong = []
        if args.strong:
            if not args.mpiexec:
                print("[scaling] strong scaling skipped: no mpiexec", file=sys.stderr)
            else:
                reps = args.repeats or (3 if decade(strong_n) < 5 else 1)
                runs = {k: [] for k in ranks}
                for rep in range(reps):
                    for k in ranks:
                        if runs[k] and runs[k][-1]["status"] in ("timeout", "failed"):
                            continue
                        r = bench.run(strong_n, CONFIGS[REF][0], ranks=k)
                        runs[k].append(r)
                        print(f"[scaling] strong {strong_n} x {strong_n} mpiexec -n {k} {rep + 1}/{reps}: {r['status']}, "
                              f"increment {f_s(r.get('increment')).strip()} s, proc {r['proc']:.1f} s",
                              file=sys.stderr, flush=True)
                for k in ranks:
                    r = combine(runs[k])
                    r["ranks"] = k
                    strong.append(r)
                base = strong[0] if strong and strong[0]["status"] == "ok" else None
                for r in strong:
                    if base is None or r["status"] != "ok":
                        continue
                    for key, tag in (("increment", "incr"), ("run", "run")):
                        if r.get(key) and base.get(key):
                            sp = base[key] / r[key] * 1.0
                            r[f"S_{tag}"] = sp
                            r[f"E_{tag}"] = sp * base["ranks"] / r["ranks"]
    finally:
        if args.keep:
            print(f"[scaling] run folders kept in {bench.base}", file=sys.stderr)
        bench.cleanup()

    print("per size x configuration (medians over 'rep' runs): setup = specimen + bonds + first topology + "
          "t=0 moduli + Newton at 0,\nof which moduli = the moduli's linear solve; incr = the loading increment; "
          "run = summary.json "
          "wall_time_s; proc = whole subprocess; its = Newton iterations state 0 + increment;\nRSS = peak "
          "resident set of the run; fb = linear fallbacks to MUMPS\n")
    print_runs(table, sizes, configs, skipped)
    best = best_per_size(table, sizes, configs)
    print_best(best)
    for c in configs:
        if CONFIGS[c][1] and c != REF and REF in configs:
            ns = [n * n for n in sizes if ok(table.get((n, c))) and ok(table.get((n, REF)))]
            a = [table[(int(round(math.sqrt(N))), c)]["increment"] for N in ns]
            b = [table[(int(round(math.sqrt(N))), REF)]["increment"] for N in ns]
            print(f"crossover {c} -> {REF} (increment time): {crossover(ns, a, b)}")
    print()
    fit_rows = fits(table, sizes, configs, best)
    print_fits(fit_rows)
    if args.strong and strong:
        print_strong(strong, strong_n)
    print(f"total benchmark time {perf() - t_start:.0f} s")

    if args.csv:
        os.makedirs(args.csv, exist_ok=True)
        rows = []
        for (n, c), r in table.items():
            rows.append(dict(r, n=n, N=n * n, config=c, options=CONFIGS[c][0], rss_gb=(r.get("rss_kb") or 0) / 2**20))
        for (n, c), why in skipped.items():
            rows.append({"n": n, "N": n * n, "config": c, "options": CONFIGS[c][0], "status": "skipped", "why": why})
        keys = ["n", "N", "config", "options", "status", "setup", "increment", "run", "proc", "startup", "build",
                "moduli", "state0", "its0", "its_inc", "its", "fallbacks", "rss_gb", "rss_kb", "setup_rss_kb",
                "repeats", "other", "particles", "bonds", "why"]
        note = f"one increment to sigma22 = {SIGMA}, lambda = {DISORDER}; times in s, medians over 'repeats'"
        write_csv(os.path.join(args.csv, "runs.csv"), sorted(rows, key=lambda r: (r["n"], configs.index(r["config"]))),
                  keys, note)
        write_csv(os.path.join(args.csv, "best.csv"), best, list(best[0]) if best else ["n"], note)
        write_csv(os.path.join(args.csv, "fits.csv"), fit_rows, ["series", "time", "sizes", "p", "goal", "local"], note)
        if strong:
            srows = [dict(r, rss_rank_max_gb=max(r.get("rank_rss_kb") or [0]) / 2**20,
                          rss_sum_gb=sum(r.get("rank_rss_kb") or [0]) / 2**20) for r in strong]
            write_csv(os.path.join(args.csv, "strong.csv"), srows,
                      ["ranks", "status", "setup", "increment", "run", "proc", "S_incr", "E_incr", "S_run", "E_run",
                       "its0", "its_inc", "rss_rank_max_gb", "rss_sum_gb", "other"],
                      f"strong scaling, {strong_n} x {strong_n}, {CONFIGS[REF][0]}")
        print(f"wrote {args.csv}/runs.csv, best.csv, fits.csv" + (", strong.csv" if strong else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
