#!/usr/bin/env python
"""Summary tables of a fuzz run (``make stress``): outcomes, failure reasons, ladder rungs,
by disorder and by control; exit 1 if any specimen ended as a solver failure.

    python benchmarks/stress_summary.py output/stress/fuzz-*.jsonl [--csv summary.csv]
"""
import collections
import json
import re
import sys

import numpy as np
from common import Table, parser, write_tables

OUTCOMES = ("completed", "runaway", "mechanism", "solver_failure")


def main(argv=None):
    ap = parser(__doc__, "only the outcome and rung tables (no reasons, no breakdowns)",
                "also write the outcome table as CSV to PATH")
    ap.add_argument("logs", nargs="+", help="JSON-lines files of tests/test_fuzz.py (NCD_FUZZ_LOG)")
    a = ap.parse_args(argv)
    rows = []
    for p in a.logs:
        with open(p) as fh:
            rows += [json.loads(ln) for ln in fh if ln.strip()]
    if not rows:
        print("no fuzz records found in", " ".join(a.logs))
        return 1
    n, walls = len(rows), [r["wall"] for r in rows]
    out = collections.Counter(r["outcome"] for r in rows)
    rungs = [r["rungs"] for r in rows]
    steps = [g["descent_steps"] for g in rungs if g["descent_steps"]]
    on_path = collections.Counter(r["outcome"] for r, g in zip(rows, rungs) if g["continuations"] > 0)
    t = Table("outcomes", f"specimens tried: {n} (particles {min(r['particles'] for r in rows)}-"
              f"{max(r['particles'] for r in rows)}; wall per specimen median {np.median(walls):.3g} s, max "
              f"{max(walls):.3g} s)", ["outcome", "count", "share"])
    for o in OUTCOMES:
        t.add(o, [out.get(o, 0), out.get(o, 0) / n], [str, ".1%"])
    g = Table("rungs", "ladder rungs used (specimens)", ["rung", "specimens", "note"])
    g.add("Newton only", [sum(x["halvings"] == 0 and x["continuations"] == 0 for x in rungs), ""])
    g.add("load-step halving", [sum(x["halvings"] > 0 for x in rungs), ""])
    g.add("energy-descent path", [sum(x["continuations"] > 0 for x in rungs),
                                  f"steps median {np.median(steps) if steps else 0:.0f}, max {max(steps, default=0)}; "
                                  f"ended {on_path['completed']} completed, {on_path['runaway']} runaway, "
                                  f"{on_path['solver_failure']} solver failures"])
    tables = [t, g]
    if not a.quick:
        why = Table("reasons", "reasons (numbers masked)", ["reason", "count"])
        masked = collections.Counter(re.sub(r"(?<![A-Za-z_\d])-?\d[\d.e+-]*", "#", r["reason"]) for r in rows
                                     if r["reason"])
        for text, k in masked.most_common(12):
            why.add(text, [k])
        d = Table("by", "by disorder and by control", ["disorder / control", "n", *OUTCOMES])
        for label, sel in [(f"{lo:.1f}-{lo + 0.2:.1f}", lambda c, lo=lo: lo <= c["disorder"] < lo + 0.2 + (lo >= 0.8))
                           for lo in np.arange(0.0, 1.0, 0.2)] + [(k, lambda c, k=k: c["control"] == k)
                                                                  for k in ("stress", "strain")]:
            c = collections.Counter(r["outcome"] for r in rows if sel(r["case"]))
            d.add(label, [sum(c.values())] + [c[o] for o in OUTCOMES])
        tables += [why, d]
    write_tables(tables, None)
    if a.csv:
        t.csv(a.csv)
    return 0 if out.get("solver_failure", 0) == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
