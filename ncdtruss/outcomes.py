"""How a run ends: the outcomes, what they mean, and the exit status of ``ncdtruss run``.

The one definition of each outcome name; every other module refers to these constants.
"""

COMPLETED = "completed"            # the whole load history was followed
RUNAWAY = "runaway"                # the flow at a fixed load does not stop (a result of the model)
MECHANISM = "mechanism"            # no equilibrium at zero load / no load path from the start
SOLVER_FAILURE = "solver_failure"  # no equilibrium found although nothing showed a runaway
INTERRUPTED = "interrupted"        # Ctrl-C (or a stop asked for); records up to the last state kept
BUDGET = "budget"                  # the run's budget of events or seconds ran out; records kept (exact so far)
FAILED = "failed"                  # ensembles only: the specimen's run raised (the reason is recorded)
RUNNING = "running"                # a partial result of a run still going

# the ends of a run, in the order tables list them
ENDINGS = (COMPLETED, RUNAWAY, MECHANISM, SOLVER_FAILURE, BUDGET)
OUTCOMES = ENDINGS + (INTERRUPTED,)
# outcomes a finished ensemble specimen can have
FINISHED = ENDINGS + (FAILED,)

EXIT_BAD_INPUT = 2
EXIT = {COMPLETED: 0, RUNAWAY: 3, MECHANISM: 4, SOLVER_FAILURE: 5, BUDGET: 6, INTERRUPTED: 130}
MEANING = {
    COMPLETED: "the whole load history was followed",
    RUNAWAY: "the flow at a fixed load does not stop (|eps22| passed solver.runaway_strain, or the "
             "specimen came apart): a result of the model, recorded with its stress",
    MECHANISM: "the specimen has no equilibrium at zero load (a top-row particle has no load path)",
    SOLVER_FAILURE: "no equilibrium was found although nothing showed a runaway (the reason names where)",
    INTERRUPTED: "stopped by the user; the records up to the last state are kept",
    BUDGET: "the budget of events (scheme.max_events) or seconds (scheme.max_seconds) ran out: the records up "
            "to there are what the scheme computes (exact for the event scheme); raise the budget, or take a "
            "fixed-increment scheme for a cheaper, approximate answer",
}


def exit_status(outcome: str) -> int:
    """The exit status of ``ncdtruss run`` for ``outcome`` (5 for anything unknown)."""
    return EXIT.get(outcome, EXIT[SOLVER_FAILURE])


def exit_help() -> str:
    """The exit-status paragraph of ``--help``."""
    return ("exit status: " + ", ".join(f"{EXIT[o]} {o.replace('_', ' ')}" for o in (COMPLETED, RUNAWAY,
            MECHANISM, SOLVER_FAILURE, BUDGET)) + f", {EXIT_BAD_INPUT} bad input,\n             "
            f"{EXIT[INTERRUPTED]} interrupted (records up to the last state are kept)")
