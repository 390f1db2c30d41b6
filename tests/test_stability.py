"""Degenerate networks, non-finite states, near-coincident particles, mechanisms."""
import numpy as np
import pytest

from conftest import small_config
from ncdtruss import Config, generate, initial_bonds, interaction_radius, run
from ncdtruss.errors import InputError
from ncdtruss.problem import TrussProblem
from ncdtruss.topology import build
from ncdtruss.specimen import Specimen, close_pairs, read_positions


def _lattice(nx=6, ny=6):
    sp = generate(nx, ny, 0.0, 0)
    return sp, initial_bonds(sp.positions, sp.period0, interaction_radius(1.1, 1, 1))


def _without(bonds, particles, keep=()):
    """Remove every bond touching ``particles`` except those with index in ``keep``."""
    touch = np.isin(bonds.i, particles) | np.isin(bonds.j, particles)
    mask = ~touch
    mask[list(keep)] = True
    return bonds.take(mask)


def _dense_tangent(problem, x, period, sigma=0.0):
    q = problem.pack(x, period)
    return problem.pattern.to_scipy(problem.jacobian_values(q, sigma)).toarray()


def _check_pruned(sp, bonds, expect_out, control="stress", load=-0.002):
    problem, solver = build(sp, bonds, sp.positions, sp.period0, control)
    try:
        out = np.flatnonzero(~problem.dm.active)
        assert set(expect_out) <= set(out)
        K = _dense_tangent(problem, sp.positions, sp.period0)
        # the matrix handed to PETSc is symmetric positive definite at zero load
        w = np.linalg.eigvalsh(0.5 * (K + K.T))
        assert w.min() > 1e-6 * w.max()
        q, ok, _, _ = solver.solve(problem.pack(sp.positions, sp.period0), load)
        assert ok
        x, _ = problem.unpack(q)
        # pruned particles keep their positions
        assert np.array_equal(x[expect_out], sp.positions[expect_out])
        assert np.abs(x[problem.dm.active] - sp.positions[problem.dm.active]).max() > 0  # the rest moved
        return problem.dm
    finally:
        solver.destroy()


def test_particle_with_one_bond_is_a_rattler():
    sp, b = _lattice()
    p = 2 * 6 + 2
    one = np.flatnonzero((b.i == p) | (b.j == p))[0]
    dm = _check_pruned(sp, _without(b, [p], keep=[one]), [p])
    assert dm.n_rattlers == 1


def test_particle_with_collinear_bonds_only_is_a_rattler():
    sp, b = _lattice()
    p = 3 * 6 + 2
    touch = np.flatnonzero((b.i == p) | (b.j == p))
    r = sp.positions[np.where(b.i[touch] == p, b.j[touch], b.i[touch])] - sp.positions[p]
    horizontal = touch[np.abs(r[:, 1]) < 1e-12]
    assert len(horizontal) == 2
    _check_pruned(sp, _without(b, [p], keep=horizontal), [p])


def test_floating_cluster_is_taken_out():
    sp, b = _lattice()
    block = [2 * 6 + 2, 2 * 6 + 3, 3 * 6 + 2, 3 * 6 + 3]
    inner = np.isin(b.i, block) & np.isin(b.j, block)
    cut = (np.isin(b.i, block) | np.isin(b.j, block)) & ~inner
    dm = _check_pruned(sp, b.take(~cut), block)
    assert dm.n_rattlers == 4


def test_rattlers_are_counted_in_the_records():
    # a sparse network (small C) has rattlers from the start
    cfg = small_config(nx=8, ny=8, specimen__disorder=0.9, specimen__connectivity=0.8, load__increments=10)
    res = run(cfg)
    assert res.outcome in ("completed", "runaway", "mechanism")
    assert res["rattlers"][0] > 0


def test_no_load_path_is_a_mechanism():
    cfg = small_config(specimen__connectivity=0.5)  # R below the spacing: no bonds at all
    res = run(cfg)
    assert res.outcome == "mechanism"
    assert "no load path" in res.summary["reason"]


def test_non_finite_state_stops_the_specimen_with_a_reason(monkeypatch):
    calls = {"n": 0}
    orig = TrussProblem.residual_rows

    def poisoned(self, x, period, sigma):
        calls["n"] += 1
        r = orig(self, x, period, sigma)
        if calls["n"] > 40:
            r = r.copy()
            r[0] = np.nan
        return r

    monkeypatch.setattr(TrussProblem, "residual_rows", poisoned)
    res = run(small_config(load__increments=20, solver__engine="snes"))
    assert res.outcome == "solver_failure"
    assert "non-finite" in res.summary["reason"]
    for name, col in res.records.items():
        assert np.isfinite(col.astype(float)).all(), name
    assert 0 < len(res["state"]) < 41


def test_nan_specimen_never_reaches_ensemble_means(tmp_path, monkeypatch):
    from ncdtruss.studies.aggregate import aggregate
    from ncdtruss.studies.ensemble import run_specimen, _base_dict

    base = small_config(load__increments=10, solver__engine="snes").validate()
    bd = _base_dict(base)
    for k in range(2):
        run_specimen(bd, 0.5, k, str(tmp_path))
    orig = TrussProblem.residual_rows
    monkeypatch.setattr(TrussProblem, "residual_rows", lambda self, x, period, sigma: orig(self, x, period, sigma) * np.nan)
    s = run_specimen(bd, 0.5, 2, str(tmp_path))
    assert s["outcome"] == "solver_failure"
    t = aggregate(str(tmp_path), [0.5], 3)
    assert t["summary"]["n_solver_failure"] == [1] and t["summary"]["n_completed"] == [2]
    for c, v in t["summary"].items():
        if c.endswith("_mean"):
            assert np.isfinite(v[0]), c
    h = t["histories"][0.5]
    assert all(np.isfinite(h[c]).all() for c in h if c.endswith("_mean"))


def test_near_coincident_particles_in_a_file_are_an_error(tmp_path):
    sp = generate(6, 6, 0.5, 1)
    x = sp.positions.copy()
    x[7] = [1.9999995, 1.5]
    x[8] = [2.0000005, 1.5]
    f = tmp_path / "pos.csv"
    np.savetxt(f, x, delimiter=",", header="x,y", comments="")
    with pytest.raises(InputError, match=r"line 9 and line 10 are 1e-06 apart.*min_distance"):
        read_positions(str(f), min_distance=1e-3)
    assert read_positions(str(f), min_distance=0.0).n == 36  # allowed on request


def test_generation_excludes_near_coincident_pairs():
    lam1 = [generate(30, 30, 1.0, s) for s in range(20)]
    close = sum(len(close_pairs(sp.positions, 30.0, 0.1)[0]) for sp in lam1)
    assert close > 0  # unconditioned draws at lambda = 1 do make such pairs
    for s in range(20):
        sp = generate(30, 30, 1.0, s, min_distance=0.1)
        assert len(close_pairs(sp.positions, 30.0, 0.1)[0]) == 0
        assert (np.floor(sp.positions) == sp.cell).all()  # still one particle per cell
        if not len(close_pairs(lam1[s].positions, 30.0, 0.1)[0]):
            assert np.array_equal(sp.positions, lam1[s].positions)  # untouched when nothing is close


def test_conditioning_is_reported_and_answers_converge_as_a_pair_closes():
    """A near-coincident pair is a stiff (c0/d0) link; as d0 → 0 the initial moduli
    converge to those of a rigid link, and the conditioning is in the summary."""
    base = generate(10, 10, 0.5, 0)
    e22 = []
    for delta in (1e-2, 1e-3, 1e-4):
        x = base.positions.copy()
        x[11] = [2.0 - delta / 2, 1.5]
        x[12] = [2.0 + delta / 2, 1.5]
        cfg = Config()
        cfg.load.targets = [0.0, -0.002]
        cfg.load.increments = 2
        res = run(cfg, Specimen(x, base.cell, 10, 10, 1.0, 1.0))
        assert res.outcome == "completed"
        assert res.summary["min_rest_length"] == pytest.approx(delta, rel=1e-9)
        assert res.summary["stiffness_contrast"] > 1.0 / delta
        e22.append(res.summary["E22"])
    d1, d2 = abs(e22[1] - e22[0]), abs(e22[2] - e22[1])
    assert d2 < 0.2 * d1  # converging (about linearly in delta)
