"""Checkpoint and restart of one run, and the periodic flushing of its records.

A checkpoint (``checkpoint.npz`` in the run directory) is taken between two load
increments and holds everything the rest of the run depends on: the positions and the
period, the bond set (with rest lengths and birth states), the re-attach block list, the
records and the event log so far, the cumulative counters and work, the position in the
load history, and the positions at which the current equilibrium's DOF map was built
(the rigidity of a particle depends on them). A restarted run therefore repeats the
uninterrupted run's arithmetic exactly: its records are equal bit for bit.

:class:`RunWriter` is the hook that the CLI attaches to a run: it writes the run's
configuration and positions at the start, rewrites records.csv / events.csv /
summary.json atomically every ``output.flush_seconds`` of wall time and at every
checkpoint, so a run killed at any moment leaves valid records up to a recent state.
"""
from __future__ import annotations

import io as _io
import json
import os
import time

import numpy as np

from ..bonds import Bonds
from ..errors import InputError
from ..runner import COLUMN_NAMES, Runner
from ..specimen import Specimen

CHECKPOINT = "checkpoint.npz"
FORMAT = 1
_BOND_FIELDS = ("i", "j", "shift", "d0", "born")
_SCALARS = ("period", "load", "n_det", "n_att", "e_det", "work", "newton_total", "_its", "avalanche",
            "_new_avalanche", "_elastic_since_record", "_rung", "linear_fallbacks")


def _bonds_arrays(prefix, b: Bonds, out):
    for f in _BOND_FIELDS:
        out[f"{prefix}_{f}"] = getattr(b, f)


def _bonds_from(prefix, z) -> Bonds:
    return Bonds(*(z[f"{prefix}_{f}"] for f in _BOND_FIELDS))


def _concat_bonds(lst):
    if not lst:
        return Bonds(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    out = lst[0]
    for b in lst[1:]:
        out = out.concat(b)
    return out


def save(runner: Runner, path: str) -> None:
    """Write ``runner``'s state to ``path`` (an .npz), atomically."""
    from .files import atomic_write_bytes

    r = runner
    out = {"format": np.array(FORMAT), "x": r.x, "blocked": r.blocked,
           "positions0": r.specimen.positions, "cells": r.specimen.cell,
           "position": np.array(r.position, np.int64),
           "last_detached": np.array(bool(r._last_detached)),
           "moduli": np.array(r.moduli, float)}
    for k in _SCALARS:
        out[k] = np.array(getattr(r, k))
    _bonds_arrays("bonds", r.bonds, out)
    _bonds_arrays("since_det", _concat_bonds(r.detached_since), out)
    _bonds_arrays("since_att", _concat_bonds(r.attached_since), out)
    if r.eq is not None:
        out["eq_x"], out["eq_period"] = r._eq_built[0], np.array(r._eq_built[1])
    rec = r.partial_result()
    for c in COLUMN_NAMES:
        out[f"rec_{c}"] = rec.records[c]
    for k, col in (enumerate(zip(*r.events)) if r.events else []):
        out[f"ev_{k}"] = np.concatenate(col)
    out["n_event_cols"] = np.array(len(r.events[0]) if r.events else 0)
    out["rungs"] = np.array(json.dumps(r.rungs))
    buf = _io.BytesIO()
    np.savez(buf, **out)
    atomic_write_bytes(path, buf.getvalue())


def restore(run_dir: str, progress=None, observers=(), hooks=(), comm=None) -> Runner:
    """A Runner positioned at the checkpoint of ``run_dir`` (with its config.toml)."""
    from ..config import load

    cpath = os.path.join(run_dir, CHECKPOINT)
    if not os.path.exists(cpath):
        raise InputError(f"--restart {run_dir}: no {CHECKPOINT} there (run with --checkpoint-every N to make one)")
    cfg = load(os.path.join(run_dir, "config.toml"))
    try:
        z = dict(np.load(cpath, allow_pickle=False))
    except (OSError, ValueError) as e:
        raise InputError(f"{cpath}: not a readable checkpoint ({e})") from None
    if int(z.get("format", -1)) != FORMAT:
        raise InputError(f"{cpath}: checkpoint format {z.get('format')} is not {FORMAT}")
    sp = Specimen(z["positions0"], z["cells"], cfg.specimen.nx, cfg.specimen.ny, cfg.specimen.ax,
                  cfg.specimen.ay)
    if len(sp.positions) != sp.nx * sp.ny:
        raise InputError(f"{cpath}: {len(sp.positions)} particles do not fit the config's "
                         f"{sp.nx} x {sp.ny} cells")
    r = Runner(cfg, sp, progress, observers, hooks, comm=comm)
    r.x = z["x"].copy()
    r.blocked = z["blocked"]
    r.position = tuple(int(v) for v in z["position"])
    r._last_detached = bool(z["last_detached"])
    r.moduli = tuple(float(v) for v in z["moduli"])
    for k in _SCALARS:
        if k in z:  # (linear_fallbacks: absent from checkpoints written before it existed)
            setattr(r, k, z[k].item())
    r.bonds = _bonds_from("bonds", z)
    d, a = _bonds_from("since_det", z), _bonds_from("since_att", z)
    r.detached_since = [d] if len(d) else []
    r.attached_since = [a] if len(a) else []
    r.rungs = json.loads(str(z["rungs"]))
    nrows = len(z["rec_state"])
    r.rows = [{c: z[f"rec_{c}"][k].item() for c in COLUMN_NAMES} for k in range(nrows)]
    if int(z["n_event_cols"]):
        r.events = [tuple(z[f"ev_{k}"] for k in range(int(z["n_event_cols"])))]
    if "eq_x" in z:  # rebuild the equilibrium at the positions it was built at
        x_now, p_now = r.x, r.period
        r.x, r.period = z["eq_x"].copy(), float(z["eq_period"])
        r.equilibrium()
        r.x, r.period = x_now, p_now
        if r.control == "strain":
            r.eq.set_prescribed(r._top_flat, r.x[sp.top, 1])
    return r


class RunWriter:
    """Hook writing a run's files while it runs (see the module docstring)."""

    def __init__(self, outdir: str, cfg, checkpoint_every: int = 0, flush_seconds: float = 30.0):
        self.outdir = outdir
        self.cfg = cfg
        self.every = int(checkpoint_every)
        self.flush_seconds = float(flush_seconds)
        self._last = time.monotonic()

    def start(self, runner: Runner) -> None:
        from .files import atomic_write, positions_csv

        os.makedirs(self.outdir, exist_ok=True)
        atomic_write(os.path.join(self.outdir, "config.toml"), self.cfg.to_toml())
        atomic_write(os.path.join(self.outdir, "positions.csv"), positions_csv(runner.specimen.positions))

    def __call__(self, runner: Runner, done: int, total: int) -> None:
        cp = self.every > 0 and done % self.every == 0 and done < total
        if cp:
            save(runner, os.path.join(self.outdir, CHECKPOINT))
        if cp or (self.flush_seconds > 0 and time.monotonic() - self._last >= self.flush_seconds):
            self.flush(runner)

    def flush(self, runner: Runner) -> None:
        from .files import write_records

        write_records(runner.partial_result(), self.outdir)
        self._last = time.monotonic()
