"""What a run will cost: an estimate of its number of events up front, and its budget.

A bond that is stretched by S since its (re)attachment slips (detaches, re-attaches at
zero strain): along a history that strains the specimen by Σ|Δε| in all, a bond slips
about a Σ|Δε| / S times, and the event scheme resolves every slip. The estimate is
``events ≈ a M Σ|Δε| / S`` (M bonds; Σ|Δε| the strain targets' path under strain control,
the stress targets' path over the initial modulus E22 under stress control, where plastic
flow adds to it), with a = 0.3 fitted to measured runs: the default specimen (192 events,
a = 0.12 under stress control; 1,203 under strain control, a = 0.31) and a dense-slip
specimen (14 x 17, S = 1.14e-4: 322,000, a = 0.64). It is an order of magnitude, not more.
"""
from __future__ import annotations

import math
import time

from .outcomes import BUDGET
from .state import RunEnded

EVENTS_PER_STRAIN = 0.3
# an estimate above this gets a word before the run (and how to bound it)
MANY_EVENTS = 20000


def estimate_events(cfg, bonds: int, e22: float) -> int:
    """About how many attach/detach events the history of ``cfg`` takes for ``bonds``
    bonds and initial modulus ``e22`` (c0/ax)."""
    t = cfg.load.resolved_targets()
    path = sum(abs(b - a) for a, b in zip(t, t[1:]))
    if cfg.load.control == "stress":
        scale = 1.0
        if cfg.load.stress_units == "normalized":
            from .moduli import normalization

            scale = normalization(cfg.specimen.connectivity, cfg.specimen.ax, cfg.specimen.ay, cfg.material.c0)
        path = path * scale / e22 if e22 and math.isfinite(e22) and e22 > 0 else math.nan
    if not math.isfinite(path):
        return 0
    return int(round(EVENTS_PER_STRAIN * bonds * path / cfg.material.detach_strain))


class Budget:
    """The run's budget of events (``scheme.max_events``) and wall seconds
    (``scheme.max_seconds``); :meth:`check` ends the run with the outcome ``budget``."""

    def __init__(self, scheme_cfg, agree=None):
        self.max_events = int(scheme_cfg.max_events)
        self.max_seconds = float(scheme_cfg.max_seconds)
        self.t0 = time.perf_counter()
        # (on strips: the largest elapsed time over the processes, so that all stop together)
        self.agree = agree if agree is not None else (lambda v: v)

    def check(self, st):
        events = st.detachments + st.attachments
        if self.max_events and events > self.max_events:
            raise RunEnded(BUDGET, f"{events} events passed scheme.max_events = {self.max_events} at load "
                                   f"{st.load:.6g}; the records up to here are kept")
        if self.max_seconds and self.agree(time.perf_counter() - self.t0) > self.max_seconds:
            raise RunEnded(BUDGET, f"{self.max_seconds:g} s passed (scheme.max_seconds) at load {st.load:.6g}, "
                                   f"after {events} events; the records up to here are kept")
