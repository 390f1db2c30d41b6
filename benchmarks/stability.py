#!/usr/bin/env python
"""Completion fractions by disorder, before and after the solver ladder (docs/stability.md).

``run_ensemble`` of N specimens per lambda = 0, 0.2, ..., 1.0 at two loads (sigma_c =
-0.015 c0/ax, and in V_f E) with newtonls alone, PETSc's newtontr alone, +halving and the
full ladder, outcomes counted; strain control on every specimen that ran away under the
ladder (its flow stress must be at or below the stress it ran away at); the condition
number of the initial tangent (``topology.build``) against a forced near-coincident pair.
Prints markdown tables, writes them to DIR/tables.md (--csv PATH: the outcome counts).

    python benchmarks/stability.py --specimens 50 --jobs 2      # ~13 min
    python benchmarks/stability.py --quick                      # 3 specimens per lambda
"""
import os

import numpy as np
from common import Load, Table, config, load_note, median, parser, perf, petsc, progress, write_csv

LAMBDAS = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
VARIANTS = {"newtonls": (["solver.max_halvings=0", "solver.continuation_steps=0"], []),
            "newtontr": (["solver.max_halvings=0", "solver.continuation_steps=0"], ["-ncd_snes_type", "newtontr"]),
            "+halving": (["solver.continuation_steps=0"], []), "ladder": ([], [])}
LOADS = {"c0/ax": [], "V_f E": ["load.stress_units=normalized"]}
PIN = ("scheme.name=relaxed", "solver.engine=snes")  # the ladder of the scalar path (newtonls = PETSc's)
OUTCOMES = ("completed", "runaway", "mechanism", "solver_failure")


def outcomes(root, n, jobs, tables, rows):
    from ncdtruss.studies.ensemble import run_ensemble

    for load, lo in LOADS.items():
        t = Table("outcomes", f"Load: sigma_c = -0.015 ({load}), {n} specimens per lambda; each cell: completed / "
                  "runaway / mechanism / solver failure", ["lambda"] + list(VARIANTS))
        cells = {}
        for name, (over, popts) in VARIANTS.items():
            t0 = perf()
            with Load():
                s = run_ensemble(config(10, *PIN, *over, *lo), LAMBDAS, n, os.path.join(root, f"{load[0]}_{name}"),
                                 jobs=jobs, petsc_args=popts, progress=False, log=None)["summary"]
            progress("stability", f"{load} {name}: {perf() - t0:.1f} s")
            for k, lam in enumerate(s["lambda"]):
                c = cells[(lam, name)] = [s[f"n_{o}"][k] for o in ("completed", "runaway", "mechanism")] + [
                    s["n_solver_failure"][k] + s["n_failed"][k]]
                rows.append(dict(zip(("load", "variant", "lambda", *OUTCOMES), (load, name, lam, *c))))
        for lam in LAMBDAS:
            t.add(f"{lam:.1f}", [" / ".join(map(str, cells[(lam, v)])) for v in VARIANTS])
        tables.append(t)


def runaway_check(root, n, tables):
    """Strain control on every specimen that ran away under the full ladder at the defaults."""
    from ncdtruss import run
    from ncdtruss.studies.ensemble import specimen_config
    from ncdtruss.studies.store import read_specimen

    base = config(10, *PIN)
    lim = base.solver.runaway_strain
    t = Table("runaway", f"Runaway against strain control (defaults; strain control to |eps22| = {lim})",
              ["lambda", "runaways", "sigma_run / strain-control peak (median, range)",
               "flow stress / sigma_run (median, max)", "flow <= sigma_run"],
              ["flow stress = median |sigma22| over |eps22| in [runaway_strain/2, runaway_strain], strain control."])
    for lam in LAMBDAS:
        peak, flow = [], []
        for k in range(n):
            got = read_specimen(os.path.join(root, "c_ladder"), lam, k)
            if got is None or got[0]["outcome"] != "runaway":
                continue
            cfg = specimen_config(base, lam, k)
            cfg.load.control, cfg.load.targets, cfg.load.increments = "strain", [0.0, -lim], 400
            r = run(cfg)
            e, sg, srun = np.abs(r["eps22"]), np.abs(r["sigma22"]), abs(got[0]["runaway_sigma22"])
            peak.append(srun / sg.max())
            flow.append(median(sg[e >= 0.5 * lim]) / srun)
        p, f = np.array(peak), np.array(flow)
        t.add(f"{lam:.1f}", [len(p)] + ([f"{np.median(p):.2f} ({p.min():.2f}-{p.max():.2f})",
                                         f"{np.nanmedian(f):.2f}, {np.nanmax(f):.2f}",
                                         f"{int(np.sum(f <= 1.0))} of {len(f)}"] if len(p) else ["-"] * 3))
    tables.append(t)


def conditioning(tables):
    from ncdtruss import Specimen, generate, initial_bonds, interaction_radius
    from ncdtruss.topology import build

    t = Table("conditioning", "Conditioning against a forced near-coincident pair (10 x 10, lambda = 0.5)",
              ["delta (ax)", "stiffness contrast d0_max/d0_min", "cond(K) at t = 0"])
    base = generate(10, 10, 0.5, 0)
    for delta in (None, 1e-1, 1e-2, 1e-3, 1e-4, 1e-6, 1e-8):
        x = base.positions.copy()
        if delta is not None:
            x[11], x[12] = [2.0 - delta / 2, 1.5], [2.0 + delta / 2, 1.5]
        sp = Specimen(x, base.cell, 10, 10, 1.0, 1.0)
        b = initial_bonds(x, sp.period0, interaction_radius(1.1, 1, 1))
        problem, solver = build(sp, b, x, sp.period0, "stress")
        K = problem.pattern.to_scipy(problem.jacobian_values(problem.pack(x, sp.period0), 0.0)).toarray()
        solver.destroy()
        t.add("none (as drawn)" if delta is None else f"{delta:.0e}", [b.d0.max() / b.d0.min(), np.linalg.cond(K)],
              [".3g", ".3g"])
    tables.append(t)


def main(argv=None):
    ap = parser(__doc__, "3 specimens per lambda (about 2 min)", "also write the outcome counts as CSV to PATH")
    ap.add_argument("--specimens", type=int, default=50, help="specimens per lambda (default 50; 3 with --quick)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("-o", "--output", default="output/stability", help="ensembles, tables.md (output/stability)")
    a = ap.parse_args(argv)
    n = 3 if a.quick else a.specimens
    petsc()
    t0, tables, rows = perf(), [], []
    outcomes(a.output, n, a.jobs, tables, rows)
    runaway_check(a.output, n, tables)
    conditioning(tables)
    text = "\n\n".join([f"## Measured by `python benchmarks/stability.py --specimens {n}` ({', '.join(PIN)})"]
                       + [t.markdown() for t in tables]
                       + [f"(wall time {perf() - t0:.0f} s, {a.jobs} processes; {load_note()})"]) + "\n"
    print(text)
    with open(os.path.join(a.output, "tables.md"), "w") as fh:
        fh.write(text)
    if a.csv:
        write_csv(a.csv, rows, [f"outcome counts, {n} specimens per lambda"])


if __name__ == "__main__":
    main()
