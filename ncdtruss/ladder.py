"""The failure ladder: how an equilibrium at the next load is found (docs/stability.md).

Newton (rung 0); when it fails, the load step is halved (rung 1, up to
``solver.max_halvings`` times, the scheme retrying the shorter step); when the smallest
step still fails, the energy-descent path at that load (rung 2, :mod:`ncdtruss.descent`).
Every recorded state keeps the rung that found it.
"""
from __future__ import annotations

from .descent import descend
from .stages import solve_at

SOLVED = "solved"        # Newton found the equilibrium at the load
HALVE = "halve"          # Newton failed: retry with half the step
DESCENDED = "descended"  # the descent path found an equilibrium at the load (events applied on the way)


def reach(run, st, load, halvings: int) -> str:
    """Find the equilibrium at ``load`` after ``halvings`` halvings of the current step:
    SOLVED, HALVE (the caller halves its step) or DESCENDED; the run ends (an exception)
    when the descent path does not reach an equilibrium."""
    st.rung = 1 if halvings else 0
    if solve_at(run, st, load):
        return SOLVED
    if halvings < run.cfg.solver.max_halvings:
        st.halvings += 1
        return HALVE
    descend(run, st, load)
    st.rung = 2
    return DESCENDED
