"""Readings of one run's records used by the paper's figures and claims: the loading
and unloading branches, the stages of Fig. 5, the unloading modulus."""
from __future__ import annotations

import math

import numpy as np


def loading_unloading(rec):
    """Indices of the loading branch (0) and unloading branch (1) states."""
    return np.flatnonzero(rec["branch"] == 0), np.flatnonzero(rec["branch"] == 1)


def stages(rec):
    """State indices of the stages of Fig. 5: A elastic start, B first detachment (yield),
    C the plastic stage where half the loading's detachments have happened (attachments
    have partly restored the stiffness between avalanches), D the peak (unloading
    starts), E the end of unloading."""
    det = rec["detachments"]
    load_i, unl_i = loading_unloading(rec)
    out = {"A": int(load_i[min(len(load_i) - 1, max(1, len(load_i) // 10))]) if len(load_i) else 0}
    b = np.flatnonzero(det > 0)
    if len(b) and len(load_i):
        out["B"] = int(b[0] - 1)
        half = 0.5 * det[load_i[-1]]
        c = np.flatnonzero((det >= half) & (rec["branch"] == 0))
        if len(c) and c[0] > b[0]:
            out["C"] = int(c[0])
    if len(load_i):
        out["D"] = int(load_i[-1])
    if len(unl_i):
        out["E"] = int(unl_i[-1])
    return out


def unloading_metrics(rec, e22):
    """Modulus of the first fifth of unloading (relative to the initial E22), detachments
    during the last quarter of unloading, peak strain, and the secant modulus at the peak."""
    load_i, unl_i = loading_unloading(rec)
    if len(unl_i) < 4 or len(load_i) < 2:
        return {}
    k = unl_i[: max(2, len(unl_i) // 5)]
    k = np.r_[load_i[-1], k]
    slope = np.polyfit(rec["eps22"][k], rec["sigma22"][k], 1)[0]
    q = unl_i[int(0.75 * len(unl_i)):]
    det_end = float(rec["detachments"][unl_i[-1]] - rec["detachments"][q[0] - 1])  # a mean can be fractional
    pk = load_i[-1]
    secant = rec["sigma22"][pk] / rec["eps22"][pk] if rec["eps22"][pk] != 0 else math.nan
    det_load = int(rec["detachments"][pk])
    att_load = int(rec["attachments"][pk])
    return {"unloading_modulus_ratio": slope / e22, "detachments_end_of_unloading": det_end,
            "secant_modulus_ratio_at_peak": secant / e22, "peak_eps22": float(rec["eps22"][pk]),
            "detachments_loading": det_load, "attachments_loading": att_load}


