"""Ensembles of independent specimens (paper section 4; docs/model.md §2, §15).

``run_ensemble`` runs specimens k = 0 … N−1 for each disorder λ. Specimen k of every λ
draws its positions from the k-th child of ``SeedSequence(seed)`` (the same ξ, η for every
λ: common random numbers, so differences between λ are not sampling noise), so any one
can be regenerated alone with ``ncdtruss run --set specimen.disorder=λ --set
specimen.index=k``.

Layout of an ensemble directory::

    ensemble.toml                       the base configuration (checked on resume)
    runs/lambda_0.600/s000017/          one specimen: records.csv, summary.json
    aggregate/                          the tables of :mod:`ncdtruss.aggregate`

A specimen is finished when its ``summary.json`` exists (it is written last, atomically);
re-running the same command skips finished specimens, so an interrupted ensemble resumes
where it stopped. A specimen whose run raises is recorded with outcome ``failed`` and its
reason; the ensemble goes on.

Work is shared out in three ways that give identical files: serially, over ``jobs``
local processes (spawned; PETSc is initialised in each worker with the same options), or
over the ranks of ``mpiexec -n K`` (each rank runs its share on ``COMM_SELF``; rank 0
aggregates).
"""
from __future__ import annotations

import copy
import json
import os
import sys
import time
import traceback

from ..config import Config, from_dict
from ..errors import InputError
from ..outcomes import FAILED, INTERRUPTED, SOLVER_FAILURE
from .store import lambda_values, read_specimen, specimen_dir



def specimen_config(base: Config, lam: float, k: int) -> Config:
    cfg = copy.deepcopy(base)
    cfg.specimen.disorder = float(lam)
    cfg.specimen.index = int(k)
    cfg.output.write = []  # no time series in ensembles
    return cfg.validate()


def _base_dict(base: Config) -> dict:
    d = base.to_dict()
    d["specimen"].pop("disorder")
    d["specimen"].pop("index")
    d.pop("output")
    return d


def run_specimen(base_dict: dict, lam: float, k: int, root: str, keep_records: bool = True) -> dict:
    """Run one specimen and write its records and summary; returns the summary.
    Never raises for a failed run: the failure is the recorded outcome."""
    from ..execute import run

    t0 = time.perf_counter()
    try:
        res = run(specimen_config(from_dict(base_dict), lam, k))
        if res.outcome == INTERRUPTED:  # Ctrl-C inside the run: stop the ensemble, keep nothing of it
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        raise
    except Exception as e:  # noqa: BLE001 - recorded, the ensemble goes on
        res = {"outcome": FAILED, "reason": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc(limit=5)}
    return write_specimen(root, lam, k, base_dict, res, time.perf_counter() - t0, keep_records)


# specimens advanced together by the batch engine (ncdtruss.batch): large enough to share
# the Python cost of a Newton iteration, small enough that their factorizations stay in cache
BATCH = 8


def run_specimens(base_dict: dict, tasks, root: str, keep_records: bool = True) -> list:
    """Run the specimens ``tasks`` = [(λ, k), ...] together through the batch engine when
    they can take it (the event scheme, ...: :func:`ncdtruss.batch.eligible`), else one by
    one; write each and return their summaries. A batch that raises is run again one by
    one, so that the failure is the one specimen's recorded outcome."""
    from ..batch import eligible, run_batch

    cfgs = [specimen_config(from_dict(base_dict), lam, k) for lam, k in tasks]
    if len(tasks) < 2 or not all(eligible(c) for c in cfgs):
        return [run_specimen(base_dict, lam, k, root, keep_records) for lam, k in tasks]
    t0 = time.perf_counter()
    try:
        results = run_batch(cfgs)
    except KeyboardInterrupt:
        raise
    except Exception:  # noqa: BLE001 - isolate the specimen that fails
        return [run_specimen(base_dict, lam, k, root, keep_records) for lam, k in tasks]
    if any(r.outcome == INTERRUPTED for r in results):
        raise KeyboardInterrupt
    wall = (time.perf_counter() - t0) / len(tasks)
    return [write_specimen(root, lam, k, base_dict, r, wall, keep_records) for (lam, k), r in zip(tasks, results)]


def write_specimen(root, lam, k, base_dict, res, wall, keep_records) -> dict:
    """Write a specimen's records (if kept) and its summary last; ``res`` a Result or the
    summary of a failure."""
    from ..io.files import atomic_write, records_csv, _jsonable

    out = specimen_dir(root, lam, k)
    os.makedirs(out, exist_ok=True)
    if isinstance(res, dict):
        summary = res
    else:
        summary = dict(res.summary)
        if keep_records:
            atomic_write(os.path.join(out, "records.csv"), records_csv(res.records))
    summary.update({"lambda": float(lam), "index": int(k), "seed": int(base_dict["specimen"]["seed"]),
                    "wall_time_s": wall})
    atomic_write(os.path.join(out, "summary.json"), json.dumps(_jsonable(summary), indent=1) + "\n")
    return summary


def chunks(tasks, size=None):
    """``tasks`` in consecutive groups of ``size`` (BATCH)."""
    size = size or BATCH
    return [tasks[a:a + size] for a in range(0, len(tasks), size)]


def _check_base(root: str, base: Config):
    """Write ensemble.toml, or check that an existing one has the same base config."""
    from ..io.files import atomic_write

    path = os.path.join(root, "ensemble.toml")
    mine = _base_dict(base)
    if os.path.exists(path):
        from ..config import load

        other = _base_dict(load(path))
        if other != mine:
            diff = [f"{s}.{k}" for s in mine for k in mine[s] if other.get(s, {}).get(k) != mine[s][k]]
            raise InputError(f"{path}: this directory holds an ensemble with a different configuration "
                             f"(differs in {', '.join(diff)}); use another -o DIR or delete it")
        return
    os.makedirs(root, exist_ok=True)
    atomic_write(path, base.to_toml())


def _worker_init(petsc_args):
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from .._petsc import init_petsc

    init_petsc(list(petsc_args))


def _mpi_comm():
    """COMM_WORLD when running under mpiexec with more than one rank, else None."""
    if not any(v in os.environ for v in ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "MPI_LOCALNRANKS")):
        return None
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    return comm if comm.Get_size() > 1 else None


class _Bar:
    """A rich progress bar on a terminal; silent otherwise."""

    def __init__(self, total, enabled):
        self.failed = 0
        self.bar = None
        if enabled and total and sys.stderr.isatty():
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                       TimeRemainingColumn)

            self.bar = Progress(TextColumn("specimens"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("{task.fields[failed]} failed"), TimeRemainingColumn(),
                                transient=True)
            self.task = self.bar.add_task("", total=total, failed=0)
            self.bar.start()

    def advance(self, summary):
        if summary.get("outcome") in (FAILED, SOLVER_FAILURE):
            self.failed += 1
        if self.bar is not None:
            self.bar.update(self.task, advance=1, failed=self.failed)

    def stop(self):
        if self.bar is not None:
            self.bar.stop()


def run_ensemble(base: Config, lambdas, specimens: int, root: str, jobs: int = 1, petsc_args=(),
                 progress: bool = True, log=print, keep_records: bool = True):
    """Run (or resume) an ensemble; returns the aggregate tables (on rank 0; None elsewhere).
    ``keep_records = False`` keeps only each specimen's summary (no mean history)."""
    from .aggregate import aggregate, write_aggregate

    lambdas = [float(v) for v in lambdas]
    if not lambdas:
        raise InputError("--lambdas: give at least one disorder value, e.g. --lambdas 0.2,0.4")
    for v in lambdas:
        if not 0.0 <= v <= 1.0:
            raise InputError(f"--lambdas: disorder {v} is not in [0, 1]")
    if specimens < 1:
        raise InputError(f"--specimens = {specimens}: expected an integer >= 1")
    if jobs < 1:
        raise InputError(f"--jobs = {jobs}: expected an integer >= 1")
    base = copy.deepcopy(base)
    base.specimen.index = -1
    for lam in lambdas:  # a λ that cannot make a valid specimen fails here, not N times
        specimen_config(base, lam, 0)
    comm = _mpi_comm()
    rank = comm.Get_rank() if comm is not None else 0
    tasks = [(lam, k) for lam in lambdas for k in range(specimens)]
    pending, error = None, None
    if rank == 0:
        try:
            _check_base(root, base)
            pending = [t for t in tasks if read_specimen(root, *t) is None]
        except (InputError, OSError, ValueError) as e:  # every rank must hear of it, or they wait forever
            error = e if isinstance(e, InputError) else InputError(f"{root}: {e}")
        if error is None and log and len(pending) < len(tasks):
            log(f"resuming: {len(tasks) - len(pending)} of {len(tasks)} specimens already finished in {root}")
    if comm is not None:
        pending, msg = comm.bcast((pending, str(error) if error else None), root=0)
        if msg is not None:
            raise InputError(msg)
    elif error is not None:
        raise error
    bd = _base_dict(base)
    bd["output"] = {"dir": root}
    t0 = time.perf_counter()
    interrupted = False
    if comm is not None:  # each rank its share, on COMM_SELF; rank 0 aggregates from the files
        interrupted = _run_here(bd, pending[rank::comm.Get_size()], root, progress and rank == 0, keep_records)
        interrupted = comm.allreduce(interrupted, op=_mpi_lor())
    elif jobs == 1:
        interrupted = _run_here(bd, pending, root, progress, keep_records)
    else:
        interrupted = _run_pool(bd, pending, root, jobs, petsc_args, progress, keep_records)
    wall = time.perf_counter() - t0
    if rank != 0:
        return None
    if interrupted:
        done = sum(read_specimen(root, *t) is not None for t in tasks)
        raise KeyboardInterrupt(f"ensemble interrupted: {done} of {len(tasks)} specimens finished in {root}; "
                                f"run the same command again to resume")
    tables = aggregate(root, lambdas, specimens)
    write_aggregate(tables, os.path.join(root, "aggregate"))
    tables["wall_time_s"] = wall
    tables["root"] = root
    tables["n_specimens"] = specimens
    return tables


def _run_here(bd, tasks, root, progress, keep_records) -> bool:
    """Run ``tasks`` in this process (in batches); True if interrupted."""
    bar = _Bar(len(tasks), progress)
    try:
        for chunk in chunks(tasks):
            for summary in run_specimens(bd, chunk, root, keep_records):
                bar.advance(summary)
    except KeyboardInterrupt:
        return True
    finally:
        bar.stop()
    return False


def _mpi_lor():
    from mpi4py import MPI

    return MPI.LOR


def _run_pool(bd, pending, root, jobs, petsc_args, progress, keep_records=True) -> bool:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    ctx = mp.get_context("spawn")
    bar = _Bar(len(pending), progress)
    ex = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init,
                             initargs=(tuple(petsc_args),))
    try:
        # batches of BATCH, dealt round-robin so that the workers finish together
        futs = {ex.submit(run_specimens, bd, chunk, root, keep_records): chunk
                for chunk in chunks(pending, min(BATCH, max(1, -(-len(pending) // jobs))))}
        lost = 0
        for f in as_completed(futs):
            try:
                done = f.result()
            except KeyboardInterrupt:
                raise
            except BrokenProcessPool:  # a worker died (memory, signal): those specimens stay to do
                lost += len(futs[f])
                continue
            except Exception as e:  # noqa: BLE001 - an error outside the run: record it, go on
                done = [_record_failure(root, lam, k, bd, f"worker process failed: {type(e).__name__}: {e}")
                        for lam, k in futs[f]]
            for s in done:
                bar.advance(s)
        if lost:
            bar.stop()
            ex.shutdown()
            raise RuntimeError(f"a worker process died; {lost} specimens were not run (the finished ones are kept "
                               "in the ensemble directory): run the same command again to resume")
    except KeyboardInterrupt:
        ex.shutdown(wait=False, cancel_futures=True)
        bar.stop()
        return True
    bar.stop()
    ex.shutdown()
    return False


def _record_failure(root, lam, k, bd, reason):
    from ..io.files import atomic_write

    s = {"outcome": FAILED, "reason": reason, "lambda": lam, "index": k, "seed": bd["specimen"]["seed"]}
    out = specimen_dir(root, lam, k)
    os.makedirs(out, exist_ok=True)
    atomic_write(os.path.join(out, "summary.json"), json.dumps(s, indent=1) + "\n")
    return s


def parse_lambdas(text: str):
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"--lambdas {text!r}: expected comma-separated numbers in [0, 1], e.g. 0.2,0.4,0.6") from None
    return vals


__all__ = ["run_ensemble", "run_specimen", "read_specimen", "specimen_config", "specimen_dir",
           "parse_lambdas", "lambda_values"]
