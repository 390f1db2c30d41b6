"""Completion fractions by disorder, before and after the solver ladder (docs/stability.md).

For λ = 0, 0.2, …, 1.0 and two loads (the defaults, σ_c = −0.015 c0/ax, and the paper's
normalized reading, σ_c = −0.015 V_f E), N specimens each are run with

* ``newtonls``  — Newton with line search alone (no halving, no continuation);
* ``newtontr``  — PETSc's trust-region Newton alone (the candidate first rung);
* ``+halving``  — newtonls and up to solver.max_halvings load-step halvings;
* ``ladder``    — the full ladder (halving, then the energy-descent path with the
  attach/detach rules applied along it): the default.

and the outcomes are counted. Then every specimen that ran away under the full ladder at
the defaults is run again under strain control to |ε22| = runaway_strain, to check that the
runaway is real: the strain-control flow stress must be at or below the stress at which
the stress-control run ran away. Finally the conditioning of the initial tangent against
the distance δ of a forced near-coincident pair.

    python benchmarks/stability.py [--specimens N] [--jobs 2] [-o output/stability]

Prints markdown tables and writes them to DIR/tables.md.
"""
import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
os.environ.setdefault("OMP_NUM_THREADS", "1")

LAMBDAS = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
VARIANTS = {
    "newtonls": (["solver.max_halvings=0", "solver.continuation_steps=0"], []),
    "newtontr": (["solver.max_halvings=0", "solver.continuation_steps=0"], ["-ncd_snes_type", "newtontr"]),
    "+halving": (["solver.continuation_steps=0"], []),
    "ladder": ([], []),
}
LOADS = {"raw": [], "normalized": ["load.stress_units=normalized"]}
OUTCOMES = ["completed", "runaway", "mechanism", "solver_failure", "failed"]


def outcomes_table(root, n, jobs, out):
    from ncdtruss import config
    from ncdtruss.studies.ensemble import run_ensemble

    lines = []
    for load, lo in LOADS.items():
        lines.append(f"\n### Load: sigma_c = -0.015 ({'c0/ax' if load == 'raw' else 'V_f E'}), {n} specimens per lambda\n")
        lines.append("| lambda | " + " | ".join(VARIANTS) + " |")
        lines.append("|---|" + "---|" * len(VARIANTS))
        cells = {}
        for name, (over, petsc) in VARIANTS.items():
            cfg = config.load(None, over + lo)
            t0 = time.perf_counter()
            t = run_ensemble(cfg, LAMBDAS, n, os.path.join(root, f"{load}_{name}"), jobs=jobs, petsc_args=petsc,
                             progress=False, log=None)
            print(f"  {load:10s} {name:9s} {time.perf_counter() - t0:6.1f} s", file=sys.stderr)
            s = t["summary"]
            for k, lam in enumerate(s["lambda"]):
                c = {o: s[f"n_{o}"][k] for o in OUTCOMES}
                cells[(lam, name)] = c
        for lam in LAMBDAS:
            row = []
            for name in VARIANTS:
                c = cells[(lam, name)]
                fail = c["solver_failure"] + c["failed"]
                row.append(f"{c['completed']} / {c['runaway']} / {c['mechanism']} / {fail}")
            lines.append(f"| {lam:.1f} | " + " | ".join(row) + " |")
    lines.append("\nEach cell: completed / runaway / mechanism / solver failure.")
    out.extend(lines)


def runaway_check(root, n, out):
    """Strain control on every specimen that ran away under the full ladder at the defaults."""
    from ncdtruss import config, run
    from ncdtruss.studies.ensemble import specimen_config
    from ncdtruss.studies.store import read_specimen

    base = config.load(os.path.join(root, "raw_ladder", "ensemble.toml"))
    lim = base.solver.runaway_strain
    out.append(f"\n### Runaway against strain control (defaults; strain control to |eps22| = {lim})\n")
    out.append("| lambda | runaways | sigma_run / strain-control peak (median, range) | "
               "flow stress / sigma_run (median, max) | flow <= sigma_run |")
    out.append("|---|---|---|---|---|")
    for lam in LAMBDAS:
        ratios, flows = [], []
        for k in range(n):
            got = read_specimen(os.path.join(root, "raw_ladder"), lam, k)
            if got is None or got[0]["outcome"] != "runaway":
                continue
            s = got[0]
            cfg = specimen_config(base, lam, k)
            cfg.load.control, cfg.load.targets, cfg.load.increments = "strain", [0.0, -lim], 400
            r = run(cfg)
            e, sg = np.abs(r["eps22"]), np.abs(r["sigma22"])
            srun = abs(s["runaway_sigma22"])
            ratios.append(srun / sg.max())
            flow = float(np.median(sg[e >= 0.5 * lim])) if (e >= 0.5 * lim).any() else float("nan")
            flows.append(flow / srun)
        if not ratios:
            out.append(f"| {lam:.1f} | 0 | - | - | - |")
            continue
        ratios, flows = np.array(ratios), np.array(flows)
        out.append(f"| {lam:.1f} | {len(ratios)} | {np.median(ratios):.2f} ({ratios.min():.2f}-{ratios.max():.2f}) | "
                   f"{np.nanmedian(flows):.2f}, {np.nanmax(flows):.2f} | {int(np.sum(flows <= 1.0))} of {len(flows)} |")
    out.append("\nflow stress = median |sigma22| over |eps22| in [runaway_strain/2, runaway_strain] under strain control.")


def conditioning(out):
    from ncdtruss import generate, initial_bonds, interaction_radius
    from ncdtruss.solver import Equilibrium
    from ncdtruss.specimen import Specimen

    out.append("\n### Conditioning against a forced near-coincident pair (10 x 10, lambda = 0.5)\n")
    out.append("| delta (ax) | stiffness contrast d0_max/d0_min | cond(K) at t = 0 |")
    out.append("|---|---|---|")
    base = generate(10, 10, 0.5, 0)
    for delta in (None, 1e-1, 1e-2, 1e-3, 1e-4, 1e-6, 1e-8):
        x = base.positions.copy()
        if delta is not None:
            x[11] = [2.0 - delta / 2, 1.5]
            x[12] = [2.0 + delta / 2, 1.5]
        sp = Specimen(x, base.cell, 10, 10, 1.0, 1.0)
        b = initial_bonds(x, sp.period0, interaction_radius(1.1, 1, 1))
        eq = Equilibrium(sp, b, x, sp.period0, "stress")
        K = eq.pattern.to_scipy(eq.jacobian_values(eq.pack(x, sp.period0), 0.0)).toarray()
        eq.destroy()
        label = "none (as drawn)" if delta is None else f"{delta:.0e}"
        out.append(f"| {label} | {b.d0.max() / b.d0.min():.3g} | {np.linalg.cond(K):.3g} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--specimens", type=int, default=50)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("-o", "--output", default="output/stability")
    a = ap.parse_args()
    from ncdtruss import init_petsc

    init_petsc([])
    out = [f"## Measured by `python benchmarks/stability.py --specimens {a.specimens}`"]
    t0 = time.perf_counter()
    outcomes_table(a.output, a.specimens, a.jobs, out)
    runaway_check(a.output, a.specimens, out)
    conditioning(out)
    out.append(f"\n(wall time {time.perf_counter() - t0:.0f} s, {a.jobs} processes)")
    text = "\n".join(out) + "\n"
    print(text)
    os.makedirs(a.output, exist_ok=True)
    with open(os.path.join(a.output, "tables.md"), "w") as fh:
        fh.write(text)


if __name__ == "__main__":
    main()
