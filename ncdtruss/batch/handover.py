"""A lane that leaves the batch goes on in the scalar path, from its last equilibrium."""
from __future__ import annotations

from ..driver import Run
from ..schemes import advance_event, avalanche
from .scheme import INIT, RELAX, ROOT


def continue_in_scalar_path(lane):
    """Finish ``lane``'s run with the scalar path (SNES and its failure ladder); returns its
    :class:`~ncdtruss.records.Result`.

    Where the lane was decides where the scalar path starts: at the beginning (the first
    equilibrium failed), inside an avalanche (the relax solve failed: the bond set has
    been updated at that load), or on the elastic path of an increment, from the lower end
    of the step or of the event bracket (an equilibrium with no event due)."""
    st = lane.sync()
    lane.solver.destroy()
    run = lane.run
    scalar = Run(run.cfg, run.specimen, run.observers, comm=None, state=st)
    scalar.initial_bonds = run.initial_bonds
    if lane.mode == INIT:
        return scalar.run(started=True)
    b, k, target, ends = lane.b, lane.k, lane.target, lane.ends
    if lane.mode == RELAX:
        load, elastic = lane.load_here, False
        st.x, st.period = lane.evaluate(lane.q)[:2]
    else:
        q_lo, load, _ = lane.lo
        st.x, st.period = lane.evaluate(q_lo)[:2]
        elastic = lane.elastic or lane.mode == ROOT
    scalar.control.apply(st, None, load)

    def first(run, st):
        if lane.mode == RELAX:
            avalanche(run, st, load, b, k, True, lane.rnd - 1)
        advance_event(run, st, load, target, b, k, ends, elastic)
        st.position = (b, k)
        n = run.cfg.load.increments
        run.notify_increment(b * n + k, (len(run.cfg.load.resolved_targets()) - 1) * n)

    return scalar.run(first=first, started=True)
