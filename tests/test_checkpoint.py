"""Nothing lost: checkpoint/restart equality, records that survive a killed process."""
import subprocess
import sys

import numpy as np
import pytest

from conftest import small_config
from ncdtruss.io.checkpoint import CHECKPOINT, restore, save
from ncdtruss.io.files import atomic_write, read_records, records_csv, remove_stale_temporaries, write_run
from ncdtruss.records import COLUMN_NAMES
from ncdtruss.driver import Run


class CutAt:
    """Checkpoints the run after increment ``k``."""

    def __init__(self, k, path):
        self.k, self.path = k, path

    def on_increment(self, run, done, total):
        if done == self.k:
            save(run, self.path)


# The child process of the kill test: `ncdtruss run` with one more observer that kills
# the process (SIGKILL, no clean-up) right after increment K, where the run writer has
# just checkpointed: the kill lands at a chosen point, not at a moment.
KILL_CHILD = """
import os, signal, sys
import ncdtruss.cli.run as cli_run

K = int(sys.argv[1])
class KillAfter:
    def on_increment(self, run, done, total):
        if done == K:
            os.kill(os.getpid(), signal.SIGKILL)
make = cli_run.make_observers
cli_run.make_observers = lambda *a: make(*a) + [KillAfter()]
from ncdtruss.cli import main
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.parametrize("kw", [
    dict(specimen__disorder=0.5, load__increments=40),
    dict(specimen__disorder=0.6, specimen__seed=2, load__increments=30, scheme__name="staggered"),
    dict(specimen__disorder=0.5, load__control="strain", load__increments=30, load__targets=[0.0, -0.03, 0.0]),
    # cut where the bond set has just changed and the next topology takes over the last
    # one's pattern (RunState.spare_*): before, the restart built a new pattern and
    # differed from state 24 on by rounding
    dict(specimen__nx=12, specimen__ny=14, load__increments=40, scheme__name="relaxed"),
])
def test_restart_equals_uninterrupted_bit_for_bit(tmp_path, kw):
    cfg = small_config(**kw)
    full = Run(cfg.validate(), observers=[CutAt(23, str(tmp_path / CHECKPOINT))]).run()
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
    args = ["--set", "specimen.disorder=0.5", "--set", "load.increments=60", "--set", "specimen.nx=8",
            "--set", "specimen.ny=8", "--set", "scheme.name=relaxed"]
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    cmd = [sys.executable, "-m", "ncdtruss", "run", "-q"]
    assert subprocess.run(cmd + args + ["-o", str(ref)]).returncode == 0
    # killed right after increment 70 (a checkpoint every 10 increments)
    p = subprocess.run([sys.executable, "-c", KILL_CHILD, "70", "run", "-q", *args, "-o", str(cut),
                        "--checkpoint-every", "10"])
    assert p.returncode == -9  # SIGKILL
    # what the killed run left is valid: a prefix of the full run's states
    part = read_records(str(cut))
    full = read_records(str(ref))
    n = len(part["state"])
    assert 0 < n < len(full["state"])
    assert part["increment"][-1] == 10 and part["branch"][-1] == 1  # flushed at the checkpoint of increment 70
    assert np.array_equal(part["state"], np.arange(n))
    for c in ("sigma22", "eps22", "bonds", "W"):
        assert np.array_equal(part[c], full[c][:n]), c
    assert subprocess.run(cmd + ["--restart", str(cut)]).returncode == 0
    assert (cut / "records.csv").read_text() == (ref / "records.csv").read_text()
    assert (cut / "events.csv").read_text() == (ref / "events.csv").read_text()
    assert not (cut / CHECKPOINT).exists()  # a finished run keeps no checkpoint


def test_stale_temporaries_of_a_killed_write_are_removed(tmp_path):
    """A process killed inside an atomic write leaves ``.NAME.XXXX.tmp``: the next write of
    that file, or the start of a (restarted) run in that directory, removes it."""
    stale = [tmp_path / ".records.csv.abc123.tmp", tmp_path / ".summary.json.x_9.tmp"]
    for p in stale:
        p.write_text("half a file")
    (tmp_path / "keep.tmp").write_text("not ours")
    atomic_write(str(tmp_path / "records.csv"), "x\n")
    assert not stale[0].exists() and stale[1].exists()      # only the temporaries of that file
    assert remove_stale_temporaries(str(tmp_path)) == [stale[1].name]
    assert (tmp_path / "keep.tmp").exists() and (tmp_path / "records.csv").read_text() == "x\n"
    stale[0].write_text("half a file")
    cfg = small_config(load__increments=3).validate()
    from ncdtruss.io.checkpoint import RunWriter

    Run(cfg, observers=[RunWriter(str(tmp_path), cfg)]).run()
    assert not stale[0].exists()


def test_restart_errors_name_the_directory(tmp_path, capsys):
    from ncdtruss.cli import main

    assert main(["run", "--restart", str(tmp_path)]) == 2
    assert str(tmp_path) in capsys.readouterr().err
    (tmp_path / "config.toml").write_text("[specimen]\nnx = 6\n")
    assert main(["run", "--restart", str(tmp_path)]) == 2
    assert "checkpoint" in capsys.readouterr().err
