"""Checkpoint and restart of one run, and the periodic flushing of its records.

A checkpoint (``checkpoint.npz`` in the run directory) is taken between two load
increments and holds the run's :class:`~ncdtruss.state.RunState` whole (every field of
the dataclass: positions, period, bonds with rest lengths and birth states, the
re-attach block list, the records and the event log so far, the counters, the position
in the load history, where the live topology's DOF map was built and where Newton's kept
Jacobian was assembled, and, when the bond set has just changed, the pattern the next
topology takes over) plus the specimen.
A restarted run therefore repeats the uninterrupted run's arithmetic exactly: its
records are equal bit for bit.

A run on strips (:mod:`ncdtruss.strip_run`) checkpoints on every process, each its own
state (:func:`save_strips`); nothing of the whole specimen is written, a restart
generates its strip again.

:class:`RunWriter` is the observer that the CLI attaches to a run: it writes the run's
configuration and positions at the start, and records.csv / events.csv / summary.json
atomically every ``output.flush_seconds`` of wall time and at every checkpoint, so a
run killed at any moment leaves valid records up to a recent state. On strips every
process has one: checkpoints and periodic writes are collective (the events of every
process are gathered), decided on all processes at once.
"""
from __future__ import annotations

import dataclasses
import io as _io
import os
import time

import numpy as np

from ..bonds import Bonds
from ..errors import InputError
from ..records import COLUMN_NAMES, EVENT_COLUMNS, records_arrays
from ..specimen import Specimen
from ..state import RunState

CHECKPOINT = "checkpoint.npz"
FORMAT = 2
_BOND_FIELDS = ("i", "j", "shift", "d0", "born")
_BOND_LISTS = ("detached_since", "attached_since")   # lists of Bonds, saved concatenated


def _concat_bonds(lst) -> Bonds:
    e = np.zeros(0, np.int64)
    out = Bonds(e, e, e, np.zeros(0))
    for b in lst:
        out = out.concat(b)
    return out


def state_arrays(st: RunState) -> dict:
    """Every field of ``st`` as named numpy arrays (an .npz's contents)."""
    out = {}
    for f in dataclasses.fields(st):
        v = getattr(st, f.name)
        if f.name == "records":
            rec = records_arrays(v)
            out.update({f"records.{c}": rec[c] for c in COLUMN_NAMES})
        elif f.name == "events":
            # (a run on strips logs two more columns, its ordering keys: events.extra_K)
            for k, col in enumerate(zip(*v)):
                name = EVENT_COLUMNS[k] if k < len(EVENT_COLUMNS) else f"extra_{k - len(EVENT_COLUMNS)}"
                out[f"events.{name}"] = np.concatenate(col)
        elif f.name in _BOND_LISTS or isinstance(v, Bonds):
            b = _concat_bonds(v) if f.name in _BOND_LISTS else v
            out.update({f"{f.name}.{k}": getattr(b, k) for k in _BOND_FIELDS})
        elif v is not None:
            out[f.name] = np.asarray(v)
    return out


def state_from_arrays(z: dict) -> RunState:
    """The inverse of :func:`state_arrays`."""
    kw = {}
    for f in dataclasses.fields(RunState):
        name = f.name
        if name == "records":
            n = len(z["records.state"])
            kw[name] = [{c: z[f"records.{c}"][k].item() for c in COLUMN_NAMES} for k in range(n)]
        elif name == "events":
            extra = sorted((k for k in z if k.startswith("events.extra_")), key=lambda k: int(k.rsplit("_", 1)[1]))
            kw[name] = [tuple(z[f"events.{c}"] for c in EVENT_COLUMNS) + tuple(z[k] for k in extra)] \
                if "events.state" in z else []
        elif name in _BOND_LISTS or name == "bonds":
            b = Bonds(*(z[f"{name}.{k}"] for k in _BOND_FIELDS))
            kw[name] = b if name == "bonds" else ([b] if len(b) else [])
        elif name in z:
            a = z[name]
            kw[name] = a.copy() if a.ndim and name in ("x", "blocked", "topology_x", "jacobian_x", "pattern_keys",
                                                       "spare_keys", "spare_dofs", "spare_active", "spare_free") else \
                tuple(a.tolist()) if a.ndim else a.item()
    return RunState(**kw)


def specimen_arrays(sp: Specimen) -> dict:
    """Every field of the specimen (a network's bonds included) as named arrays."""
    out = {}
    for f in dataclasses.fields(sp):
        v = getattr(sp, f.name)
        if isinstance(v, Bonds):
            out.update({f"specimen.bonds.{k}": getattr(v, k) for k in _BOND_FIELDS})
        elif v is not None:
            out[f"specimen.{f.name}"] = np.asarray(v)
    return out


def specimen_from_arrays(z: dict) -> Specimen:
    kw = {}
    for f in dataclasses.fields(Specimen):
        if f.name == "bonds":
            kw["bonds"] = Bonds(*(z[f"specimen.bonds.{k}"] for k in _BOND_FIELDS)) if "specimen.bonds.i" in z else None
        else:
            a = z.get(f"specimen.{f.name}")
            kw[f.name] = None if a is None else (a.copy() if a.ndim else a.item())
    return Specimen(**kw)


def _write_npz(path, arrays):
    from .files import atomic_write_bytes

    buf = _io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def save(run, path: str) -> None:
    """Write ``run``'s state and specimen to ``path`` (an .npz), atomically. A run on strips
    (collective): :func:`save_strips` in ``path``'s directory."""
    if hasattr(run, "strip_arrays"):
        save_strips(run, os.path.dirname(path) or ".")
        return
    out = {"format": np.array(FORMAT)}
    out.update(specimen_arrays(run.specimen))
    out.update(state_arrays(run.state))
    _write_npz(path, out)


def piece_path(run_dir, rank, generation) -> str:
    return os.path.join(run_dir, f"checkpoint_p{rank}_{generation:09d}.npz")


def save_strips(run, run_dir):
    """The checkpoint of a run on strips (collective): each process writes its own state
    (its strip's positions, bonds, event log, ...; nothing of the whole specimen, which a
    restart generates again, bit for bit) to ``checkpoint_pK_GGGGGGGGG.npz``, G the
    number of recorded states; then rank 0 writes ``checkpoint.npz``, which names the
    generation and the number of processes. Last, each process removes its older
    generations. A process killed at any point leaves ``checkpoint.npz`` naming a complete
    generation: the new one once it is written, else the one before."""
    v = run.view
    gen = len(run.state.records)
    piece = {"format": np.array(FORMAT), "rank": np.array(v.rank), "generation": np.array(gen)}
    piece.update(state_arrays(run.state))
    piece.update({f"strip.{k}": np.asarray(a) for k, a in run.strip_arrays().items()})
    _write_npz(piece_path(run_dir, v.rank, gen), piece)
    v.mpi.Barrier()
    if v.rank == 0:
        _write_npz(os.path.join(run_dir, CHECKPOINT),
                   {"format": np.array(FORMAT), "strips": np.array(v.size), "generation": np.array(gen)})
    v.mpi.Barrier()
    for f in os.listdir(run_dir):
        if f.startswith(f"checkpoint_p{v.rank}_") and f.endswith(".npz") and f != os.path.basename(
                piece_path(run_dir, v.rank, gen)):
            os.unlink(os.path.join(run_dir, f))


def remove_pieces(run_dir):
    """Remove a run on strips' checkpoint pieces (the run is over)."""
    for f in os.listdir(run_dir):
        if f.startswith("checkpoint_p") and f.endswith(".npz"):
            os.unlink(os.path.join(run_dir, f))


def _restore_strips(run_dir, cfg, z, observers, comm):
    from ..strip_run import StripRun

    cpath = os.path.join(run_dir, CHECKPOINT)
    size = 1 if comm is None else comm.getSize()
    procs, gen = int(z["strips"]), int(z["generation"])
    if size != procs:
        raise InputError(f"{cpath}: a checkpoint of a run on strips over {procs} processes; restart it on as "
                         f"many (mpiexec -n {procs} ncdtruss run --restart {run_dir}), not {size}")
    rank = comm.getRank()
    path = piece_path(run_dir, rank, gen)
    try:
        zp = dict(np.load(path, allow_pickle=False))
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: the checkpoint's piece of process {rank} is missing or unreadable ({e})") from None
    if int(zp.get("format", -1)) != FORMAT or int(zp.get("generation", -1)) != gen:
        raise InputError(f"{path}: not the piece of the checkpoint {cpath} names (generation {gen})")
    extra = {k[len("strip."):]: zp.pop(k) for k in list(zp) if k.startswith("strip.")}
    return StripRun(cfg, observers, comm, state=state_from_arrays(zp), strip=extra)


def restore(run_dir: str, observers=(), comm=None):
    """A :class:`~ncdtruss.driver.Run` positioned at the checkpoint of ``run_dir`` (with its
    config.toml)."""
    from ..config import load
    from ..driver import Run

    cpath = os.path.join(run_dir, CHECKPOINT)
    if not os.path.exists(cpath):
        raise InputError(f"--restart {run_dir}: no {CHECKPOINT} there (run with --checkpoint-every N to make one)")
    cfg = load(os.path.join(run_dir, "config.toml"))
    try:
        z = dict(np.load(cpath, allow_pickle=False))
    except (OSError, ValueError) as e:
        raise InputError(f"{cpath}: not a readable checkpoint ({e})") from None
    if int(z.get("format", -1)) != FORMAT:
        raise InputError(f"{cpath}: checkpoint format {z.get('format')} is not {FORMAT} (written by another "
                         "version of ncdtruss); run from the start")
    if "strips" in z:
        return _restore_strips(run_dir, cfg, z, observers, comm)
    sp = specimen_from_arrays(z)
    s = cfg.specimen
    if (sp.ax, sp.ay) != (s.ax, s.ay) or (sp.cell is not None and (sp.nx, sp.ny) != (s.nx, s.ny)):
        raise InputError(f"{cpath}: the checkpoint's specimen ({sp.n} particles, cells {sp.ax} x {sp.ay}) does not "
                         f"belong to {os.path.join(run_dir, 'config.toml')}")
    return Run(cfg, sp, observers, comm=comm, state=state_from_arrays(z))


class RunWriter:
    """Observer writing a run's files while it runs (see the module docstring)."""

    def __init__(self, outdir: str, cfg, checkpoint_every: int = 0, flush_seconds: float = 30.0, root=True):
        self.outdir = outdir
        self.cfg = cfg
        self.every = int(checkpoint_every)
        self.flush_seconds = float(flush_seconds)
        self.root = root           # (under MPI the other ranks' writers act only for a run on strips)
        self._last = time.monotonic()

    def start(self, run) -> None:
        from .files import atomic_write, positions_csv, remove_stale_temporaries

        if not self.root:
            return
        os.makedirs(self.outdir, exist_ok=True)
        remove_stale_temporaries(self.outdir)  # left by a process killed inside a write
        atomic_write(os.path.join(self.outdir, "config.toml"), self.cfg.to_toml())
        if not hasattr(run, "write_positions"):   # (a run on strips writes it from every process)
            atomic_write(os.path.join(self.outdir, "positions.csv"), positions_csv(run.specimen.positions))

    def on_increment(self, run, done: int, total: int) -> None:
        strips = hasattr(run, "strip_arrays")     # every process checkpoints and flushes together
        if not (self.root or strips):
            return
        cp = self.every > 0 and done % self.every == 0 and done < total
        if cp:
            save(run, os.path.join(self.outdir, CHECKPOINT))
        due = self.flush_seconds > 0 and time.monotonic() - self._last >= self.flush_seconds
        if strips and self.flush_seconds > 0:
            due = run.anyall(due)               # (one process's clock decides for all)
        if cp or due:
            self.flush(run)

    def flush(self, run) -> None:
        """Write the records so far (rank 0); on strips collective, with every process's
        events."""
        from .files import write_records

        res = run.partial_result()
        if self.root:
            write_records(res, self.outdir)
        self._last = time.monotonic()
