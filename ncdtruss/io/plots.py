"""``ncdtruss plot RUN_DIR``: the run's curves from ``records.csv`` as PNGs (matplotlib).

* ``stress_strain.png`` — σ22 against ε22 and ε11 (true strains), raw (c0/ax) and
  normalized by V_f E;
* ``bonds.png`` — the number of bonds M, and the cumulative detachments and
  attachments, against the state index;
* ``energy.png`` — the energy budget against the state index: external work W, elastic
  energy U, dissipation D = W − U, and E_det, the energy the detached bonds held.

Only ``records.csv`` is needed. matplotlib is imported inside the functions and used
through ``matplotlib.figure.Figure`` (the Agg canvas, no pyplot state, no display).
"""
from __future__ import annotations

import os

from ..errors import InputError

FIGURES = ("stress_strain.png", "bonds.png", "energy.png")
NEEDED = ("state", "sigma22", "sigma22_norm", "eps11", "eps22", "bonds", "detachments", "attachments",
          "W", "U", "D", "E_det")


def _records(run_dir):
    from .files import read_records

    path = os.path.join(run_dir, "records.csv")
    if not os.path.isfile(path):
        raise InputError(f"{run_dir}: no records.csv there (is it a directory written by `ncdtruss run -o DIR`?)")
    try:
        rec = read_records(path)
    except (ValueError, IndexError) as e:
        raise InputError(f"{path}: not a records file written by ncdtruss ({e})") from None
    missing = [c for c in NEEDED if c not in rec]
    if missing:
        raise InputError(f"{path}: missing column(s) {missing}")
    if len(rec["state"]) == 0:
        raise InputError(f"{path}: holds no state")
    return rec


def plot(run_dir, outdir=None, dpi=150) -> list:
    """Write the figures of ``run_dir`` (see the module docstring); returns their paths."""
    from matplotlib.figure import Figure

    if dpi < 20:
        raise InputError(f"--dpi {dpi}: must be at least 20")
    rec = _records(run_dir)
    outdir = outdir or os.path.join(run_dir, "plots")
    os.makedirs(outdir, exist_ok=True)
    st = rec["state"]
    paths = []

    fig = Figure(figsize=(11, 4.4), layout="constrained")
    for ax, key, unit in zip(fig.subplots(1, 2), ("sigma22", "sigma22_norm"), ("c0/ax", "$V_f E$")):
        ax.plot(rec["eps22"], rec[key], "-", color="C0", lw=1.4, label=r"against $\varepsilon_{22}$")
        ax.plot(rec["eps11"], rec[key], "-", color="C3", lw=1.4, label=r"against $\varepsilon_{11}$")
        ax.axhline(0, color="0.6", lw=0.6)
        ax.axvline(0, color="0.6", lw=0.6)
        ax.set_xlabel(r"true strain $\varepsilon_{22}$, $\varepsilon_{11}$")
        ax.set_ylabel(rf"$\sigma_{{22}}$ [{unit}]")
        ax.set_title("raw" if key == "sigma22" else "normalized by $V_f E$")
        ax.grid(alpha=0.3)
        ax.legend()
    paths.append(_save(fig, outdir, "stress_strain.png", dpi))

    fig = Figure(figsize=(8, 6), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    top.plot(st, rec["bonds"], color="k", lw=1.3)
    top.set_ylabel("bonds M")
    top.grid(alpha=0.3)
    bottom.plot(st, rec["detachments"], color="C3", lw=1.3, label="detachments")
    bottom.plot(st, rec["attachments"], color="C2", lw=1.3, label="attachments")
    bottom.set_ylabel("cumulative events")
    bottom.set_xlabel("state")
    bottom.grid(alpha=0.3)
    bottom.legend()
    paths.append(_save(fig, outdir, "bonds.png", dpi))

    fig = Figure(figsize=(8, 4.6), layout="constrained")
    ax = fig.subplots()
    for key, col, label in (("W", "C0", "W, external work"), ("U", "C1", "U, elastic energy"),
                            ("D", "C3", "D = W - U, dissipation"), ("E_det", "C2", "E_det, energy of detached bonds")):
        ax.plot(st, rec[key], color=col, lw=1.4, label=label)
    ax.set_xlabel("state")
    ax.set_ylabel("energy [c0 ax]")
    ax.grid(alpha=0.3)
    ax.legend()
    paths.append(_save(fig, outdir, "energy.png", dpi))
    return paths


def _save(fig, outdir, name, dpi):
    path = os.path.join(outdir, name)
    tmp = os.path.join(outdir, "." + name + ".tmp.png")
    fig.savefig(tmp, dpi=dpi)
    os.replace(tmp, path)
    return path

