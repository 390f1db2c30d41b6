"""Golden outputs: representative runs give exactly the stored records, events and
summaries (tests/golden/cases.py lists them: every scheme, both controls, both re-attach
rules, runaways, a mechanism, rattlers, a strain-controlled run down the descent path,
GAMG, two MPI ranks and a small ensemble). A refactoring changes no number: the text of
every file must be equal, bit for bit (floats are written with repr)."""
import os
import shutil
import sys

import pytest

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "golden")
sys.path.insert(0, HERE)
from cases import CASES  # noqa: E402
from runner import outputs, run_case  # noqa: E402

import json  # noqa: E402


def _stored(name):
    d = os.path.join(HERE, name)
    out = {}
    for f in os.listdir(d):
        if f == "config.toml":
            continue
        with open(os.path.join(d, f)) as fh:
            out[f.replace("__", os.sep)] = json.load(fh) if f.endswith(".json") else fh.read()
    return out


@pytest.mark.parametrize("name", sorted(CASES))
def test_golden_outputs_are_unchanged(tmp_path, name):
    if CASES[name][1] > 1 and shutil.which("mpiexec") is None:
        pytest.fail("mpiexec is needed for the MPI golden case (make setup installs it)")
    run_case(name, os.path.join(HERE, name, "config.toml"), str(tmp_path / "out"))
    got, want = outputs(name, str(tmp_path / "out")), _stored(name)
    assert sorted(got) == sorted(want)
    for rel in want:
        assert got[rel] == want[rel], f"{name}: {rel} differs from the golden output"
