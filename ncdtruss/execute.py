"""Running a configuration: through the batch engine when it can take the run, else the
scalar path (:class:`~ncdtruss.driver.Run`). ``ncdtruss.run(cfg)`` is :func:`run`."""
from __future__ import annotations

from .config import Config
from .driver import Run
from .specimen import Specimen


def run(cfg: Config | None = None, specimen: Specimen | None = None, observers=()):
    """Run one specimen through ``cfg``'s load history; returns a :class:`~ncdtruss.records.Result`.

    >>> from ncdtruss import Config, run
    >>> res = run(Config())                    # the paper's defaults
    >>> res.summary["outcome"], res["sigma22"][-1]
    """
    cfg = (cfg or Config()).validate()
    return execute(Run(cfg, specimen, observers))


def make_run(cfg: Config, observers=(), comm=None, outdir=None):
    """The run of a validated ``cfg`` on the processes of ``comm`` (None: this one): under MPI
    on strips, nothing replicated (:mod:`ncdtruss.strip_run`) when the run can go there,
    else replicated (:mod:`ncdtruss.distributed`). ``outdir``: where a run on strips writes
    its initial positions (the command line's run directory; None: nowhere)."""
    if comm is not None and comm.getSize() > 1:
        from .strip_run import StripRun, strip_run_possible

        if not strip_run_possible(cfg):
            run = StripRun(cfg, observers=observers, comm=comm)
            run.outdir = outdir
            return run
    return Run(cfg, observers=observers, comm=comm)


def execute(run, restart=False):
    """Run ``run`` through the batch engine (a batch of one) when it can take it
    (:func:`ncdtruss.batch.eligible`), else the scalar path; returns its Result."""
    from .batch import eligible

    if not restart and not run.state.records and eligible(run.cfg, run.comm):
        from .batch.engine import Engine

        return Engine([run]).run()[0]
    return run.run()

