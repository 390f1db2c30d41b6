"""The layout of an ensemble directory, and reading finished specimens from it::

    ensemble.toml                       the base configuration (checked on resume)
    runs/lambda_0.600/s000017/          one specimen: records.csv, summary.json
    aggregate/                          the tables of :mod:`ncdtruss.studies.aggregate`

A specimen is finished when its ``summary.json`` exists with a finished outcome (it is
written last, atomically).
"""
from __future__ import annotations

import json
import os

from ..outcomes import FINISHED


def lambda_dir(root: str, lam: float) -> str:
    return os.path.join(root, "runs", f"lambda_{lam:.3f}")


def specimen_dir(root: str, lam: float, k: int) -> str:
    return os.path.join(lambda_dir(root, lam), f"s{k:06d}")


def read_specimen(root: str, lam: float, k: int, records: bool = True):
    """(summary, records or None) of a finished specimen, or None if it is not finished
    (``records=False``: the summary alone, records None)."""
    d = specimen_dir(root, lam, k)
    path = os.path.join(d, "summary.json")
    if not os.path.exists(path):
        return None
    with open(path) as fh:
        summary = json.load(fh)
    if summary.get("outcome") not in FINISHED:
        return None
    rec = None
    if records and os.path.exists(os.path.join(d, "records.csv")):
        from ..io.files import read_records

        rec = read_records(d)
    return summary, rec


def lambda_values(root: str):
    """The λ values present in an ensemble directory."""
    d = os.path.join(root, "runs")
    if not os.path.isdir(d):
        return []
    return sorted(float(n.split("_", 1)[1]) for n in os.listdir(d) if n.startswith("lambda_"))
