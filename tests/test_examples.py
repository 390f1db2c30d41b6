"""Every example runs and prints what it promises (scikit-fem style: one number each)."""
import os
import re
import subprocess
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
EXAMPLES = os.path.join(os.path.dirname(HERE), "examples")


def run_example(name, *args, cwd):
    p = subprocess.run([sys.executable, os.path.join(EXAMPLES, name), *args], capture_output=True,
                       text=True, cwd=cwd, timeout=300)
    assert p.returncode == 0, p.stderr
    return p.stdout


def test_single_specimen(tmp_path):
    out = run_example("01_single_specimen.py", str(tmp_path / "o"), cwd=tmp_path)
    assert "outcome: completed" in out
    e22 = float(re.search(r"E22 = ([0-9.]+)", out).group(1))
    assert e22 == pytest.approx(1.22334, rel=1e-4)      # the default specimen's modulus
    assert (tmp_path / "o" / "records.csv").exists()


def test_positions_file(tmp_path):
    out = run_example("02_positions_file.py", str(tmp_path / "o"), cwd=tmp_path)
    assert "read 64 particles" in out and "outcome completed" in out


def test_petsc_options(tmp_path):
    out = run_example("03_petsc_options.py", cwd=tmp_path)
    assert "Nonlinear ncd_ solve converged" in out      # the option reached the SNES
    diff = float(re.search(r"difference ([0-9.e+-]+)", out).group(1))
    assert diff < 1e-9                                   # GMRES and LU agree
