"""The batch engine: the event scheme for many specimens at once (ensembles), or for one.

:func:`eligible` says whether a run can take it (the event scheme, serial, a direct
solve, no SNES options of the user's, no checkpoints); :func:`run_batch` runs a list of
configurations and returns their results in order. The engine is in
:mod:`ncdtruss.batch.engine`.
"""
from __future__ import annotations

# the largest specimen (unknowns) the batch engine takes: its lanes factor with PETSc's LU
# (this was "auto"'s direct limit when the engine was measured; against the scalar path's
# MUMPS between 4000 and 30 000 unknowns it has not been measured)
BATCH_MAX_DOFS = 30000


def eligible(cfg, comm=None, restart=False) -> bool:
    """Whether ``cfg``'s run goes through the batch engine (``solver.engine = "auto"``)."""
    from .._petsc import get_petsc

    if cfg.solver.engine == "snes" or cfg.scheme.name != "event" or restart:
        return False
    if comm is not None and comm.getSize() > 1:
        return False
    if cfg.solver.linear not in ("auto", "lu") or cfg.output.checkpoint_every > 0:
        return False
    s = cfg.specimen
    if not s.positions and not s.network and 2 * s.nx * s.ny + 1 > min(cfg.solver.direct_max_dofs, BATCH_MAX_DOFS):
        return False
    # a user's own options for ncdtruss's SNES and KSP: the scalar path reads them
    opts = get_petsc().Options().getAll()
    return not any(k.startswith("ncd_") and not k.startswith("ncd_batch_") for k in opts)


def run_batch(cfgs, specimens=None, observers=None):
    """Results (:class:`~ncdtruss.records.Result`) of the runs of ``cfgs``, in order."""
    from ..driver import Run
    from .engine import Engine

    specimens = specimens or [None] * len(cfgs)
    observers = observers or [()] * len(cfgs)
    runs = [Run(c.validate(), sp, obs) for c, sp, obs in zip(cfgs, specimens, observers)]
    return Engine(runs).run()
