"""Ensemble statistics (docs/model.md §15): means and spread along the shared load history,
per-specimen results, outcome counts and the paper's linear correlations.

Tables (``aggregate/`` of an ensemble directory, one CSV each):

* ``specimens.csv`` — one row per specimen: outcome, initial E22, ν, M, residual strains,
  plastic energy, cumulative events, the runaway stress;
* ``summary.csv`` — one row per λ: specimens per outcome, and mean / std / sem of every
  specimen quantity over the completed specimens (the initial moduli over all);
* ``history_lambda_X.csv`` — one row per load level of the shared history (the state
  after the last update round at each increment): the number of specimens that reached it
  and the mean / std / sem of the strains, stress, bond count, events and energies;
* ``regressions.csv`` — per λ, least-squares lines (slope, intercept, R²) of plastic energy
  against detachments and of residual strain against attachments, over the completed
  specimens and along the mean history.

Every mean over completed specimens, or over the specimens that reached a load level, is
biased when some ran away (the weakest specimens drop out): each table says how many
specimens each mean is over, next to the mean.
"""
from __future__ import annotations

import math
import os
import warnings

import numpy as np

from ..outcomes import COMPLETED, FINISHED
from .store import read_specimen

OUTCOME_ORDER = FINISHED
SPECIMEN_COLUMNS = ["lambda", "index", "outcome", "E22", "E22_norm", "nu", "initial_bonds", "final_bonds",
                    "detachments", "attachments", "residual_eps11", "residual_eps22", "plastic_energy",
                    "E_det", "plastic_poisson", "final_sigma22", "runaway_sigma22", "first_detachment_sigma22",
                    "horizontal_bond_fraction", "detached_horizontal_fraction", "attached_horizontal_fraction",
                    "min_rest_length", "states",
                    "newton_iterations"]  # no wall times: the tables are identical however they were computed
# quantities averaged over completed specimens in summary.csv
COMPLETED_STATS = ["detachments", "attachments", "residual_eps11", "residual_eps22", "plastic_energy",
                   "E_det", "plastic_poisson", "final_bonds", "first_detachment_sigma22",
                   "detached_horizontal_fraction", "attached_horizontal_fraction", "horizontal_bond_fraction"]
ALL_STATS = ["E22", "E22_norm", "nu", "initial_bonds"]
HISTORY_STATS = ["load", "sigma22", "sigma22_norm", "eps11", "eps22", "bonds", "rattlers", "detachments",
                 "attachments", "U", "W", "D", "E_det"]
BIAS_NOTE = ("means over completed specimens only (n_completed); specimens that ran away or failed are "
             "excluded, which biases the means toward the stronger specimens when any did")


def linfit(x, y):
    """Least-squares line y = a x + b; returns (a, b, R², n). NaN when undetermined."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    n = len(x)
    if n < 2 or np.ptp(x) == 0:
        return math.nan, math.nan, math.nan, n
    a, b = np.polyfit(x, y, 1)
    ss_res = float(np.sum((y - (a * x + b)) ** 2))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan  # constant y: R² undefined
    return float(a), float(b), r2, n


def _stats(v):
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    n = len(v)
    if n == 0:
        return math.nan, math.nan, math.nan
    sd = float(v.std(ddof=1)) if n > 1 else math.nan
    return float(v.mean()), sd, sd / math.sqrt(n) if n > 1 else math.nan


def level_rows(rec: dict):
    """Indices of the last state at each (branch, increment): the equilibrium after the
    last update round at each load level of the history."""
    key = rec["branch"].astype(np.int64) * 10**9 + rec["increment"].astype(np.int64)
    last = np.r_[key[1:] != key[:-1], True]
    return np.flatnonzero(last), key[last]


def history_table(specimens):
    """Mean / std / sem of HISTORY_STATS at every load level, over the specimens that
    reached it. ``specimens`` is a list of (summary, records)."""
    per = []
    for summ, rec in specimens:
        if rec is None or len(rec.get("state", [])) == 0:
            continue
        idx, keys = level_rows(rec)
        if summ is not None and summ.get("outcome") != COMPLETED and len(idx) > 1:
            # a run that stopped within its last increment (runaway, failure) did not reach
            # that level's load: leave the level out
            idx, keys = idx[:-1], keys[:-1]
        per.append((keys, {c: np.asarray(rec[c], float)[idx] for c in HISTORY_STATS}))
    if not per:
        return {}
    all_keys = np.unique(np.concatenate([k for k, _ in per]))
    nk = len(all_keys)
    out = {"branch": all_keys // 10**9, "increment": all_keys % 10**9}
    count = np.zeros(nk, np.int64)
    stacks = {c: np.full((len(per), nk), np.nan) for c in HISTORY_STATS}
    for s, (keys, vals) in enumerate(per):
        pos = np.searchsorted(all_keys, keys)
        count[pos] += 1
        for c in HISTORY_STATS:
            stacks[c][s, pos] = vals[c]
    out["n"] = count
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # levels reached by one specimen: std = NaN
        for c in HISTORY_STATS:
            m = np.nanmean(stacks[c], axis=0)
            sd = np.nanstd(stacks[c], axis=0, ddof=1) if len(per) > 1 else np.full(nk, np.nan)
            sd = np.where(count > 1, sd, np.nan)
            out[f"{c}_mean"] = m
            out[f"{c}_std"] = sd
            out[f"{c}_sem"] = sd / np.sqrt(np.maximum(count, 1))
    return out


def aggregate(root: str, lambdas, specimens: int):
    """Read every finished specimen and build the tables (dict of name → columns)."""
    rows = {c: [] for c in SPECIMEN_COLUMNS}
    summary = {"lambda": [], "n": []}
    for o in OUTCOME_ORDER:
        summary[f"n_{o}"] = []
    for c in ALL_STATS:
        for s in ("mean", "std", "sem"):
            summary[f"{c}_{s}"] = []
    for c in COMPLETED_STATS:
        for s in ("mean", "std", "sem"):
            summary[f"{c}_{s}"] = []
    summary["plastic_poisson_of_means"] = []
    reg = {"lambda": [], "fit": [], "over": [], "slope": [], "intercept": [], "r2": [], "n": []}
    histories = {}
    for lam in lambdas:
        got = [read_specimen(root, lam, k) for k in range(specimens)]
        got = [g for g in got if g is not None]
        for s, _ in got:
            for c in SPECIMEN_COLUMNS:
                v = s.get(c)
                rows[c].append(math.nan if v is None else v)
        outs = [s["outcome"] for s, _ in got]
        summary["lambda"].append(lam)
        summary["n"].append(len(got))
        for o in OUTCOME_ORDER:
            summary[f"n_{o}"].append(outs.count(o))
        for c in ALL_STATS:
            st = _stats([s.get(c, math.nan) if s.get(c) is not None else math.nan for s, _ in got])
            for name, v in zip(("mean", "std", "sem"), st):
                summary[f"{c}_{name}"].append(v)
        done = [(s, r) for s, r in got if s["outcome"] == COMPLETED]
        for c in COMPLETED_STATS:
            st = _stats([s.get(c) if s.get(c) is not None else math.nan for s, _ in done])
            for name, v in zip(("mean", "std", "sem"), st):
                summary[f"{c}_{name}"].append(v)
        e11 = summary["residual_eps11_mean"][-1]
        e22 = summary["residual_eps22_mean"][-1]
        summary["plastic_poisson_of_means"].append(-e11 / e22 if e22 not in (0.0,) and math.isfinite(e22) else math.nan)
        hist = history_table(got)
        histories[lam] = hist

        def add(fit, over, xs, ys):
            a, b, r2, n = linfit(xs, ys)
            for k, v in zip(("lambda", "fit", "over", "slope", "intercept", "r2", "n"), (lam, fit, over, a, b, r2, n)):
                reg[k].append(v)

        add("plastic_energy~detachments", "completed specimens",
            [s.get("detachments") for s, _ in done], [s.get("plastic_energy") for s, _ in done])
        add("residual_eps22~attachments", "completed specimens",
            [s.get("attachments") for s, _ in done], [s.get("residual_eps22") for s, _ in done])
        add("residual_eps11~attachments", "completed specimens",
            [s.get("attachments") for s, _ in done], [s.get("residual_eps11") for s, _ in done])
        if hist:
            full = hist["n"] == hist["n"].max()
            add("D~detachments", "mean history (levels all specimens reached)",
                hist["detachments_mean"][full], hist["D_mean"][full])
    return {"specimens": rows, "summary": summary, "regressions": reg, "histories": histories}


def write_aggregate(tables: dict, outdir: str) -> None:
    from ..io.files import atomic_write, table_csv

    os.makedirs(outdir, exist_ok=True)
    atomic_write(os.path.join(outdir, "specimens.csv"),
                 table_csv(tables["specimens"], ["one row per specimen (lambda, index); NaN where the "
                                                 "quantity does not exist for that outcome"]))
    atomic_write(os.path.join(outdir, "summary.csv"),
                 table_csv(tables["summary"], ["one row per lambda; n_<outcome> = specimens per outcome",
                                               "E22, E22_norm, nu, initial_bonds: over all specimens (t = 0)",
                                               "the other means: " + BIAS_NOTE]))
    atomic_write(os.path.join(outdir, "regressions.csv"),
                 table_csv(tables["regressions"], ["least-squares lines y = slope x + intercept; " + BIAS_NOTE]))
    for lam, hist in tables["histories"].items():
        if hist:
            atomic_write(os.path.join(outdir, f"history_lambda_{lam:.3f}.csv"),
                         table_csv(hist, ["one row per load level (branch, increment): the state after the "
                                          "last update round", "n = specimens that reached the level; the "
                                          "means are over them (specimens that ran away drop out: survivor "
                                          "bias)"]))
