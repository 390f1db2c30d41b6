"""A GAMG run on two MPI processes that would not fit in memory takes PETSc's memory-lean
Galerkin products (``-matptap_via allatonce``, budget.LEAN_PTAP), says so, and gives the
same answer as the default products; an option on the command line keeps its choice."""
import json
import shutil
import subprocess
import sys

import pytest

from ncdtruss.io.files import read_records

from test_mpi import ENV, assert_same_events, assert_same_records

pytestmark = pytest.mark.skipif(shutil.which("mpiexec") is None, reason="no mpiexec")

# runs `ncdtruss run` in process on each rank, with this node's free memory set to 1 MB and
# 10 MB per particle (lean or not: too much either way), and prints (rank 0) the PtAP algorithm in PETSc's database and whether it was read
SCRIPT = """
import json, sys
import ncdtruss.budget as budget
budget.available_memory = lambda: 1e6
budget.PEAK_BYTES_PER_PARTICLE = {k: 1e7 for k in budget.PEAK_BYTES_PER_PARTICLE}
budget.LEAN_PEAK_BYTES_PER_PARTICLE = {k: 1e7 for k in budget.LEAN_PEAK_BYTES_PER_PARTICLE}
from ncdtruss.cli import main
from ncdtruss._petsc import get_petsc, unused_options
code = main(sys.argv[1:])
opts = get_petsc().Options()
from mpi4py import MPI
if MPI.COMM_WORLD.Get_rank() == 0:
    print(json.dumps({"code": code, "via": opts.getString("matptap_via", ""),
                      "unused": unused_options() or []}))
"""

SETS = ["solver.linear=gamg", "specimen.nx=12", "specimen.ny=12", "load.increments=20", "scheme.name=relaxed"]


def _mpi(tmp_path, out, extra=()):
    script = tmp_path / "lean.py"
    script.write_text(SCRIPT)
    cmd = ["mpiexec", "-n", "2", sys.executable, str(script), "run", "-o", str(out), "--no-progress", *extra]
    for s in SETS:
        cmd += ["--set", s]
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=600, cwd=str(tmp_path))
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1]), p.stderr


def test_a_run_short_of_memory_on_two_ranks_takes_the_lean_galerkin_products(tmp_path):
    said, err = _mpi(tmp_path, tmp_path / "lean")
    assert said["code"] == 0
    assert "taking the memory-lean ones (-matptap_via allatonce" in err
    assert err.count("expect it to be killed for memory") == 1       # (1 MB free: still too little)
    assert said["via"] == "allatonce" and "-matptap_via" not in said["unused"]   # GAMG's products read it
    # the same answer as the default products (a run that fits), to the solver's tolerance
    p = subprocess.run(["mpiexec", "-n", "2", sys.executable, "-m", "ncdtruss", "run", "-q", "-o",
                        str(tmp_path / "default"), *sum((["--set", s] for s in SETS), [])],
                       capture_output=True, text=True, env=ENV, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "memory-lean" not in p.stderr
    assert_same_records(read_records(str(tmp_path / "default")), read_records(str(tmp_path / "lean")), 1e-9)
    assert_same_events(tmp_path / "default", tmp_path / "lean")


def test_the_products_chosen_on_the_command_line_are_kept(tmp_path):
    said, err = _mpi(tmp_path, tmp_path / "kept", extra=("-matptap_via", "nonscalable"))
    assert said["code"] == 0 and said["via"] == "nonscalable"
    assert "memory-lean" not in err and "expect it to be killed for memory" in err
