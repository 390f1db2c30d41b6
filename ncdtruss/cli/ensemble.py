"""``ncdtruss ensemble``: independent specimens per disorder, and their aggregate tables."""
from __future__ import annotations

import argparse
import os
import sys

from ..outcomes import EXIT, INTERRUPTED, SOLVER_FAILURE


def add_parser(sub):
    e = sub.add_parser("ensemble", help="run an ensemble of specimens per disorder and aggregate it",
                       description="Run N independent specimens for each disorder lambda (specimen k draws from "
                                   "SeedSequence(seed).spawn()[k]) and write per-specimen results and the "
                                   "aggregate tables (DIR/aggregate/*.csv). Re-running the same command resumes: "
                                   "finished specimens are skipped. Under `mpiexec -n K` the specimens are "
                                   "shared among the ranks.",
                       epilog="examples:\n  ncdtruss ensemble --lambdas 0.2,0.4,0.6,0.8 --specimens 200 -o output/ens\n"
                              "  ncdtruss ensemble --specimens 50 --jobs 2 --set load.control=strain\n"
                              "  mpiexec -n 2 ncdtruss ensemble --specimens 50 -o output/ens_mpi",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    e.add_argument("config", nargs="?", help="TOML configuration of every specimen (default: built-in defaults)")
    e.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one configuration key (repeatable)")
    e.add_argument("--lambdas", default="0.2,0.4,0.6,0.8", help="comma-separated disorders (default 0.2,0.4,0.6,0.8)")
    e.add_argument("--specimens", type=int, default=200, help="specimens per lambda (default 200)")
    e.add_argument("--jobs", type=int, default=1, help="local worker processes (default 1; ignored under mpiexec)")
    e.add_argument("-o", "--output", metavar="DIR", default="output/ensemble", help="ensemble directory (default output/ensemble)")
    e.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    e.set_defaults(func=main)
    return e


def main(args, petsc_args):
    from .. import config as config_mod
    from .._petsc import check_options, init_petsc
    from ..studies.ensemble import parse_lambdas, run_ensemble

    cfg = config_mod.load(args.config, args.overrides)
    lambdas = parse_lambdas(args.lambdas)
    init_petsc(petsc_args)
    check_options()
    log = None if args.quiet else print
    try:
        tables = run_ensemble(cfg, lambdas, args.specimens, args.output, jobs=args.jobs, petsc_args=petsc_args,
                              progress=not (args.quiet or args.no_progress), log=log)
    except KeyboardInterrupt as e:
        print(f"ncdtruss: {e}" if str(e) else "ncdtruss: interrupted", file=sys.stderr)
        return EXIT[INTERRUPTED]
    except RuntimeError as e:  # a worker process died
        print(f"ncdtruss: {e}", file=sys.stderr)
        return EXIT[SOLVER_FAILURE]
    if tables is None:  # not rank 0
        return 0
    if not args.quiet:
        print(format_ensemble(tables, args.output))
    return 0


def format_ensemble(t, outdir):
    s = t["summary"]
    head = f"{'lambda':>6} {'n':>4} {'compl':>5} {'runaw':>5} {'mech':>4} {'fail':>4} " \
           f"{'<E22>':>8} {'<nu>':>6} {'<M>':>6} {'<eps22_res>':>11} {'<W_p>':>9} {'<det>':>6} {'<att>':>6}"
    lines = [head]
    for k, lam in enumerate(s["lambda"]):
        lines.append(f"{lam:6.3f} {s['n'][k]:4d} {s['n_completed'][k]:5d} {s['n_runaway'][k]:5d} "
                     f"{s['n_mechanism'][k]:4d} {s['n_solver_failure'][k] + s['n_failed'][k]:4d} "
                     f"{s['E22_mean'][k]:8.4f} {s['nu_mean'][k]:6.3f} {s['initial_bonds_mean'][k]:6.1f} "
                     f"{s['residual_eps22_mean'][k]:11.3e} {s['plastic_energy_mean'][k]:9.3e} "
                     f"{s['detachments_mean'][k]:6.1f} {s['attachments_mean'][k]:6.1f}")
    lines.append("(<E22>, <nu>, <M>: all specimens at t = 0; the other means: completed specimens only)")
    lines.append(f"wall time {t['wall_time_s']:.3g} s; tables in {os.path.join(outdir, 'aggregate')}")
    return "\n".join(lines)


