"""One specimen distributed over two MPI processes (``mpiexec -n 2 ncdtruss run``):
its records must equal the serial run's to 1e-10 (relative to each column's scale), its
events must be the same events, and only rank 0 writes."""
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from ncdtruss.io.files import read_records, read_summary, read_table

pytestmark = pytest.mark.skipif(shutil.which("mpiexec") is None, reason="no mpiexec")

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1", OMP_NUM_THREADS="1")


def _run(out, sets, ranks=None):
    cmd = [sys.executable, "-m", "ncdtruss", "run", "-q", "-o", str(out)]
    for s in sets:
        cmd += ["--set", s]
    if ranks:
        cmd = ["mpiexec", "-n", str(ranks)] + cmd
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    return p


CASES = {
    "relaxed-stress": ["scheme.name=relaxed"],  # the default specimen and cycle: MUMPS on 2 ranks, LU serial
    "staggered-strain": ["load.control=strain", "scheme.name=staggered", "specimen.nx=12",
                         "specimen.ny=16", "load.increments=40"],
    "gamg": ["solver.linear=gamg", "specimen.nx=12", "specimen.ny=12", "load.increments=30", "scheme.name=relaxed"],
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_two_ranks_give_the_serial_records(tmp_path, case):
    sets = CASES[case]
    _run(tmp_path / "serial", sets)
    p = _run(tmp_path / "mpi", sets, ranks=2)
    assert p.stdout == ""  # -q, and no rank prints anything else
    a, b = read_records(str(tmp_path / "serial")), read_records(str(tmp_path / "mpi"))
    assert len(a["state"]) == len(b["state"]) > 10
    for k in a:
        x, y = np.asarray(a[k]), np.asarray(b[k])
        if x.dtype.kind == "f":
            scale = np.abs(x).max() or 1.0
            assert np.abs(x - y).max() <= 1e-10 * scale, (k, np.abs(x - y).max() / scale)
        else:
            assert np.array_equal(x, y), k
    ea, eb = read_table(str(tmp_path / "serial" / "events.csv")), read_table(str(tmp_path / "mpi" / "events.csv"))
    for k in ("state", "kind", "i", "j", "shift"):
        assert np.array_equal(np.asarray(ea[k]), np.asarray(eb[k])), k
    sa, sb = read_summary(str(tmp_path / "serial")), read_summary(str(tmp_path / "mpi"))
    assert sa["processes"] == 1 and sb["processes"] == 2
    assert sa["detachments"] == sb["detachments"] > 0 and sa["outcome"] == sb["outcome"]
