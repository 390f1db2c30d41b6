"""Summary table of a fuzz run (``make stress``): specimens tried, outcomes, failure
reasons, ladder rungs used, by disorder and by control.

    python benchmarks/stress_summary.py output/stress/fuzz-*.jsonl
"""
import collections
import json
import re
import sys

import numpy as np


def main(paths):
    rows = []
    for p in paths:
        with open(p) as fh:
            rows += [json.loads(ln) for ln in fh if ln.strip()]
    if not rows:
        print("no fuzz records found in", " ".join(paths))
        return 1
    n = len(rows)
    out = collections.Counter(r["outcome"] for r in rows)
    print(f"specimens tried: {n}  (particles {min(r['particles'] for r in rows)}-"
          f"{max(r['particles'] for r in rows)}, wall per specimen median "
          f"{np.median([r['wall'] for r in rows]):.3g} s, max {max(r['wall'] for r in rows):.3g} s)")
    print()
    print(f"{'outcome':16s} {'count':>6s} {'share':>7s}")
    for o in ("completed", "runaway", "mechanism", "solver_failure"):
        print(f"{o:16s} {out.get(o, 0):6d} {out.get(o, 0) / n:7.1%}")
    print()
    print("reasons (numbers masked):")
    reasons = collections.Counter(re.sub(r"(?<![A-Za-z_\d])-?\d[\d.e+-]*", "#", r["reason"]) for r in rows if r["reason"])
    for why, k in reasons.most_common(12):
        print(f"  {k:6d}  {why}")
    print()
    halv = sum(r["rungs"]["halvings"] > 0 for r in rows)
    cont = sum(r["rungs"]["continuations"] > 0 for r in rows)
    steps = [r["rungs"]["descent_steps"] for r in rows if r["rungs"]["descent_steps"]]
    print("ladder rungs used (specimens):")
    plain = sum(r["rungs"]["halvings"] == 0 and r["rungs"]["continuations"] == 0 for r in rows)
    print(f"  Newton only            {plain:6d}")
    print(f"  load-step halving      {halv:6d}")
    print(f"  energy-descent path    {cont:6d}  (descent steps per specimen: median "
          f"{np.median(steps) if steps else 0:.0f}, max {max(steps) if steps else 0})")
    ended = collections.Counter((r["outcome"], r["rungs"]["continuations"] > 0) for r in rows)
    print(f"  of those on the descent path: {ended[('completed', True)]} completed, "
          f"{ended[('runaway', True)]} runaway, {ended[('solver_failure', True)]} solver failures")
    print()
    print(f"{'disorder':>10s} {'n':>5s} {'completed':>9s} {'runaway':>8s} {'mechanism':>9s} {'failure':>8s}")
    for lo in np.arange(0.0, 1.0, 0.2):
        sel = [r for r in rows if lo <= r["case"]["disorder"] < lo + 0.2 + (1e-9 if lo >= 0.8 else 0)]
        c = collections.Counter(r["outcome"] for r in sel)
        print(f"{lo:4.1f}-{lo + 0.2:3.1f}  {len(sel):5d} {c['completed']:9d} {c['runaway']:8d} "
              f"{c['mechanism']:9d} {c['solver_failure']:8d}")
    print()
    for ctl in ("stress", "strain"):
        sel = [r for r in rows if r["case"]["control"] == ctl]
        c = collections.Counter(r["outcome"] for r in sel)
        print(f"{ctl} control: {len(sel)} specimens, " + ", ".join(f"{k} {v}" for k, v in sorted(c.items())))
    return 0 if out.get("solver_failure", 0) == 0 else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
