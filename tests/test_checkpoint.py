"""Nothing lost: checkpoint/restart equality, records that survive a killed process."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import small_config
from ncdtruss.io.checkpoint import CHECKPOINT, restore, save
from ncdtruss.io.files import read_records, records_csv, write_run
from ncdtruss.runner import COLUMN_NAMES, Runner


def _cut_at(k):
    def hook(runner, done, total):
        if done == k:
            save(runner, runner._cp_path)
    return hook


@pytest.mark.parametrize("kw", [
    dict(specimen__disorder=0.5, load__increments=40),
    dict(specimen__disorder=0.6, specimen__seed=2, load__increments=30, scheme__name="staggered"),
    dict(specimen__disorder=0.5, load__control="strain", load__increments=30, load__targets=[0.0, -0.03, 0.0]),
])
def test_restart_equals_uninterrupted_bit_for_bit(tmp_path, kw):
    cfg = small_config(**kw)
    runner = Runner(cfg.validate(), hooks=[_cut_at(23)])
    runner._cp_path = str(tmp_path / CHECKPOINT)
    full = runner.run()
    assert full.summary["detachments"] > 0  # the cut falls in a run with events
    write_run(full, str(tmp_path), cfg)     # config.toml for restore
    again = restore(str(tmp_path)).run()
    assert again.outcome == full.outcome
    for c in COLUMN_NAMES:
        assert np.array_equal(full.records[c], again.records[c]), c
    for c in full.events:
        assert np.array_equal(full.events[c], again.events[c]), c
    assert records_csv(full.records) == records_csv(again.records)


def test_killed_run_leaves_valid_records_and_restarts_exactly(tmp_path):
    args = ["--set", "specimen.disorder=0.5", "--set", "load.increments=600", "--set", "specimen.nx=8",
            "--set", "specimen.ny=8"]
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    cmd = [sys.executable, "-m", "ncdtruss", "run", "-q"]
    assert subprocess.run(cmd + args + ["-o", str(ref)]).returncode == 0
    proc = subprocess.Popen(cmd + args + ["-o", str(cut), "--checkpoint-every", "50"])
    t0 = time.monotonic()
    while not (cut / CHECKPOINT).exists() and proc.poll() is None and time.monotonic() - t0 < 60:
        time.sleep(0.01)
    time.sleep(0.3)
    if proc.poll() is not None:
        pytest.skip("the run finished before it could be killed")
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    # what the killed run left is valid: a prefix of the full run's states
    part = read_records(str(cut))
    full = read_records(str(ref))
    n = len(part["state"])
    assert 0 < n < len(full["state"])
    assert np.array_equal(part["state"], np.arange(n))
    for c in ("sigma22", "eps22", "bonds", "W"):
        assert np.array_equal(part[c], full[c][:n]), c
    assert not [f for f in os.listdir(cut) if f.endswith(".tmp")]  # no half-written file
    assert subprocess.run(cmd + ["--restart", str(cut)]).returncode == 0
    assert (cut / "records.csv").read_text() == (ref / "records.csv").read_text()
    assert (cut / "events.csv").read_text() == (ref / "events.csv").read_text()
    assert not (cut / CHECKPOINT).exists()  # a finished run keeps no checkpoint


def test_restart_errors_name_the_directory(tmp_path, capsys):
    from ncdtruss.cli import main

    assert main(["run", "--restart", str(tmp_path)]) == 2
    assert str(tmp_path) in capsys.readouterr().err
    (tmp_path / "config.toml").write_text("[specimen]\nnx = 6\n")
    assert main(["run", "--restart", str(tmp_path)]) == 2
    assert "checkpoint" in capsys.readouterr().err
