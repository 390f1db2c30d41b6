"""Ensembles: seeding, aggregation on synthetic data, serial = --jobs = mpiexec, resume."""
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import small_config
from ncdtruss.studies.aggregate import aggregate, history_table, linfit
from ncdtruss.studies.ensemble import run_ensemble, specimen_config
from ncdtruss.studies.store import read_specimen, specimen_dir
from ncdtruss.io.files import atomic_write
from ncdtruss.records import COLUMN_NAMES
from ncdtruss.driver import make_specimen

ARGS = ["--set", "specimen.nx=6", "--set", "specimen.ny=6", "--set", "load.increments=20",
        "--lambdas", "0.3,0.6", "--specimens", "3"]


def test_specimen_k_is_reproducible_alone():
    base = small_config().validate()
    a = make_specimen(specimen_config(base, 0.5, 7)).positions
    cfg = small_config(specimen__disorder=0.5, specimen__index=7).validate()
    assert np.array_equal(a, make_specimen(cfg).positions)
    seq = np.random.SeedSequence(0).spawn(8)[7]
    xi = np.random.default_rng(seq).random(36)
    i = np.arange(36) % 6
    assert np.allclose(a[:, 0], i + 0.5 + 0.5 * (xi - 0.5))
    assert not np.array_equal(a, make_specimen(specimen_config(base, 0.5, 6)).positions)


def test_linfit_and_history_on_synthetic_data():
    x = np.arange(10.0)
    a, b, r2, n = linfit(x, 3 * x + 2)
    assert (a, b, r2, n) == pytest.approx((3, 2, 1, 10))
    rng = np.random.default_rng(0)
    y = 2 * x + rng.normal(0, 1, 10)
    a, b, r2, _ = linfit(x, y)
    ref = np.polyfit(x, y, 1)
    assert (a, b) == pytest.approx(tuple(ref))
    assert r2 == pytest.approx(np.corrcoef(x, y)[0, 1] ** 2)

    def rec(levels, scale, rounds=1):
        rows = {c: [] for c in COLUMN_NAMES}
        for k in range(levels):
            for r in range(rounds):
                for c in COLUMN_NAMES:
                    rows[c].append(0.0)
                rows["branch"][-1], rows["increment"][-1], rows["round"][-1] = 0, k, r
                rows["eps22"][-1] = scale * k + (0.5 if r < rounds - 1 else 0.0)  # earlier rounds differ
        return {c: np.array(v) for c, v in rows.items()}

    # two specimens reach 5 levels, one only 3 (it "ran away"); relaxed rounds: last one counts
    h = history_table([(None, rec(5, 1.0, 2)), (None, rec(5, 3.0)), (None, rec(3, 2.0))])
    assert list(h["n"]) == [3, 3, 3, 2, 2]
    assert h["eps22_mean"] == pytest.approx([0, 2, 4, 6, 8])
    assert h["eps22_std"][:3] == pytest.approx([0, 1, 2])
    assert h["eps22_sem"][3] == pytest.approx(np.std([3, 9], ddof=1) / np.sqrt(2))


def _fake_specimen(root, lam, k, outcome, det, wp, att, res):
    d = specimen_dir(root, lam, k)
    os.makedirs(d, exist_ok=True)
    s = {"outcome": outcome, "lambda": lam, "index": k, "E22": 1.0 + k, "nu": 0.3, "initial_bonds": 100 + k,
         "detachments": det, "attachments": att, "plastic_energy": wp, "residual_eps22": res,
         "residual_eps11": -res, "plastic_poisson": 1.0}
    atomic_write(os.path.join(d, "summary.json"), json.dumps(s))


def test_aggregate_counts_outcomes_and_fits_completed_only(tmp_path):
    root = str(tmp_path)
    for k in range(4):  # W_p = 0.01 det + 0.002 exactly, residual = -1e-4 att
        _fake_specimen(root, 0.5, k, "completed", 10 * k, 0.01 * 10 * k + 0.002, 5 * k, -1e-4 * 5 * k)
    _fake_specimen(root, 0.5, 4, "runaway", 999, 99.0, 999, -1.0)
    _fake_specimen(root, 0.5, 5, "failed", 0, 0.0, 0, 0.0)
    t = aggregate(root, [0.5], 7)  # specimen 6 never ran
    s = t["summary"]
    assert s["n"] == [6] and s["n_completed"] == [4] and s["n_runaway"] == [1] and s["n_failed"] == [1]
    assert s["E22_mean"][0] == pytest.approx(np.mean([1, 2, 3, 4, 5, 6]))  # t = 0: all specimens
    assert s["detachments_mean"][0] == pytest.approx(15.0)  # completed only
    reg = t["regressions"]
    i = reg["fit"].index("plastic_energy~detachments")
    assert (reg["slope"][i], reg["intercept"][i], reg["r2"][i], reg["n"][i]) == pytest.approx((0.01, 0.002, 1, 4))
    i = reg["fit"].index("residual_eps22~attachments")
    assert reg["slope"][i] == pytest.approx(-1e-4)


def _run_cli(args, env=None):
    e = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
             OMPI_MCA_rmaps_base_oversubscribe="1", **(env or {}))
    return subprocess.run(args, capture_output=True, text=True, env=e)


def _tables(root):
    d = os.path.join(root, "aggregate")
    return {f: open(os.path.join(d, f)).read() for f in sorted(os.listdir(d))}


def test_serial_jobs_and_mpi_give_identical_aggregates(tmp_path):
    cli = [sys.executable, "-m", "ncdtruss", "ensemble", "-q"] + ARGS
    p = _run_cli(cli + ["-o", str(tmp_path / "serial")])
    assert p.returncode == 0, p.stderr
    p = _run_cli(cli + ["-o", str(tmp_path / "jobs"), "--jobs", "2"])
    assert p.returncode == 0, p.stderr
    ref = _tables(str(tmp_path / "serial"))
    assert len(ref) == 5 and ref == _tables(str(tmp_path / "jobs"))
    if shutil.which("mpiexec") is None:
        pytest.skip("no mpiexec")
    p = _run_cli(["mpiexec", "-n", "2"] + cli + ["-o", str(tmp_path / "mpi")])
    assert p.returncode == 0, p.stderr
    assert ref == _tables(str(tmp_path / "mpi"))
    # the specimens really were shared: each rank's PETSc ran on COMM_SELF, results per specimen equal
    for k in range(3):
        a = read_specimen(str(tmp_path / "serial"), 0.6, k)[1]
        b = read_specimen(str(tmp_path / "mpi"), 0.6, k)[1]
        assert np.array_equal(a["eps22"], b["eps22"])


# The child of the kill test: `ncdtruss ensemble` that kills itself (SIGKILL, no clean-up)
# right after the K-th specimen was written: the kill lands at a chosen point.
KILL_CHILD = """
import os, signal, sys
import ncdtruss.studies.ensemble as ens

K, done = int(sys.argv[1]), []
write = ens.write_specimen
def write_and_count(*a, **kw):
    s = write(*a, **kw)
    done.append(s)
    if len(done) == K:
        os.kill(os.getpid(), signal.SIGKILL)
    return s
ens.write_specimen = write_and_count
from ncdtruss.cli import main
sys.exit(main(sys.argv[2:]))
"""


def test_killed_ensemble_resumes_to_the_same_aggregates(tmp_path):
    args = ["--set", "specimen.nx=8", "--set", "specimen.ny=8", "--lambdas", "0.5", "--specimens", "8"]
    cli = [sys.executable, "-m", "ncdtruss", "ensemble", "-q"] + args
    assert _run_cli(cli + ["-o", str(tmp_path / "ref")]).returncode == 0
    cut = tmp_path / "cut"
    p = subprocess.run([sys.executable, "-c", KILL_CHILD, "3", "ensemble", "-q", *args, "-o", str(cut)])
    assert p.returncode == -9  # killed after the third specimen
    lam_dir = cut / "runs" / "lambda_0.500"
    finished = sorted(d for d in os.listdir(lam_dir) if (lam_dir / d / "summary.json").exists())
    assert finished == ["s000000", "s000001", "s000002"]
    p = _run_cli(cli + ["-o", str(cut)])
    assert p.returncode == 0, p.stderr
    assert _tables(str(cut)) == _tables(str(tmp_path / "ref"))


@pytest.mark.parametrize("scheme", ["relaxed", "event"])
def test_a_failing_specimen_is_recorded_and_the_ensemble_goes_on(tmp_path, monkeypatch, scheme):
    """The scalar path (relaxed) and the batch engine (event): a specimen whose run raises
    is recorded as failed with its reason; the batch it was in is run again one by one."""
    import ncdtruss.batch.scheme as lane_mod
    import ncdtruss.driver as run_mod

    def raise_for_specimen_1(orig):
        def flaky(self, *a, **kw):
            cfg = self.run.cfg if isinstance(self, lane_mod.Lane) else self.cfg
            if cfg.specimen.index == 1:
                raise MemoryError("simulated")
            return orig(self, *a, **kw)
        return flaky

    monkeypatch.setattr(run_mod.Run, "run", raise_for_specimen_1(run_mod.Run.run))
    monkeypatch.setattr(lane_mod.Lane, "start", raise_for_specimen_1(lane_mod.Lane.start))
    t = run_ensemble(small_config(load__increments=10, scheme__name=scheme), [0.5], 3, str(tmp_path),
                     progress=False, log=None)
    assert t["summary"]["n_failed"] == [1] and t["summary"]["n_completed"] == [2]
    s, rec = read_specimen(str(tmp_path), 0.5, 1)
    assert s["outcome"] == "failed" and "MemoryError: simulated" in s["reason"] and rec is None


def test_resume_refuses_a_different_configuration(tmp_path):
    from ncdtruss.errors import InputError

    run_ensemble(small_config(load__increments=5), [0.5], 1, str(tmp_path), progress=False, log=None)
    with pytest.raises(InputError, match="different configuration.*material.detach_strain"):
        run_ensemble(small_config(load__increments=5, material__detach_strain=0.01), [0.5], 1, str(tmp_path),
                     progress=False, log=None)


def test_event_scheme_in_an_ensemble(tmp_path):
    cfg = small_config(scheme__name="event", load__increments=10)
    t = run_ensemble(cfg, [0.5], 2, str(tmp_path), progress=False, log=None)
    assert t["summary"]["n_completed"] == [2]
    h = t["histories"][0.5]
    assert list(h["n"]) == [2] * 21  # the output grid is shared: 10 levels per branch plus the start
    assert np.allclose(h["load_mean"][10], -0.015)
