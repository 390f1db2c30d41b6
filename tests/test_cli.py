"""The command line end to end on a 5 x 5 specimen."""
import os
import subprocess
import sys

import numpy as np
import pytest

from ncdtruss.cli import main, split_petsc_args
from ncdtruss.io.files import read_records, read_summary, read_table


def test_split_petsc_args():
    own, petsc = split_petsc_args(["run", "c.toml", "-ncd_snes_monitor", "--set", "a.b=1", "-o", "d",
                                   "-ncd_ksp_type", "gmres", "-ncd_snes_rtol", "1e-12", "-ncd_x", "-1"])
    assert own == ["run", "c.toml", "--set", "a.b=1", "-o", "d"]
    assert petsc == ["-ncd_snes_monitor", "-ncd_ksp_type", "gmres", "-ncd_snes_rtol", "1e-12", "-ncd_x", "-1"]
    own, petsc = split_petsc_args(["run", "-ncd_snes_monitor", "c.toml"])
    assert own == ["run", "c.toml"] and petsc == ["-ncd_snes_monitor"]


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "ncdtruss", *args], capture_output=True, text=True, cwd=cwd)


def test_cli_end_to_end(tmp_path):
    out = tmp_path / "run"
    p = run_cli("run", "--set", "specimen.nx=5", "--set", "specimen.ny=5", "-o", str(out),
                "-ncd_snes_converged_reason", "-ncd_pc_factor_mat_solver_type", "mumps")
    assert p.returncode == 0, p.stderr
    assert "outcome            completed" in p.stdout
    assert "Nonlinear ncd_ solve converged" in p.stdout          # PETSc options reached SNES
    rec = read_records(str(out))
    summ = read_summary(str(out))
    assert summ["outcome"] == "completed" and summ["particles"] == 25
    assert len(rec["state"]) == summ["states"]
    assert rec["eps22"][-1] == pytest.approx(summ["residual_eps22"])
    assert rec["detachments"][-1] <= summ["detachments"]
    events = read_table(str(out / "events.csv"))
    assert (events["kind"] == "detach").sum() == summ["detachments"]
    assert (events["kind"] == "attach").sum() == summ["attachments"]
    # the run directory alone reproduces the run (with the same solver, bit for bit)
    again = tmp_path / "again"
    p2 = run_cli("run", str(out / "config.toml"), "-o", str(again), "-ncd_pc_factor_mat_solver_type", "mumps")
    assert p2.returncode == 0, p2.stderr
    assert np.array_equal(read_records(str(again))["eps22"], rec["eps22"])


def test_cli_bad_input_is_one_clear_line(tmp_path, capsys):
    assert main(["run", "--set", "specimen.disorder=2", "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ncdtruss: error: specimen.disorder = 2") and "Traceback" not in err
    assert main(["run", str(tmp_path / "none.toml")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_cli_help_lists_every_key_with_its_default_and_the_petsc_options():
    import dataclasses

    from ncdtruss.config import Config

    p = run_cli("run", "--help")
    assert p.returncode == 0
    text = " ".join(p.stdout.split())
    for word in ("--set", "-ncd_snes_monitor", "exit status", "docs/model.md", "--overwrite"):
        assert word in text
    for sec in dataclasses.fields(Config):
        for f in dataclasses.fields(sec.type if not isinstance(sec.type, str) else type(getattr(Config(), sec.name))):
            assert f"{f.name}=" in text, f"{sec.name}.{f.name} missing from run --help"
    assert 'linear="auto"' in text and "direct_max_dofs=500000" in text
    assert "targets=[0,-0.015,0] (stress) or [0,-0.03,0] (strain)" in text


def test_bad_petsc_option_values_are_input_errors_and_unused_options_are_named(tmp_path):
    p = run_cli("run", "-q", "-o", str(tmp_path / "a"), "-ncd_snes_rtol", "abc")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert "ncdtruss: error: PETSc rejected the options '-ncd_snes_rtol abc'" in p.stderr
    assert not (tmp_path / "a" / "records.csv").exists()
    p = run_cli("run", "-o", str(tmp_path / "b"), "--set", "load.increments=2", "-ncd_snes_monitr", "-snes_monitor",
                "-ncd_snes_rtol", "1e-11")
    assert p.returncode in (0, 3), p.stderr
    warning = [ln for ln in p.stderr.splitlines() if "never used" in ln]
    assert len(warning) == 1
    assert "-ncd_snes_monitr" in warning[0] and "-snes_monitor (ncdtruss's solvers read -ncd_snes_monitor)" in warning[0]
    assert "-ncd_snes_rtol" not in warning[0]       # that one was read


def test_a_run_directory_is_not_overwritten_unless_asked(tmp_path):
    out = tmp_path / "r"
    args = ["run", "-q", "--set", "load.increments=2", "-o", str(out)]
    assert run_cli(*args).returncode in (0, 3)
    before = (out / "records.csv").read_text()
    p = run_cli(*args, "--set", "specimen.seed=5")
    assert p.returncode == 2 and "holds a run" in p.stderr and "--overwrite" in p.stderr
    assert (out / "records.csv").read_text() == before
    assert run_cli(*args, "--set", "specimen.seed=5", "--overwrite").returncode in (0, 3)
    assert (out / "records.csv").read_text() != before


def test_the_summary_says_final_strains_where_the_load_is_not_zero(tmp_path):
    p = run_cli("run", "--set", "load.control=strain", "--set", "load.increments=10", "-o", str(tmp_path / "s"))
    assert p.returncode == 0, p.stderr
    assert "final strains" in p.stdout and "residual strains" not in p.stdout
    assert "Poisson" not in p.stdout and "dissipation" in p.stdout
    s = read_summary(str(tmp_path / "s"))
    assert s["residual_eps22"] is None and s["plastic_poisson"] is None and s["final_sigma22"] > 0
    p = run_cli("run", "--set", "load.increments=20", "-o", str(tmp_path / "t"))
    assert "residual strains" in p.stdout and "plastic Poisson ratio" in p.stdout
    s = read_summary(str(tmp_path / "t"))
    assert s["residual_eps22"] == pytest.approx(s["final_eps22"]) and s["final_load"] == 0.0


def test_paper_is_refused_under_mpiexec(tmp_path):
    import shutil

    if shutil.which("mpiexec") is None:
        pytest.fail("mpiexec is part of the set-up (python3-mpi4py brings it)")
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    p = subprocess.run(["mpiexec", "-n", "2", sys.executable, "-m", "ncdtruss", "paper", "--quick", "-o",
                        str(tmp_path / "p")], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 2 and "not under mpiexec" in p.stderr


def test_cli_runaway_exit_status(tmp_path):
    p = run_cli("run", "--set", "specimen.disorder=0.8", "--set", "load.targets=[0.0,-0.05,0.0]",
                "-o", str(tmp_path / "r"))
    summ = read_summary(str(tmp_path / "r"))
    assert p.returncode == {"runaway": 3, "mechanism": 4}[summ["outcome"]]
    assert os.path.exists(tmp_path / "r" / "records.csv")


def _bad_files(tmp_path):
    two = tmp_path / "two.csv"
    two.write_text("x,y\n0.5,0.5\n1.5,0.5\n0.6,0.4\n1.5,1.5\n")
    cols = tmp_path / "cols.csv"
    cols.write_text("x,z\n0.5,0.5\n")
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text("[scheme]\nnam = 'relaxed'\n")
    return two, cols, bad_toml


@pytest.mark.parametrize("args,needle", [
    (["run", "--set", "specimen.disorder=1.2"], "specimen.disorder = 1.2"),
    (["run", "--set", "specimen.connectivity=-1"], "specimen.connectivity"),
    (["run", "--set", "specimen.connectivity=1.6", "--set", "specimen.nx=4"],
     "specimen.connectivity = 1.6 with specimen.nx = 4"),
    (["run", "--set", "specimen.connectivity=5"], "use specimen.connectivity < 3.536 or specimen.nx > 14.14"),
    (["run", "--set", "material.detach_strain=-0.01"], "material.detach_strain"),
    (["run", "--set", "specimen.ny=1"], "specimen.ny"),
    (["run", "--set", "load.targets=[]"], "load.targets"),
    (["run", "--set", "load.targets=[0.0,-0.01,-0.01]"], "successive targets that differ"),
    (["run", "--set", "scheme.name=implicit"], "scheme.name = 'implicit'"),
    (["run", "--set", "scheme.nme=relaxed"], "did you mean 'name'"),
    (["run", "POSITIONS:two"], "both in cell (0, 0)"),
    (["run", "POSITIONS:cols"], "needs columns 'x' and 'y'"),
    (["run", "TOML"], "unknown key scheme.nam; did you mean 'name'"),
    (["run", "--set", "output.write=png"], "output.write"),
    (["run", "--checkpoint-every", "-2"], "output.checkpoint_every"),
    (["ensemble", "--lambdas", "0.2,1.4"], "--lambdas: disorder 1.4 is not in [0, 1]"),
    (["ensemble", "--lambdas", "a,b"], "--lambdas 'a,b'"),
    (["ensemble", "--specimens", "0"], "--specimens = 0"),
])
def test_every_bad_input_is_one_clear_line_and_exit_2(tmp_path, capsys, args, needle):
    two, cols, bad_toml = _bad_files(tmp_path)

    subst = {"POSITIONS:two": ["--set", f"specimen.positions={two}"],
             "POSITIONS:cols": ["--set", f"specimen.positions={cols}"], "TOML": [str(bad_toml)]}
    argv = []
    for a in args:
        argv += subst.get(a, [a])
    argv += ["-o", str(tmp_path / "out")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("ncdtruss: error: "), err
    assert needle in err, err
    assert not (tmp_path / "out" / "records.csv").exists()


@pytest.mark.parametrize("engine", ["auto", "snes"])
def test_an_event_budget_ends_the_run_with_its_records(tmp_path, engine):
    p = run_cli("run", "--set", "scheme.max_events=40", "--set", f"solver.engine={engine}", "-o", str(tmp_path / "b"))
    assert p.returncode == 6, p.stderr
    s = read_summary(str(tmp_path / "b"))
    assert s["outcome"] == "budget" and "scheme.max_events = 40" in s["reason"]
    assert 40 < s["detachments"] + s["attachments"] <= 40 + 20        # stops at the update that passed it
    rec = read_records(str(tmp_path / "b"))
    assert len(rec["state"]) == s["states"] > 10 and rec["detachments"][-1] <= s["detachments"]


def test_dense_slips_are_announced_with_an_estimate(tmp_path):
    p = run_cli("run", "--set", "material.detach_strain=1e-5", "--set", "load.control=strain",
                "--set", "scheme.max_events=2000", "-o", str(tmp_path / "d"))
    assert p.returncode == 6
    line = [ln for ln in p.stderr.splitlines() if "attach/detach events" in ln]
    assert len(line) == 1 and "scheme.max_events = 2000" in line[0]
    est = int(line[0].split("about ")[1].split(" attach")[0].replace(",", ""))
    assert est > 20000


def test_a_run_too_large_for_the_memory_is_announced_before_it_starts(tmp_path, capsys, monkeypatch):
    """A run whose estimated peak (budget.estimate_peak_memory, the constants measured at
    10^6) exceeds what the machine has available is told so before the specimen is made;
    it still runs. 10^7 particles on two processes under GAMG: ~44 GB, against 24 GB."""
    import ncdtruss.budget as budget

    assert budget.estimate_peak_memory("gamg", 10 ** 7, 2) == pytest.approx(44e9)
    assert budget.estimate_peak_memory("gamg", 10 ** 6, 1) < budget.estimate_peak_memory("mumps", 10 ** 6, 1)
    said = budget.memory_check("gamg", 10 ** 7, None, available=24e9)
    assert "needs about 29.0 GB" in said and "2.9 kB per particle" in said
    assert budget.memory_check("gamg", 10 ** 4, None, available=24e9) == ""
    # a small run on a machine with 1 MB free, were each particle to take 10 MB
    monkeypatch.setattr(budget, "available_memory", lambda: 1e6)
    monkeypatch.setattr(budget, "PEAK_BYTES_PER_PARTICLE", {k: 1e7 for k in budget.PEAK_BYTES_PER_PARTICLE})
    assert main(["run", "--set", "load.increments=2", "-o", str(tmp_path / "m")]) == 0
    err = capsys.readouterr().err
    assert "needs about" in err and "expect it to be killed for memory" in err
    assert "memory-lean" not in err          # (one process: PETSc's sequential products keep nothing to spare)
    assert budget.estimate_peak_memory("gamg", 10 ** 6, 2, lean=True) < budget.estimate_peak_memory("gamg", 10 ** 6, 2)
    assert budget.estimate_peak_memory("gamg", 10 ** 6, 1, lean=True) == budget.estimate_peak_memory("gamg", 10 ** 6, 1)
    monkeypatch.setattr(budget, "available_memory", lambda: None)    # cannot be told: nothing said
    assert main(["run", "--set", "load.increments=2", "-o", str(tmp_path / "n")]) == 0
    assert "needs about" not in capsys.readouterr().err
