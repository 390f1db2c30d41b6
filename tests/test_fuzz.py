"""Fuzz suite: random specimens, materials and loads up to and beyond failure.

Every specimen must end with records and one of the outcomes — no exception escapes, no
NaN or Inf reaches the records, the records are a consistent sequence of states.

Profiles (environment variable ``NCD_FUZZ_PROFILE``):

* ``fast`` (default, in ``make test``): a few dozen small specimens, derandomized so the
  suite is reproducible;
* ``stress`` (``make stress``): thousands of specimens up to 30 × 30; each example is
  appended to the JSON-lines file ``NCD_FUZZ_LOG`` for ``benchmarks/stress_summary.py``.
"""
import json
import math
import os
import re
import time

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from ncdtruss import Config, run
from ncdtruss.config import REATTACH, SCHEMES

PROFILE = os.environ.get("NCD_FUZZ_PROFILE", "fast")
MAX_CELLS = 12 if PROFILE == "fast" else 30
settings.register_profile("fast", max_examples=30, deadline=None, derandomize=True, database=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
settings.register_profile("stress", max_examples=int(os.environ.get("NCD_FUZZ_EXAMPLES", "1000")),
                          deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
settings.load_profile(PROFILE)

ENDINGS = ("completed", "runaway", "mechanism", "solver_failure")


@st.composite
def cases(draw):
    control = draw(st.sampled_from(("stress", "strain")))
    if control == "stress":
        peak = draw(st.floats(1e-3, 0.1)) * draw(st.sampled_from((-1.0, -1.0, 1.0)))
    else:
        peak = draw(st.floats(1e-3, 0.15)) * draw(st.sampled_from((-1.0, -1.0, 1.0)))
    return dict(
        disorder=draw(st.floats(0.0, 1.0)),
        connectivity=draw(st.floats(1.0, 1.6)),
        detach_strain=10 ** draw(st.floats(-4.0, math.log10(0.2))),
        nx=draw(st.integers(4, MAX_CELLS)),
        ny=draw(st.integers(4, MAX_CELLS)),
        seed=draw(st.integers(0, 2**31 - 1)),
        control=control,
        targets=[0.0, peak, 0.0],
        increments=draw(st.integers(3, 30 if PROFILE == "fast" else 60)),
        scheme=draw(st.sampled_from(SCHEMES)),
        reattach=draw(st.sampled_from(REATTACH)),
    )


def _config(c):
    cfg = Config()
    s = cfg.specimen
    s.disorder, s.connectivity, s.nx, s.ny, s.seed = c["disorder"], c["connectivity"], c["nx"], c["ny"], c["seed"]
    cfg.material.detach_strain = c["detach_strain"]
    cfg.load.control, cfg.load.targets, cfg.load.increments = c["control"], c["targets"], c["increments"]
    cfg.scheme.name, cfg.scheme.reattach = c["scheme"], c["reattach"]
    return cfg


@given(cases())
def test_every_specimen_ends_with_records_and_an_outcome(c):
    radius = c["connectivity"] * math.sqrt(2.0)
    assume(radius < c["nx"] / 2)  # R < L/2 (the config rejects the others, tested elsewhere)
    t0 = time.perf_counter()
    res = run(_config(c).validate())
    wall = time.perf_counter() - t0
    s = res.summary
    log = os.environ.get("NCD_FUZZ_LOG")
    if log:
        with open(log, "a") as fh:
            fh.write(json.dumps({"case": c, "outcome": s["outcome"], "reason": s["reason"],
                                 "rungs": s["rungs"], "states": s["states"], "wall": wall,
                                 "particles": s["particles"]}) + "\n")
    assert s["outcome"] in ENDINGS
    assert (s["outcome"] == "completed") == (s["reason"] == "")
    # a Python exception caught by the runner is a bug, not an outcome of the model
    assert not re.match(r"^\w+(Error|Exception) at load", s["reason"]), s["reason"]
    rec = res.records
    n = len(rec["state"])
    if s["outcome"] != "mechanism":
        assert n >= 1
    assert np.array_equal(rec["state"], np.arange(n))
    for name, col in rec.items():
        col = np.asarray(col, float)
        if name == "sigma22_norm" and s["VfE"] == 0:
            continue
        assert np.isfinite(col).all(), name
    if n:
        assert np.all(np.diff(rec["detachments"]) >= 0) and np.all(np.diff(rec["attachments"]) >= 0)
        assert np.all(rec["bonds"] >= 0) and np.all(rec["L"] > 0) and np.all(rec["H"] > 0)
    if s["outcome"] == "completed":
        assert rec["load"][-1] == c["targets"][-1]
        assert rec["branch"][-1] == 1 and rec["increment"][-1] == c["increments"]
    json.dumps(s, allow_nan=True)  # the summary serializes
