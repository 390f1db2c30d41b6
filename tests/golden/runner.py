"""Run a golden case into a directory and read back what is compared (see cases.py)."""
import glob
import json
import os
import shutil
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from cases import CASES, ENSEMBLE_ARGS, VOLATILE  # noqa: E402

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
# The last bits of a run depend on the BLAS that PETSc and numpy load through Debian's
# libblas.so.3 alternative: the reference BLAS of a fresh machine, or OpenBLAS once a
# package that brings it is installed (Debian's paraview does). The golden outputs were
# made with the reference BLAS; it is loaded ahead of the alternative when it is there.
REFERENCE_BLAS = ["/usr/lib/x86_64-linux-gnu/blas", "/usr/lib/x86_64-linux-gnu/lapack"]
HAVE_REFERENCE_BLAS = all(os.path.exists(os.path.join(d, f"lib{os.path.basename(d)}.so.3")) for d in REFERENCE_BLAS)
if HAVE_REFERENCE_BLAS:
    ENV["LD_LIBRARY_PATH"] = ":".join(REFERENCE_BLAS + [p for p in [os.environ.get("LD_LIBRARY_PATH")] if p])


def command(name, config, out):
    _, ranks, kind = CASES[name]
    cmd = [sys.executable, "-m", "ncdtruss", kind, config, "-q", "-o", out]
    if kind == "ensemble":
        cmd += ENSEMBLE_ARGS
    if ranks > 1:
        cmd = ["mpiexec", "-n", str(ranks)] + cmd
    return cmd


def run_case(name, config, out):
    """Run case ``name`` with configuration file ``config`` into ``out``; returns the exit code."""
    if os.path.exists(out):
        shutil.rmtree(out)
    p = subprocess.run(command(name, config, out), capture_output=True, text=True, env=ENV, timeout=900)
    if p.returncode not in (0, 3, 4, 5):
        raise RuntimeError(f"golden case {name}: exit {p.returncode}\n{p.stderr[-3000:]}")
    return p.returncode


def _summary(path):
    with open(path) as fh:
        s = json.load(fh)
    for k in VOLATILE:
        s.pop(k, None)
    return s


def outputs(name, out):
    """{relative path: text or dict} of what the case compares."""
    kind = CASES[name][2]
    got = {}
    if kind == "run":
        files = ["records.csv", "events.csv"]
        sums = ["summary.json"]
    else:
        files = sorted(os.path.relpath(p, out) for p in glob.glob(os.path.join(out, "aggregate", "*.csv")))
        files += sorted(os.path.relpath(p, out) for p in glob.glob(os.path.join(out, "runs", "*", "*", "records.csv")))
        sums = sorted(os.path.relpath(p, out) for p in glob.glob(os.path.join(out, "runs", "*", "*", "summary.json")))
    for f in files:
        with open(os.path.join(out, f)) as fh:
            got[f] = fh.read()
    for f in sums:
        got[f] = _summary(os.path.join(out, f))
    return got
