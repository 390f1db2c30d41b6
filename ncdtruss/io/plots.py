"""``ncdtruss plot RUN_DIR``: the run's curves from ``records.csv`` as PNGs (matplotlib).

* ``stress_strain.png`` — the true stress σ22 against (a) the axial true strain
  ε22 = ln(H/H0) and (b) the lateral true strain ε11 = ln(L/L0); σ22 in c0/ax on the
  left axis, σ22 / (V_f E) on the right one;
* ``bonds.png`` — the number of bonds M, and the cumulative detachments and
  attachments, against the state index;
* ``energy.png`` — the energy budget against the state index: external work W, elastic
  energy U, dissipation D = W − U, and E_det, the energy the detached bonds held.

All three tell the branches of the load history apart (by colour on the stress–strain
curves, by a shaded background against the state index), mark the load reversals (the
last state of every branch but the last, see :func:`reversals`), carry the run's
parameters in the title (:func:`run_info`: λ, seed, scheme, control, from the run
directory's ``config.toml`` or ``summary.json``; a directory without them still plots)
and keep their legends outside the axes, where they cannot cover a curve.

Only ``records.csv`` is needed. matplotlib is imported inside the functions and used
through ``matplotlib.figure.Figure`` (the Agg canvas, no pyplot state, no display).
:func:`figures` builds the figures without writing them (the tests inspect them).
"""
from __future__ import annotations

import json
import os

import numpy as np

from ..errors import InputError

FIGURES = ("stress_strain.png", "bonds.png", "energy.png")
NEEDED = ("state", "sigma22", "sigma22_norm", "eps11", "eps22", "bonds", "detachments", "attachments",
          "W", "U", "D", "E_det")
LOADING_COLOR = "#1f77b4"       # the branches that move the load away from zero
UNLOADING_COLOR = "#e6550d"     # the branches that move it back
EXTRA_COLORS = ("#2ca02c", "#9467bd", "#8c564b", "#17becf")   # a third branch and on, if any
SHADE_ALPHA = 0.08
REVERSAL_STYLE = dict(marker="D", ms=7, mfc="white", mec="black", mew=1.6, ls="none", zorder=5)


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


# -- what is drawn ------------------------------------------------------------------------------

def run_info(run_dir) -> dict:
    """The run's parameters for the title, from ``config.toml`` (else ``summary.json``).

    Keys (each only when known): ``nx``, ``ny``, ``disorder``, ``seed``, ``index``,
    ``scheme``, ``control``, ``targets``, ``stress_units``. A missing or unreadable file
    gives fewer keys, never an error: the plots only need ``records.csv``."""
    info = {}
    try:
        import tomllib
    except ImportError:  # pragma: no cover - Python < 3.11
        try:
            import tomli as tomllib
        except ImportError:
            tomllib = None
    path = os.path.join(run_dir, "config.toml")
    if tomllib is not None and os.path.isfile(path):
        try:
            with open(path, "rb") as fh:
                cfg = tomllib.load(fh)
        except (OSError, ValueError):
            cfg = {}
        sp, ld, sc = (cfg.get(k, {}) if isinstance(cfg.get(k), dict) else {} for k in ("specimen", "load", "scheme"))
        for key, sec, name in (("nx", sp, "nx"), ("ny", sp, "ny"), ("disorder", sp, "disorder"),
                               ("seed", sp, "seed"), ("index", sp, "index"), ("scheme", sc, "name"),
                               ("control", ld, "control"), ("targets", ld, "targets"),
                               ("stress_units", ld, "stress_units")):
            if name in sec:
                info[key] = sec[name]
    path = os.path.join(run_dir, "summary.json")
    if os.path.isfile(path) and not {"scheme", "control"} <= set(info):
        try:
            with open(path) as fh:
                summary = json.load(fh)
        except (OSError, ValueError):
            summary = {}
        if isinstance(summary, dict):
            for key in ("scheme", "control"):
                if key not in info and isinstance(summary.get(key), str):
                    info[key] = summary[key]
    return info


def _num(v):
    return f"{v:g}".replace("-", "\u2212")


def title(info) -> str:
    """One line naming the run: specimen, λ, seed (and index), scheme, control and history."""
    parts = []
    if "nx" in info and "ny" in info:
        parts.append(f"{info['nx']} \u00d7 {info['ny']} particles")
    if "disorder" in info:
        parts.append(f"\u03bb = {_num(info['disorder'])}")
    if "seed" in info:
        seed = f"seed {info['seed']}"
        if isinstance(info.get("index"), int) and info["index"] >= 0:
            seed += f", index {info['index']}"
        parts.append(seed)
    if "scheme" in info:
        parts.append(f"{info['scheme']} scheme")
    if "control" in info:
        control = f"{info['control']} control"
        t = info.get("targets")
        if isinstance(t, list) and t:
            history = " \u2192 ".join(_num(v) for v in t)
            if info["control"] == "stress":
                unit = "V_f E" if info.get("stress_units") == "normalized" else "c0/ax"
                control += f" (\u03c322: {history} {unit})"
            else:
                control += f" (\u03b522: {history})"
        parts.append(control)
    return ",  ".join(parts)


def _branch_of_rows(rec):
    """The branch index of each record row (all 0 when the records have no ``branch``)."""
    return np.asarray(rec["branch"]) if "branch" in rec else np.zeros(len(rec["state"]), int)


def branches(rec) -> list:
    """The branches of the load history in the records: a list of dicts with ``branch``,
    ``color``, ``rows`` (a slice of the records; it starts at the previous branch's last row, so the
    curves join), ``direction`` ('loading' if it moves the load away from zero, else
    'unloading') and ``label`` (for the legend)."""
    b = _branch_of_rows(rec)
    load = np.asarray(rec["load"], float) if "load" in rec else np.asarray(rec["sigma22"], float)
    ends = reversals(rec)                             # last row of each branch but the last
    starts = np.concatenate([[0], ends + 1])
    stops = np.concatenate([ends + 1, [len(b)]])
    out = []
    for a, z in zip(starts, stops):
        first = max(a - 1, 0)
        start_load = load[a - 1] if a > 0 else 0.0
        moved_out = abs(load[z - 1]) > abs(start_load) or (a == 0 and abs(load[z - 1]) == abs(start_load))
        direction = "loading" if moved_out else "unloading"
        out.append(dict(branch=int(b[a]), rows=slice(first, z), direction=direction))
    for k, o in enumerate(out):
        o["label"] = f"{o['direction']} (branch {o['branch']})"
        if k < 2:       # the usual history 0 → peak → 0: blue loading, orange unloading
            o["color"] = LOADING_COLOR if o["direction"] == "loading" else UNLOADING_COLOR
        else:
            o["color"] = EXTRA_COLORS[(k - 2) % len(EXTRA_COLORS)]
    return out


def reversals(rec) -> np.ndarray:
    """Row indices of the load reversals: the last state of every branch but the last
    (for the default history 0 → peak → 0, the one state where branch 0 ends)."""
    return np.flatnonzero(np.diff(_branch_of_rows(rec)) != 0)


def vfe(rec) -> float:
    """V_f E, the ratio σ22 / σ22_norm of the records (nan when every σ22 is 0)."""
    s, n = np.asarray(rec["sigma22"], float), np.asarray(rec["sigma22_norm"], float)
    ok = (s != 0) & (n != 0)
    return float(np.median(s[ok] / n[ok])) if ok.any() else float("nan")


def _reversal_label(rec, rev):
    if len(rev) == 1:
        k = rev[0]
        return (f"load reversal: state {int(rec['state'][k])}, "
                f"\u03b522 = {_num(round(float(rec['eps22'][k]), 5))}")
    return "load reversals: states " + ", ".join(str(int(rec["state"][k])) for k in rev)


def _shade_branches(ax, rec, brs):
    """Shade the state range of every branch in its colour (against the state index) and
    draw the reversals as dotted lines."""
    st = np.asarray(rec["state"])
    for o in brs:
        r = o["rows"]
        ax.axvspan(st[r.start], st[r.stop - 1], color=o["color"], alpha=SHADE_ALPHA, lw=0, zorder=0)
    for k in reversals(rec):
        ax.axvline(st[k], color="black", ls=":", lw=1.1, zorder=1)


def _branch_handles(brs):
    from matplotlib.patches import Patch

    return [Patch(facecolor=o["color"], alpha=2 * SHADE_ALPHA, lw=0, label=o["label"]) for o in brs]


def _reversal_handle(rec, rev, line=False):
    from matplotlib.lines import Line2D

    if line:
        return Line2D([], [], color="black", ls=":", lw=1.1, label=_reversal_label(rec, rev))
    return Line2D([], [], label=_reversal_label(rec, rev), **REVERSAL_STYLE)


def figures(run_dir) -> dict:
    """The figures of ``run_dir`` (see the module docstring), name → ``Figure``, not saved."""
    rec = _records(run_dir)
    head = title(run_info(run_dir))
    brs = branches(rec)
    rev = reversals(rec)
    return {"stress_strain.png": _stress_strain_figure(rec, brs, rev, head),
            "bonds.png": _bonds_figure(rec, brs, rev, head),
            "energy.png": _energy_figure(rec, brs, rev, head)}


def _legend_and_title(fig, handles, head, ncol, fontsize=None, title_size=10):
    """The figure's legend below the axes (outside them) and the run's title ``head`` above."""
    fig.legend(handles=handles, loc="outside lower center", ncol=ncol, frameon=False, fontsize=fontsize)
    if head:
        fig.suptitle(head, fontsize=title_size)


def _stress_strain_figure(rec, brs, rev, head):
    """σ22 against ε22 (a) and ε11 (b), one colour per branch, the reversals marked, V_f E
    units on the right axis."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    fig = Figure(figsize=(11, 4.8), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    for ax, key, xlabel, tag in (
            (axes[0], "eps22", r"axial true strain $\varepsilon_{22} = \ln(H/H_0)$ [–]", "(a) axial"),
            (axes[1], "eps11", r"lateral true strain $\varepsilon_{11} = \ln(L/L_0)$ [–]", "(b) lateral")):
        ax.axhline(0, color="0.6", lw=0.6)
        ax.axvline(0, color="0.6", lw=0.6)
        for o in brs:
            r = o["rows"]
            ax.plot(rec[key][r], rec["sigma22"][r], "-", color=o["color"], lw=1.4, label=o["label"],
                    gid=f"branch{o['branch']}")
        if len(rev):
            ax.plot(rec[key][rev], rec["sigma22"][rev], gid="reversal", label=_reversal_label(rec, rev),
                    **REVERSAL_STYLE)
        ax.set_xlabel(xlabel)
        ax.xaxis.set_major_locator(MaxNLocator(nbins=6))
        ax.set_title(rf"{tag}: $\sigma_{{22}}$ against $\varepsilon_{{{key[-2:]}}}$", fontsize=11)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(r"true stress $\sigma_{22} = F/L$ [c0/ax]")
    axes[0].tick_params(labelleft=True)
    q = vfe(rec)
    if np.isfinite(q) and q > 0:
        sec = axes[1].secondary_yaxis("right", functions=(lambda s, q=q: s / q, lambda v, q=q: v * q))
        sec.set_ylabel(r"$\sigma_{22}\,/\,(V_f E)$ [–]")
    handles = axes[0].get_legend_handles_labels()[0]
    _legend_and_title(fig, handles, head, ncol=len(handles), title_size=11)
    return fig


def _against_state_handles(rec, brs, rev, axes):
    """The legend of a figure against the state index: the curves of ``axes``, the branches'
    shades and the reversals' dotted line."""
    handles = [h for ax in axes for h in ax.get_legend_handles_labels()[0]]
    return handles + _branch_handles(brs) + ([_reversal_handle(rec, rev, line=True)] if len(rev) else [])


def _bonds_figure(rec, brs, rev, head):
    """The number of bonds (top) and the cumulative detachments and attachments (bottom)
    against the state index."""
    from matplotlib.figure import Figure

    st = rec["state"]
    fig = Figure(figsize=(8, 6.4), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    top.plot(st, rec["bonds"], color="k", lw=1.3, label="bonds M")
    top.set_ylabel("number of bonds M [–]")
    bottom.plot(st, rec["detachments"], color="#c51b7d", lw=1.4, label="detachments (cumulative)")
    bottom.plot(st, rec["attachments"], color="#1a9641", lw=1.4, label="attachments (cumulative)")
    bottom.set_ylabel("cumulative events [–]")
    bottom.set_xlabel("state index")
    for ax in (top, bottom):
        _shade_branches(ax, rec, brs)
        ax.grid(alpha=0.3)
    handles = _against_state_handles(rec, brs, rev, (top, bottom))
    _legend_and_title(fig, handles, head, ncol=3 if len(handles) > 4 else len(handles), fontsize=9)
    return fig


def _energy_figure(rec, brs, rev, head):
    """The energy budget W, U, D = W − U and E_det against the state index."""
    from matplotlib.figure import Figure

    st = rec["state"]
    fig = Figure(figsize=(8, 5.2), layout="constrained")
    ax = fig.subplots()
    for key, col, label in (("W", "#1f77b4", "W, external work"), ("U", "#ff7f0e", "U, elastic energy"),
                            ("D", "#d62728", "D = W − U, dissipation"),
                            ("E_det", "#2ca02c", r"$E_{det}$, energy of the detached bonds")):
        ax.plot(st, rec[key], color=col, lw=1.4, label=label)
    ax.axhline(0, color="0.6", lw=0.6)
    _shade_branches(ax, rec, brs)
    ax.set_xlabel("state index")
    ax.set_ylabel("energy [c0 ax]")
    ax.grid(alpha=0.3)
    _legend_and_title(fig, _against_state_handles(rec, brs, rev, (ax,)), head, ncol=3, fontsize=9)
    return fig


def plot(run_dir, outdir=None, dpi=150) -> list:
    """Write the figures of ``run_dir`` (see the module docstring); returns their paths."""
    if dpi < 20:
        raise InputError(f"--dpi {dpi}: must be at least 20")
    figs = figures(run_dir)
    outdir = outdir or os.path.join(run_dir, "plots")
    os.makedirs(outdir, exist_ok=True)
    return [_save(figs[name], outdir, name, dpi) for name in FIGURES]


def _save(fig, outdir, name, dpi):
    path = os.path.join(outdir, name)
    tmp = os.path.join(outdir, "." + name + ".tmp.png")
    fig.savefig(tmp, dpi=dpi)
    os.replace(tmp, path)
    return path
