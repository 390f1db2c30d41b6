"""Command line: ``ncdtruss COMMAND ...``, one module per subcommand (``run``, ``ensemble``,
``paper``, ``render``, ``plot``); :func:`main` only splits off the PETSc options and
dispatches.

PETSc options are single-dash options (``-ncd_snes_monitor``, ``-ncd_ksp_type gmres``,
``-ncd_pc_factor_mat_solver_type mumps``); they are taken out of the command line and
handed to ``petsc4py.init`` before PETSc is imported. ncdtruss's own options are
double-dash (and ``-o``, ``-h``, ``-q``).

Exit status: see :mod:`ncdtruss.outcomes` (0 completed, 2 bad input, 3 runaway,
4 mechanism, 5 solver failure, 130 interrupted).
"""
from __future__ import annotations

import argparse
import importlib
import sys

from ..config import is_number
from ..errors import InputError
from ..outcomes import EXIT_BAD_INPUT

COMMANDS = ("run", "ensemble", "paper", "render", "plot", "export")
OWN_SHORT = {"-o", "-h", "-q"}


def split_petsc_args(argv):
    """Separate PETSc options (single dash, not ours) from ncdtruss's arguments.

    A PETSc option takes the next token as its value unless that token is another
    option or a ``.toml`` file.
    """
    own, petsc = [], []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if tok.startswith("-") and not tok.startswith("--") and len(tok) > 2 and tok not in OWN_SHORT \
                and not is_number(tok):
            petsc.append(tok)
            if i + 1 < len(argv):
                nxt = argv[i + 1]
                if (not nxt.startswith("-") or is_number(nxt)) and not nxt.endswith(".toml"):
                    petsc.append(nxt)
                    i += 1
        else:
            own.append(tok)
        i += 1
    return own, petsc


def build_parser():
    p = argparse.ArgumentParser(prog="ncdtruss", description="NCD plasticity of disordered bond networks on PETSc.",
                                epilog="The model, its defaults and outcomes: docs/model.md in the repository; "
                                       "`ncdtruss COMMAND --help` for each command.")
    p.add_argument("--version", action="store_true", help="print versions (ncdtruss, PETSc) and exit")
    sub = p.add_subparsers(dest="command")
    for name in COMMANDS:
        importlib.import_module(f".{name}", __package__).add_parser(sub)
    return p


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    own, petsc_args = split_petsc_args(argv)
    parser = build_parser()
    args = parser.parse_args(own)
    if args.version:
        from .. import __version__, check_environment

        env = check_environment()
        print(f"ncdtruss {__version__}, PETSc {env['petsc']}, COO assembly: {env['coo_assembly']}")
        return 0
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        return args.func(args, petsc_args)
    except InputError as e:
        print(f"ncdtruss: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
