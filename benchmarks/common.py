"""What the benchmarks share: timing (medians over repeats, PETSc's event log), peak RSS,
the machine-load note, configurations of a size, runs in a subprocess (the CLI, or
``driver.Run`` with timestamps: ``python benchmarks/common.py --child ...``), aligned
tables and their CSV, the fitted exponent. Speed is measured here, quoted as medians on a
shared 2-core machine (10-20 % noise), never asserted."""
import argparse
import json
import math
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# as `make` does: one BLAS/OpenMP thread, mpiexec allowed as root and on 2 cores
for _k, _v in (("OMP_NUM_THREADS", "1"), ("OPENBLAS_NUM_THREADS", "1"), ("OMPI_ALLOW_RUN_AS_ROOT", "1"),
               ("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1"), ("OMPI_MCA_rmaps_base_oversubscribe", "1")):
    os.environ.setdefault(_k, _v)
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

perf = time.perf_counter
T0 = perf()
NCDTRUSS = [sys.executable, "-m", "ncdtruss"]


def median(xs):
    v = [float(x) for x in xs if x is not None and math.isfinite(x)]
    return float(np.median(v)) if v else math.nan


def petsc(argv=()):
    """PETSc initialised with ``argv`` and its event log on (``ncdtruss._petsc.event_times``)."""
    from ncdtruss import init_petsc

    PETSc = init_petsc(list(argv))
    PETSc.Log.begin()
    return PETSc


def events() -> dict:
    return __import__("ncdtruss._petsc", fromlist=["event_times"]).event_times()


class Timed:
    """``with Timed() as t: ...`` -> t.wall (s), t.s[key] (s) and t.n[key] (count): the
    PETSc events (ncdtruss's phases and SNES/KSP/PC/LU) inside the block."""

    def __enter__(self):
        self.e0, self.t0 = events(), perf()
        return self

    def __exit__(self, *exc):
        self.wall, e1 = perf() - self.t0, events()
        self.n, self.s = ({k: e1[k][i] - self.e0[k][i] for k in e1} for i in (0, 1))


def timed(fn, reps):
    """(the median wall time of ``fn()`` over ``reps`` calls, the last result)."""
    ts = []
    for _ in range(reps):
        t0 = perf()
        res = fn()
        ts.append(perf() - t0)
    return median(ts), res


def interleaved(fns, reps, tag=None):
    """Time the functions of ``fns`` ({name: fn}) round by round: each round calls every
    one once, so that a drift of the shared host's speed hits them all alike. Returns
    {name: (median seconds, the seconds of each round, the last result)}."""
    out = {k: ([], None) for k in fns}
    for r in range(reps):
        for k, fn in fns.items():
            if tag:
                progress(tag, f"round {r + 1} of {reps}: {k}")
            t0 = perf()
            res = fn()
            out[k][0].append(perf() - t0)
            out[k] = (out[k][0], res)
    return {k: (median(ts), ts, res) for k, (ts, res) in out.items()}


def peak_rss_gb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


LOADS = []


class Load:
    """``with Load() as m: ...`` -> m.other: the cores other processes kept busy meanwhile
    (the machine's busy CPU time from /proc/stat less this process's and its children's)."""

    @staticmethod
    def cpu():
        with open("/proc/stat") as fh:
            f = [int(x) for x in fh.readline().split()[1:]]
        r, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        return (sum(f[:8]) - f[3] - f[4]) / os.sysconf("SC_CLK_TCK"), r.ru_utime + r.ru_stime + c.ru_utime + c.ru_stime

    def __enter__(self):
        self.c0, self.t = self.cpu(), perf()
        return self

    def __exit__(self, *exc):
        (b0, o0), (b1, o1) = self.c0, self.cpu()
        self.other = max(0.0, b1 - b0 - (o1 - o0)) / max(perf() - self.t, 1e-9)
        LOADS.append(self.other)


def load_note() -> str:
    return (f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} now; other processes kept "
            f"{median(LOADS):.2f} cores busy during the measurements (median of {len(LOADS)}; > 0.1: not quiet)")


def progress(tag, msg):
    print(f"[{tag} {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def config(n=10, *sets):
    """The default configuration on an n x n specimen, lambda = 0.5, and ``section.key=value`` sets."""
    from ncdtruss.config import load

    return load(None, [f"specimen.nx={n}", f"specimen.ny={n}", "specimen.disorder=0.5", *sets])


def specimen(cfg):  # (specimen, initial bonds) of cfg
    from ncdtruss import initial_bonds, interaction_radius, make_specimen

    sp = make_specimen(cfg)
    return sp, initial_bonds(sp.positions, sp.period0, interaction_radius(cfg.specimen.connectivity, sp.ax, sp.ay))


def run_cmd(cmd, timeout=None):
    """One command in its own session: wall, exit code, peak RSS of its largest process
    (wait4), other cores busy, stdout, stderr; 'timeout' when killed after ``timeout`` s."""
    with tempfile.TemporaryFile("w+") as fo, tempfile.TemporaryFile("w+") as fe, Load() as load:
        p = subprocess.Popen(cmd, stdout=fo, stderr=fe, stdin=subprocess.DEVNULL, start_new_session=True)
        t0, status, ru, killed = perf(), None, None, False
        while status is None:
            pid, status, ru = os.wait4(p.pid, os.WNOHANG)
            if pid == 0:
                status = None
                if not killed and timeout is not None and perf() - t0 > timeout:
                    os.killpg(p.pid, signal.SIGKILL)
                    killed = True
                time.sleep(0.02)
        wall, p.returncode = perf() - t0, os.waitstatus_to_exitcode(status)  # reaped here, not by Popen
        fo.seek(0), fe.seek(0)
        out, err = fo.read(), fe.read()
    return {"wall": wall, "rc": p.returncode, "rss_kb": ru.ru_maxrss, "other": load.other, "stdout": out,
            "stderr": err, "timeout": killed}


def run_child(args, ranks=None, mpiexec="mpiexec", timeout=None):
    """``ncdtruss run ARGS`` (only --set and PETSc options) as ``driver.Run`` in a subprocess
    (under ``mpiexec -n ranks``): the command's result and each rank's record (marks: s
    since start-up, peak RSS KB, Newton its, events; the summary)."""
    with tempfile.TemporaryDirectory(prefix="ncd_child_") as tmp:
        cmd = [sys.executable, os.path.abspath(__file__), "--child", os.path.join(tmp, "r"), "--", *args]
        res = run_cmd(([mpiexec, "-n", str(ranks)] if ranks else []) + cmd, timeout)
        res["ranks"] = [json.loads(Path(tmp, f).read_text()) for f in sorted(os.listdir(tmp))]
    return res


def child(prefix, argv):
    from ncdtruss.cli import split_petsc_args

    own, popts = split_petsc_args(argv)
    PETSc = petsc(popts)
    from ncdtruss.config import load
    from ncdtruss.driver import Run
    from ncdtruss.execute import make_run

    marks = {}

    def mark(name, run):
        marks.setdefault(name, (perf() - T0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                                run.state.newton_total if run else 0, events()))

    class Marks:  # the first of each
        start = staticmethod(lambda run: mark("start", run))
        on_state = staticmethod(lambda run, row: mark("state0", run))
        on_increment = staticmethod(lambda run, done, total: mark("increment1", run))

    world = PETSc.COMM_WORLD
    mark("init", None)
    cfg = load(None, [own[i + 1] for i, a in enumerate(own) if a == "--set"]).validate()
    comm = world if world.getSize() > 1 else None
    # under MPI the run on strips, as ncdtruss run takes it (NCD_REPLICATED=1: the replicated run)
    replicated = os.environ.get("NCD_REPLICATED") == "1"
    run = (Run if replicated else make_run)(cfg, observers=[Marks()], comm=comm)
    summary = run.run().summary
    mark("end", run)
    with open(f"{prefix}.{world.getRank():04d}.json", "w") as fh:
        json.dump({"rank": world.getRank(), "marks": marks, "summary": summary}, fh, default=str)
    return 0


def fmt(spec):
    """A cell formatter: None -> '-', NaN -> 'n/a', '' -> '', else ``format(v, spec)`` (or spec(v))."""
    return lambda v: "-" if v is None else v if v == "" else "n/a" if isinstance(v, float) and math.isnan(v) \
        else spec(v) if callable(spec) else format(v, spec)


def fmt_s(v):  # seconds, about four digits
    return f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}" if abs(v) < 1000 else f"{v:.0f}"


def fmt_ms(v):  # seconds shown as ms, from 10 s on as seconds marked 's'
    return f"{1e3 * v:.3f}" if abs(v) < 0.1 else f"{1e3 * v:.1f}" if abs(v) < 10 else f"{v:.1f} s"


class Table:
    """Rows of cells under a header: ``add(label, values, fmt)`` (one formatter, or one per
    column), ``rule()``; printed aligned (first column left), written as CSV (raw values)."""

    def __init__(self, name, title, head, notes=()):
        self.name, self.title, self.head, self.notes, self.rows = name, title, list(head), list(notes), []

    def add(self, label, values, f=str, key=None):
        fs = f if isinstance(f, (list, tuple)) else [f] * len(values)
        self.rows.append((key or label, label, list(values), [fmt(g)(v) for g, v in zip(fs, values)]))

    def rule(self):
        self.rows.append(None)

    def show(self):
        cells = [self.head] + [[r[1]] + r[3] for r in self.rows if r]
        w = [max(len(str(c[k])) for c in cells if k < len(c)) for k in range(len(self.head))]
        left = [k == 0 or any(len(c[k]) > 24 for c in cells[1:]) for k in range(len(w))]  # text columns
        line = "-" * (sum(w) + 2 * len(w))
        out = ["", self.title] if self.title else [""]
        for r in [self.head, None] + [None if r is None else [r[1]] + r[3] for r in self.rows] + [None]:
            out.append(line if r is None else "  ".join(
                f"{c:<{w[k]}}" if left[k] else f"{c:>{w[k]}}" for k, c in enumerate(r)))
        print("\n".join(out + self.notes))

    def markdown(self) -> str:
        rows = [self.head, ["---"] * len(self.head)] + [[r[1]] + r[3] for r in self.rows if r]
        return "\n".join([f"**{self.title}**", ""] + ["| " + " | ".join(map(str, r)) + " |" for r in rows]
                         + [""] * bool(self.notes) + self.notes)

    def csv(self, path):
        rows = [r for r in self.rows if r]
        cols = {self.head[0]: [r[0] for r in rows]}
        cols.update({h: [r[2][k] for r in rows] for k, h in enumerate(self.head[1:])})
        return write_csv(path, cols, [self.title, *self.notes, "raw values: times in s, sizes in GB"])


def write_csv(path, cols, comments):
    """Named columns (``{name: values}``, or a list of dicts: the union of their keys, NaN
    where one is missing) as CSV with a comment block; returns the path."""
    from ncdtruss.io.files import atomic_write, table_csv

    if isinstance(cols, list):
        cols = {k: [r.get(k, math.nan) for r in cols] for k in dict.fromkeys(k for r in cols for k in r)}
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    atomic_write(path, table_csv(cols, comments))
    return path


def write_tables(tables, csv, one_file=False):
    """Show every table; with ``csv`` also write them (``csv`` a file for one table, else a directory)."""
    for t in tables:
        t.show()
    if csv:
        paths = [t.csv(csv if one_file else os.path.join(csv, f"{t.name}.csv")) for t in tables]
        print(f"\nCSV: {', '.join(paths)}")


def parser(doc, quick, csv="write the tables as CSV to PATH", mpi=False):
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help=quick)
    ap.add_argument("--csv", metavar="PATH", help=csv)
    if mpi:
        ap.add_argument("--mpiexec", default=shutil.which("mpiexec") or "mpiexec", help="the mpiexec to use")
    return ap


def fit_exponent(ns, ts):
    """p of t = a N^p, least squares on log-log over the finite positive points (None below 2)."""
    pts = [(math.log(n), math.log(t)) for n, t in zip(ns, ts) if t and t > 0 and math.isfinite(t)]
    if len(pts) < 2 or len({x for x, _ in pts}) < 2:
        return None
    return float(np.polyfit(*zip(*pts), 1)[0])


def fmt_n(n):
    """1000 -> '1e3', 99856 -> '1e5', 4700 -> '4.7e3'."""
    m, e = f"{n:.1e}".split("e")
    return f"{float(m):g}e{int(e)}"


def local_slopes(ns, ts):
    pts = [(n, t) for n, t in zip(ns, ts) if t and t > 0]
    return ", ".join(f"{fmt_n(a)}->{fmt_n(b)} {math.log(tb / ta) / math.log(b / a):.2f}"
                     for (a, ta), (b, tb) in zip(pts, pts[1:]))


if __name__ == "__main__" and sys.argv[1:2] == ["--child"]:
    sys.exit(child(sys.argv[2], sys.argv[sys.argv.index("--") + 1:]))
