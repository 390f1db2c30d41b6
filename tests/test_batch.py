"""The batch engine (ncdtruss.batch): the same answer as the scalar path, and a batch of
specimens gives each specimen exactly what it gets alone."""
import numpy as np
import pytest

from ncdtruss import Config, run
from ncdtruss.batch import eligible, run_batch


def _cfg(k=0, engine="auto", **kw):
    c = Config()
    c.scheme.name = "event"
    c.solver.engine = engine
    c.specimen.index = k
    for key, v in kw.items():
        sec, name = key.split("__")
        setattr(getattr(c, sec), name, v)
    return c.validate()


def _events(res):
    """The event log's rows, in order (within one update: the scalar path's bond order)."""
    e = res.events
    return list(zip(e["state"], e["kind"], e["i"], e["j"], e["shift"]))


def _out_of_key_order(res, since=0):
    """How many rows of the event log (of the states from ``since`` on) come before a row
    of the same state and kind with a smaller pair key: rows that the lanes' pair sets
    (in key order) would have swapped."""
    from ncdtruss.bonds import pair_keys

    e = res.events
    key = pair_keys(e["i"], e["j"], e["shift"], res.specimen.n)
    state, kind = np.asarray(e["state"]), np.asarray(e["kind"])
    same = (state[1:] == state[:-1]) & (kind[1:] == kind[:-1]) & (state[1:] >= since)
    return int(np.count_nonzero(same & (key[1:] < key[:-1])))


def _same_final_bonds(a, b):
    """The final bond sets equal in the scalar path's order (its bond array's: initial
    bonds in theirs, then each update's attachments in key order), rest lengths to
    rounding (an attached bond's is its length at the event, found to the root tolerance)."""
    assert np.array_equal(a.bonds.i, b.bonds.i) and np.array_equal(a.bonds.j, b.bonds.j)
    assert np.array_equal(a.bonds.shift, b.bonds.shift)
    assert np.allclose(a.bonds.d0, b.bonds.d0, rtol=1e-7, atol=0)


def _close(a, b, rtol):
    """Records equal to ``rtol`` of each column's scale; integer columns exactly (but the
    Newton iteration counts, which the two paths count differently)."""
    assert len(a.records["state"]) == len(b.records["state"])
    for c in a.records:
        x, y = np.asarray(a.records[c]), np.asarray(b.records[c])
        if c == "newton_its":
            continue
        if x.dtype.kind == "f":
            scale = np.abs(x).max() or 1.0
            assert np.abs(x - y).max() <= rtol * scale, (c, np.abs(x - y).max() / scale)
        else:
            assert np.array_equal(x, y), c


@pytest.mark.parametrize("kw, swapped", [
    (dict(), 9),                                                     # the default specimen and cycle
    (dict(load__control="strain", load__increments=40), 110),
    (dict(scheme__reattach="after_leaving", load__increments=50, specimen__disorder=0.3,
          load__targets=[0.0, -0.013, 0.0]), 0),
    (dict(specimen__disorder=0.3, material__detach_strain=0.004), 2),
])
def test_the_batch_engine_gives_the_scalar_paths_answer(kw, swapped):
    """Same events (the event loads are found to scheme.load_tol = 1e-9 of the branch,
    Newton to 1e-12 c0), the same events at the same states in the same order, records
    equal to 1e-7 of each column's scale (measured: <= 1.1e-8, an event whose function
    barely crosses zero is located less sharply by both). ``swapped``: the log's rows
    out of pair-key order (measured; a bond attached earlier detaching in one update
    with an older one), which the lanes' pair sets, in key order, must not reorder."""
    a = run(_cfg(engine="snes", **kw))
    b = run_batch([_cfg(**kw)])[0]
    assert a.outcome == b.outcome and a.summary["detachments"] > 10
    _close(a, b, 1e-7)
    assert _events(a) == _events(b)
    assert (_out_of_key_order(a) > 0) == (swapped > 0)
    _same_final_bonds(a, b)
    for key in ("detachments", "attachments", "states", "initial_bonds", "final_bonds"):
        assert a.summary[key] == b.summary[key], key
    # to rounding: the scalar path's matrix pattern also holds the pairs within 1.02 R, so
    # its sums run in another order (measured 3e-15 relative)
    assert b.summary["E22"] == pytest.approx(a.summary["E22"], rel=1e-13)


def test_a_batch_gives_each_specimen_what_it_gets_alone():
    cfgs = [_cfg(k) for k in range(6)]
    together = run_batch(cfgs)
    assert {r.outcome for r in together} >= {"completed"}
    for cfg, r in zip(cfgs, together):
        alone = run_batch([cfg])[0]
        for c in r.records:
            assert np.array_equal(r.records[c], alone.records[c]), c
        for c in r.events:
            assert np.array_equal(r.events[c], alone.events[c]), c


def test_a_network_logs_its_events_in_the_files_bond_order(tmp_path):
    """A network's initial bonds are the file's, in its order (here not the pair keys'
    order: the file's particles are shuffled); the scalar path logs the detachments of
    one update in that order, and so does the batch engine."""
    from test_network_strips import shuffled_network

    shuffled_network(tmp_path / "net.vtu")
    kw = dict(specimen__network=str(tmp_path / "net.vtu"))
    a = run(_cfg(engine="snes", **kw))
    b = run_batch([_cfg(**kw)])[0]
    assert a.outcome == b.outcome == "completed" and a.summary["detachments"] > 50
    _close(a, b, 1e-7)
    assert _events(a) == _events(b)
    assert _out_of_key_order(a) > 10           # (measured: 25 of 185 rows)
    _same_final_bonds(a, b)


def test_a_lane_handed_to_the_scalar_path_keeps_the_scalar_bond_order(monkeypatch):
    """The lane's bonds go to the scalar path in its order, so the detachments it logs
    after the handover are in the order of a run on the scalar path throughout."""
    from ncdtruss.batch import engine as E

    handed = []
    handover = E.Engine.handover

    def spy(self, lane):
        handed.append(len(lane.st.records))
        return handover(self, lane)

    monkeypatch.setattr(E.Engine, "handover", spy)
    kw = dict(specimen__disorder=0.9, load__targets=[0.0, -0.08], load__increments=30)
    a = run(_cfg(engine="snes", **kw))
    b = run_batch([_cfg(**kw)])[0]
    assert a.outcome == b.outcome == "runaway"
    assert len(handed) == 1 and 10 < handed[0] < len(b.records["state"]) - 10   # (measured: after state 54 of 79)
    _close(a, b, 1e-7)
    assert _events(a) == _events(b)
    assert np.count_nonzero(np.asarray(a.events["state"]) >= handed[0]) > 100   # (measured: 713 rows)
    assert _out_of_key_order(a, since=handed[0]) > 0                              # (measured: 85)
    _same_final_bonds(a, b)


def test_a_runaway_in_the_batch_ends_at_the_scalar_paths_load():
    """A runaway: the batch engine ends the run as the scalar path does, at its load (to
    1e-8). (This specimen no longer leaves the batch on its way there; a lane that does is
    test_a_lane_handed_to_the_scalar_path_keeps_the_scalar_bond_order's.)"""
    kw = dict(specimen__disorder=0.8, load__targets=[0.0, -0.05, 0.0], load__increments=30)
    a = run(_cfg(engine="snes", **kw))
    b = run_batch([_cfg(**kw)])[0]
    assert a.outcome == b.outcome == "runaway"
    assert b.summary["runaway_sigma22"] == pytest.approx(a.summary["runaway_sigma22"], rel=1e-8)


def test_which_runs_take_the_batch_engine():
    assert eligible(_cfg())
    assert not eligible(_cfg(engine="snes"))
    assert not eligible(_cfg(scheme__name="relaxed"))
    assert not eligible(_cfg(solver__linear="gamg"))
    assert not eligible(_cfg(output__checkpoint_every=10))
    assert not eligible(_cfg(), restart=True)


def test_the_step_predictor_stays_tame_across_a_load_reversal():
    """The peak on an output point: after the reversal the path comes back over loads
    equal to those of the way up but for rounding. An extrapolation through both (weights
    ~ (step / 1e-18)^2) put particles on top of each other (d = 0); the predictor leaves
    out a state closer than a quarter of the step to one it uses."""
    kw = dict(specimen__disorder=0.6, load__targets=[0.0, -0.01, 0.0])
    with np.errstate(divide="raise", invalid="raise"):
        b = run_batch([_cfg(k, **kw) for k in (1, 2)])
    for k, got in zip((1, 2), b):
        a = run(_cfg(k, engine="snes", **kw))
        assert a.outcome == got.outcome == "completed"
        _close(a, got, 1e-7)
        assert _events(a) == _events(got)


def test_after_events_the_step_predictor_moves_the_path_with_them(monkeypatch):
    """Under strain control most steps start from a state the events just left. The
    elastic path's earlier states, moved by the change the events made, predict the
    step's equilibrium: measured over a run, the prediction is much closer to the
    converged state than the state the step starts from (the predictor without a path),
    (measured on the paper's strain-control ensembles: 15% fewer Newton iterations in
    the steps, at λ = 0.4)."""
    from ncdtruss.batch import scheme

    seen = []                      # (|prediction - answer|, |start - answer|) of steps after events
    predict, solved = scheme.Lane.predict, scheme.Lane.solved

    def spy_predict(self, load):
        q = predict(self, load)
        self._spy = (q.copy(), self.q.copy()) if getattr(self, "shifted", False) else None
        self.shifted = False       # only the first step after the events
        return q

    def spy_solved(self, q, its, geo=None):
        spy = getattr(self, "_spy", None)
        if self.mode == scheme.STEP and spy is not None and len(spy[0]) == len(q):
            seen.append((np.abs(spy[0] - q).max(), np.abs(spy[1] - q).max()))
        self._spy = None
        return solved(self, q, its, geo)

    shift = scheme.Lane._shift_path

    def spy_shift(self):
        shift(self)
        self.shifted = bool(self.prev)

    monkeypatch.setattr(scheme.Lane, "predict", spy_predict)
    monkeypatch.setattr(scheme.Lane, "solved", spy_solved)
    monkeypatch.setattr(scheme.Lane, "_shift_path", spy_shift)
    res = run_batch([_cfg(0, load__control="strain", load__increments=40, specimen__disorder=0.4)])[0]
    assert res.outcome == "completed"
    errors = np.array(seen)
    assert len(errors) > 20
    ratio = np.median(errors[:, 0] / errors[:, 1])
    assert ratio < 0.05, ratio     # measured: 0.0015 over 196 such steps (1.0 without the shift)


def test_a_lane_solver_gives_its_petsc_objects_back(monkeypatch):
    """Every lane solver frees its factorization and its matrix's arrays when it is
    destroyed. With petsc4py 3.18 a KSP whose PC was fetched keeps both unless it is reset
    before it is destroyed: ~130 kB per pair-set build, a worker of `ncdtruss paper` grew
    by ~2 MB/s (measured; with the reset a process running batch after batch stays flat)."""
    import gc
    import weakref

    from ncdtruss.batch.lane import LaneSolver

    left, arrays = [], []
    destroy = LaneSolver.destroy

    def spy(self):
        arrays.append(weakref.ref(self.data))
        probe = self.pc.getFactorMatrix() if self.factor is not None else None
        destroy(self)
        if probe is not None:
            left.append(probe.getRefCount())     # 1: only the probe still holds the factor
            probe.destroy()

    monkeypatch.setattr(LaneSolver, "destroy", spy)
    run_batch([_cfg(k, specimen__disorder=0.6, load__targets=[0.0, -0.01, 0.0]) for k in (1, 2)])
    gc.collect()
    assert len(left) >= 2 and set(left) == {1}, left
    assert arrays and all(a() is None for a in arrays)


def _pair_set(seed=0):
    from ncdtruss.batch.lane import PairSet
    from ncdtruss.bonds import initial_bonds
    from ncdtruss.specimen import generate

    sp = generate(10, 12, 0.5, seed=seed)
    radius = 1.1 * np.sqrt(2.0)
    x = sp.positions
    return sp, PairSet(x, sp.period0, initial_bonds(x, sp.period0, radius), radius, sp.n, (sp.top, sp.bottom))


def _affine(sp, x, exx, eyy):
    yb = x[sp.bottom[0], 1]
    out = x.copy()
    out[:, 0] *= np.exp(exx)
    out[:, 1] = yb + (x[:, 1] - yb) * np.exp(eyy)
    return out, sp.period0 * np.exp(exx)


def test_the_pair_set_is_not_stale_under_the_macroscopic_strain_alone():
    """The affine part of the motion costs (R + skin) ε of the skin, not 2 ε H: a 3 %
    compression of a 12-row specimen (the top row moves 0.36 ay, more than the skin of
    0.1 R = 0.16) keeps the set; 20 % does not."""
    sp, ps = _pair_set()
    x, period = _affine(sp, sp.positions, 0.01, -0.03)
    assert 2 * np.abs(x - sp.positions).max() > ps.skin       # the old test (2 max|u| >= skin) rebuilt here
    assert not ps.stale(x, period)
    assert ps.stale(*_affine(sp, sp.positions, 0.0, -0.2))


@pytest.mark.parametrize("seed", range(6))
def test_a_pair_set_that_is_not_stale_holds_every_pair_within_r(seed):
    """Strain the specimen affinely and shake it (up to the skin in all): whenever the set
    says it is not stale, every pair within R at the new positions is in it; and the test
    says stale for some of these motions (it is not vacuous)."""
    from ncdtruss.bonds import pair_keys, pairs_within

    sp, ps = _pair_set(seed)
    rng = np.random.default_rng(seed)
    stale = 0
    for _ in range(40):
        e = rng.uniform(-0.15, 0.15, 2)
        x, period = _affine(sp, sp.positions, *e)
        x = x + rng.uniform(-1, 1, x.shape) * rng.uniform(0, 0.6) * ps.skin
        if ps.stale(x, period):
            stale += 1
            continue
        i, j, s, _ = pairs_within(x, period, ps.radius)
        assert np.isin(pair_keys(i, j, s, sp.n), ps.key).all()
    assert 0 < stale < 40


def test_the_batch_and_a_lane_agree_on_a_stale_pair_set(monkeypatch):
    """BatchArrays.stale (all lanes at once) says what each lane's PairSet.stale says, at
    every iteration of a strain-controlled batch that rebuilds its pair sets."""
    from ncdtruss.batch import engine as E

    seen = {"checks": 0, "stale": 0}
    orig = E.Engine._iterate

    def checked(self, live):
        A = self.arrays
        x, period = A.positions(A.q, A.base_x, A.base_period)
        got = A.stale(x, period)
        for k, ln in enumerate(live):
            assert got[k] == ln.pairs.stale(x[A.po[k]:A.po[k + 1]], float(period[k]))
        seen["checks"] += 1
        seen["stale"] += int(got.sum())
        return orig(self, live)

    monkeypatch.setattr(E.Engine, "_iterate", checked)
    run_batch([_cfg(k, load__control="strain", load__increments=20, load__targets=[0.0, -0.2]) for k in range(2)])
    assert seen["checks"] > 100 and seen["stale"] > 0


@pytest.mark.parametrize("nx, ny, disorder, detach, peak", [(4, 4, 0.125, 1e-3, -0.125),
                                                           (4, 6, 0.021020494166126284, 1e-4, -0.06709841160128034)])
def test_a_new_pair_set_keeps_the_unknowns_layout(monkeypatch, nx, ny, disorder, detach, peak):
    """A lane whose pair set goes stale in the middle of a step or a root bracket keeps its
    DOF map (the bonds are the same; the scalar path builds the map when they change), so
    the unknowns of the bracket's ends keep one layout. Found by the fuzz test: tiny
    specimens under 7-12 % strain, where a map built again at the new positions had other
    rattlers, and the secant between the ends failed on arrays of two lengths."""
    from ncdtruss.batch import scheme

    built = []
    real = scheme.LaneSolver

    def spy(*a, **k):
        built.append(a[-1] if len(a) > 6 else k.get("dm"))
        return real(*a, **k)

    monkeypatch.setattr(scheme, "LaneSolver", spy)
    cfg = Config()
    s = cfg.specimen
    s.nx, s.ny, s.disorder, s.connectivity, s.seed = nx, ny, disorder, 1.0, 0
    cfg.material.detach_strain = detach
    cfg.load.control, cfg.load.targets, cfg.load.increments = "strain", [0.0, peak, 0.0], 3
    cfg.scheme.name, cfg.scheme.reattach = "event", "after_leaving"
    res = run(cfg.validate())
    # (how far past its handover to the scalar path the 4 x 4 run goes depends on rounding
    # there: 46 states when the lane handed its bonds over in key order, 40 in the scalar
    # order, 59 on the scalar path throughout; the check is that it completes far past the
    # states where its pair set goes stale)
    assert res.outcome == "completed" and len(res["state"]) >= 35
    assert any(dm is not None for dm in built)      # a pair set went stale and kept its map
