"""Golden outputs: representative runs give exactly the stored records, events and
summaries (tests/golden/cases.py lists them: every scheme, both controls, both re-attach
rules, runaways, a mechanism, rattlers, a strain-controlled run down the descent path,
GAMG, two MPI ranks and a small ensemble). A refactoring changes no number: the text of
every file must be equal, bit for bit (floats are written with repr), except for the
cases in ``cases.TOLERANCE``, which say why, and on a machine without Debian's reference
BLAS (the outputs were made with it; see runner.py), where 1e-12 is allowed."""
import json
import math
import os
import shutil
import sys

import pytest

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "golden")
sys.path.insert(0, HERE)
from cases import CASES, TOLERANCE  # noqa: E402
from runner import HAVE_REFERENCE_BLAS, outputs, run_case  # noqa: E402


def _stored(name):
    d = os.path.join(HERE, name)
    out = {}
    for f in os.listdir(d):
        if f == "config.toml":
            continue
        with open(os.path.join(d, f)) as fh:
            out[f.replace("__", os.sep)] = json.load(fh) if f.endswith(".json") else fh.read()
    return out


def _close(a, b, rtol, scale=None):
    """Equal strings and integers; floats within rtol of ``scale`` (default: their size)."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], rtol) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_close(x, y, rtol) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        if a is None or b is None:
            return a is b
        s = scale if scale is not None else max(abs(a), abs(b))
        return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= rtol * s
    return a == b


def _csv_close(a, b, rtol):
    """Two CSV texts with the same lines, numbers within rtol of their column's largest value."""
    la, lb = a.splitlines(), b.splitlines()
    if len(la) != len(lb):
        return False
    rows_a = [ln.split(",") for ln in la if not ln.startswith("#")]
    rows_b = [ln.split(",") for ln in lb if not ln.startswith("#")]
    if rows_a[0] != rows_b[0]:
        return False

    def num(v):
        try:
            return float(v) if any(c in v for c in ".en") else int(v)
        except ValueError:
            return v
    cols_a = list(zip(*[[num(v) for v in r] for r in rows_a[1:]])) if len(rows_a) > 1 else []
    cols_b = list(zip(*[[num(v) for v in r] for r in rows_b[1:]])) if len(rows_b) > 1 else []
    for ca, cb in zip(cols_a, cols_b):
        floats = [abs(v) for v in ca if isinstance(v, float) and not math.isnan(v)]
        scale = max(floats, default=1.0) or 1.0
        if not all(_close(x, y, rtol, scale) for x, y in zip(ca, cb)):
            return False
    return True


@pytest.mark.parametrize("name", sorted(CASES))
def test_golden_outputs_are_unchanged(tmp_path, name):
    if CASES[name][1] > 1 and shutil.which("mpiexec") is None:
        pytest.fail("mpiexec is needed for the MPI golden case (make setup installs it)")
    run_case(name, os.path.join(HERE, name, "config.toml"), str(tmp_path / "out"))
    got, want = outputs(name, str(tmp_path / "out")), _stored(name)
    assert sorted(got) == sorted(want)
    rtol = TOLERANCE.get(name, 0.0)
    if not HAVE_REFERENCE_BLAS:
        # made with Debian's reference BLAS; another BLAS (OpenBLAS) sums in another order
        rtol = max(rtol, 1e-12)
    for rel in want:
        if rtol == 0.0:
            assert got[rel] == want[rel], f"{name}: {rel} differs from the golden output"
        elif rel.endswith(".json"):
            assert _close(got[rel], want[rel], rtol), f"{name}: {rel} differs by more than {rtol}"
        else:
            assert _csv_close(got[rel], want[rel], rtol), f"{name}: {rel} differs by more than {rtol}"
