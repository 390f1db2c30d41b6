"""``ncdtruss paper``: the paper's Figs 5-8, the calibration scan and the results page."""
import argparse

from ..errors import InputError


def add_parser(sub):
    p = sub.add_parser("paper", help="regenerate the paper's Figs 5-8, the calibration scan and docs/results.md",
                       description="Run every ensemble behind the paper's results (resumable), write the figures "
                                   "(PNG) with the CSV behind each, and the results page checking the paper's "
                                   "claims. Full size: 200 specimens per lambda.",
                       epilog="examples:\n  ncdtruss paper --quick -o output/paper_quick\n"
                              "  ncdtruss paper --jobs 2 --docs        # what `make paper` runs",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output", default="output/paper", metavar="DIR", help="output directory (default output/paper)")
    p.add_argument("--quick", action="store_true", help="few specimens (CI, tests): the same pipeline")
    p.add_argument("--jobs", type=int, default=1, help="local worker processes for the ensembles")
    p.add_argument("--docs", action="store_true", help="also write docs/results.md and docs/img/paper/")
    p.set_defaults(func=main)
    return p


def main(args, petsc_args):
    from .._petsc import init_petsc
    from ..studies.paper import run_paper

    if args.jobs < 1:
        raise InputError(f"--jobs = {args.jobs}: expected an integer >= 1")
    PETSc = init_petsc(petsc_args)
    if PETSc.COMM_WORLD.getSize() > 1:
        raise InputError("ncdtruss paper runs its ensembles on local processes (--jobs K), not under mpiexec; "
                         "under mpiexec run `ncdtruss ensemble` (its specimens are shared among the ranks)")
    page, wall = run_paper(args.output, args.quick, args.jobs, petsc_args, args.docs)
    print(f"results page {page} ({wall:.0f} s)")
    return 0
