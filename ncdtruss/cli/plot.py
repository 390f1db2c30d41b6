"""``ncdtruss plot RUN_DIR``: the run's curves from ``records.csv`` as PNGs."""
import argparse

from ..errors import InputError

from ..io.plots import FIGURES


def add_parser(sub):
    p = sub.add_parser(
        "plot", help="plot a run's stress-strain curve, bond counts and energy budget (PNGs)",
        description="Plot the records of a run (records.csv) with matplotlib: " + ", ".join(FIGURES) + ".\n"
                    "Loading and unloading branches are told apart and the load reversal is marked; the\n"
                    "title names the specimen, lambda, seed, scheme and control, read from the run's\n"
                    "config.toml (else summary.json; without either the figures have no title).",
        epilog="example:\n  ncdtruss plot output/demo            # -> output/demo/plots/*.png",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory holding records.csv")
    p.add_argument("-o", "--output", metavar="OUTDIR", help="where to write the PNGs (default RUN_DIR/plots)")
    p.add_argument("--dpi", type=int, default=150, help="resolution of the PNGs (default 150)")
    p.set_defaults(func=main)
    return p


def main(args, petsc_args=()):
    from ..io.plots import plot

    if petsc_args:
        raise InputError(f"plot takes no PETSc options (got {' '.join(petsc_args)})")
    for p in plot(args.run_dir, args.output, args.dpi):
        print(p)
    return 0
