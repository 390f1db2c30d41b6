"""Golden runs: representative runs whose outputs a refactoring must not change.

Each case is a full configuration (every key written out in ``<case>/config.toml``, so a
later change of a default does not move it) plus how it is run. ``regenerate.py`` runs
them and stores ``records.csv``, ``events.csv`` and ``summary.json`` (without wall
times); ``tests/test_golden.py`` runs them again and compares.

Regenerate only when a change is *meant* to move the numbers, and say so in the commit.
"""

# name: (--set overrides on top of the defaults of the day they were made, MPI ranks, kind)
CASES = {
    # the default specimen and cycle, each scheme
    "relaxed-stress": ([], 1, "run"),
    "staggered-stress": (["scheme.name=staggered", "specimen.nx=8", "specimen.ny=8", "specimen.disorder=0.6",
                          "specimen.seed=2", "load.increments=30"], 1, "run"),
    "event-stress": (["scheme.name=event"], 1, "run"),
    # strain control: relaxed and event; one whose avalanche goes down the descent path
    "relaxed-strain": (["load.control=strain", "load.increments=40"], 1, "run"),
    "event-strain": (["load.control=strain", "scheme.name=event", "load.increments=20"], 1, "run"),
    "descent-strain": (["load.control=strain", "material.detach_strain=5e-4", "load.increments=20",
                        "specimen.nx=8", "specimen.ny=8"], 1, "run"),
    # the other re-attach rule
    "after-leaving": (["scheme.reattach=after_leaving", "load.increments=50"], 1, "run"),
    # a runaway through the descent path (relaxed) and one found by the event scheme
    "runaway-relaxed": (["specimen.disorder=0.8", "load.targets=[0,-0.05,0]", "load.increments=30"], 1, "run"),
    "runaway-event": (["specimen.disorder=0.8", "load.targets=[0,-0.05,0]", "load.increments=30",
                       "scheme.name=event"], 1, "run"),
    # a mechanism: R below the spacing leaves the top row without a load path
    "mechanism": (["specimen.connectivity=0.5", "specimen.nx=6", "specimen.ny=6"], 1, "run"),
    # rattlers from the start (sparse network)
    "rattlers": (["specimen.nx=8", "specimen.ny=8", "specimen.disorder=0.9", "specimen.connectivity=0.8",
                  "load.increments=10"], 1, "run"),
    # the iterative linear solver (GMRES + field split with GAMG)
    "gamg": (["solver.linear=gamg", "specimen.nx=12", "specimen.ny=12", "load.increments=30"], 1, "run"),
    # one specimen distributed over two MPI ranks (MUMPS); compared to TOLERANCE below
    "mpi2-relaxed": (["load.increments=40"], 2, "run"),
    # a small ensemble: per-specimen summaries and the aggregate tables
    "ensemble": (["specimen.nx=6", "specimen.ny=6", "load.increments=20"], 1, "ensemble"),
    # the batch engine (the default path of the event scheme): one run, and an ensemble
    # whose specimens go through it together
    "batch-event": (["scheme.name=event", "solver.engine=auto"], 1, "run"),
    "batch-strain": (["scheme.name=event", "solver.engine=auto", "load.control=strain", "load.increments=30"], 1,
                     "run"),
    "batch-ensemble": (["scheme.name=event", "solver.engine=auto", "specimen.nx=8", "specimen.ny=8",
                        "load.increments=20"], 1, "ensemble"),
}
# Cases compared to a relative tolerance instead of bit for bit, and why. Two MPI ranks
# are not bit-reproducible from one run to the next (measured: the last 2-3 digits move,
# ~1e-14 relative): the order of MUMPS's parallel sums and of MPI's reductions varies.
TOLERANCE = {"mpi2-relaxed": 1e-12}
ENSEMBLE_ARGS = ["--lambdas", "0.3,0.6", "--specimens", "3"]
# summary keys that are not results (they depend on the machine and the moment)
VOLATILE = ("wall_time_s",)
