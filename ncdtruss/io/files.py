"""Writing and reading a run's records.

A run directory holds:

* ``records.csv``  — one row per equilibrium state, named columns; a ``#`` header block
  gives each column's unit and meaning;
* ``events.csv``   — the attach/detach log (state, load, kind, i, j, shift, d, d0);
* ``summary.json`` — outcome, initial moduli, counts, residual strains, energies, timing;
* ``config.toml``  — the configuration used (``ncdtruss run DIR/config.toml`` repeats it);
* ``positions.csv`` — the initial particle positions (so the run is reproducible from
  the folder alone, whatever generated the specimen).

Every file is written to a temporary name and renamed, so an interrupted run never
leaves a half-written file.
"""
from __future__ import annotations

import io as _io
import json
import os
import tempfile

import numpy as np

from ..records import COLUMNS, EVENT_COLUMNS, Result


_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write(path: str, text: str) -> None:
    """Write ``text`` to a temporary file next to ``path``, then rename it over ``path``."""
    atomic_write_bytes(path, text.encode())


def atomic_write_bytes(path: str, data: bytes) -> None:
    """Write ``data`` to a temporary file next to ``path``, fsync it, rename it over
    ``path``; temporaries of ``path`` left by a process killed inside a write are removed."""
    atomic_write_chunks(path, [data])


def atomic_write_chunks(path: str, chunks, tidy: bool = True) -> None:
    """:func:`atomic_write_bytes` of the concatenation of ``chunks`` (bytes-like), written
    one after the other (no joined copy of a large file in memory). ``tidy=False`` leaves
    the directory's stale temporaries alone (no listing of it: a caller that writes many
    files into one directory removes them once, with :func:`remove_stale_temporaries`)."""
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    prefix = "." + os.path.basename(path) + "."
    fd, tmp = tempfile.mkstemp(dir=d, prefix=prefix, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.writelines(chunks)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the file the usual mode
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    if tidy:
        remove_stale_temporaries(d, prefix)


def remove_stale_temporaries(directory: str, prefix: str = ".") -> list:
    """Remove the temporaries of atomic writes (``.NAME.XXXX.tmp``) in ``directory`` whose
    name starts with ``prefix``: what a process killed inside a write leaves. Returns them."""
    gone = []
    try:
        names = os.listdir(directory)
    except FileNotFoundError:
        return gone
    for name in names:
        if name.startswith(prefix) and name.endswith(".tmp") and name.count(".") >= 3:
            try:
                os.unlink(os.path.join(directory, name))
                gone.append(name)
            except FileNotFoundError:
                pass
    return gone


def records_csv(records: dict) -> str:
    buf = _io.StringIO()
    buf.write("# ncdtruss records: one row per equilibrium state\n")
    for name, unit, desc in COLUMNS:
        buf.write(f"# {name} [{unit}]: {desc}\n")
    names = [c[0] for c in COLUMNS]
    buf.write(",".join(names) + "\n")
    n = len(records[names[0]]) if names[0] in records else 0
    cols = [records[c] for c in names]
    for k in range(n):
        buf.write(",".join(_fmt(c[k]) for c in cols) + "\n")
    return buf.getvalue()


def events_csv(events: dict) -> str:
    buf = _io.StringIO()
    buf.write("# ncdtruss event log: kind = detach | attach; bond (i, j, shift) joins i to j + shift*L;\n")
    buf.write("# d = length at the event, d0 = rest length (the new one for an attachment)\n")
    buf.write(",".join(EVENT_COLUMNS) + "\n")
    n = len(events["state"])
    for k in range(n):
        buf.write(",".join(_fmt(events[c][k]) for c in EVENT_COLUMNS) + "\n")
    return buf.getvalue()


def table_csv(columns: dict, comments=()) -> str:
    """Named columns of equal length → CSV text with a ``#`` comment block."""
    buf = _io.StringIO()
    for c in comments:
        buf.write(f"# {c}\n")
    names = list(columns)
    buf.write(",".join(names) + "\n")
    cols = [list(columns[c]) for c in names]
    n = len(cols[0]) if cols else 0
    for k in range(n):
        buf.write(",".join(_fmt(c[k]) for c in cols) + "\n")
    return buf.getvalue()


def _fmt(v):
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, (np.integer,)):
        return str(int(v))
    if v is None:
        return "nan"
    return str(v)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if np.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def positions_csv(positions) -> str:
    buf = _io.StringIO()
    np.savetxt(buf, positions, delimiter=",", header="x,y", comments="", fmt="%.17g")
    return buf.getvalue()


def write_records(result: Result, outdir: str) -> None:
    """records.csv, events.csv and summary.json (each atomically; the summary last)."""
    os.makedirs(outdir, exist_ok=True)
    atomic_write(os.path.join(outdir, "records.csv"), records_csv(result.records))
    atomic_write(os.path.join(outdir, "events.csv"), events_csv(result.events))
    atomic_write(os.path.join(outdir, "summary.json"), json.dumps(_jsonable(result.summary), indent=2) + "\n")


def write_run(result: Result, outdir: str, cfg=None) -> None:
    """Every file of a finished run (see the module docstring)."""
    if result.specimen is not None:
        atomic_write(os.path.join(outdir, "positions.csv"), positions_csv(result.specimen.positions))
    if cfg is not None:
        atomic_write(os.path.join(outdir, "config.toml"), cfg.to_toml())
    write_records(result, outdir)


def read_records(path: str) -> dict:
    """records.csv (or a run directory) → dict of arrays."""
    if os.path.isdir(path):
        path = os.path.join(path, "records.csv")
    return read_table(path)


def read_table(path: str) -> dict:
    """A CSV written by this module (``#`` comment block, then a header) → dict of arrays;
    numeric columns as float (int where integral), others as str."""
    with open(path) as fh:
        lines = [ln.rstrip("\n") for ln in fh if not ln.startswith("#") and ln.strip()]
    names = lines[0].split(",")
    rows = [ln.split(",") for ln in lines[1:]]
    out = {}
    for k, name in enumerate(names):
        col = [r[k] for r in rows]
        try:
            arr = np.array([float(v) for v in col])
        except ValueError:
            out[name] = np.array(col, dtype=str)
            continue
        if len(arr) and np.all(arr == np.round(arr)) and all("." not in v and "e" not in v for v in col):
            arr = arr.astype(np.int64)
        out[name] = arr
    return out


def read_summary(path: str) -> dict:
    if os.path.isdir(path):
        path = os.path.join(path, "summary.json")
    with open(path) as fh:
        return json.load(fh)
