"""Command line: ``ncdtruss run [CONFIG.toml] [--set section.key=value ...] [-o DIR] [PETSc options]``.

PETSc options are single-dash options (``-ncd_snes_monitor``, ``-ncd_ksp_type gmres``,
``-ncd_pc_factor_mat_solver_type mumps``); they are taken out of the command line and
handed to ``petsc4py.init`` before PETSc is imported. ncdtruss's own options are
double-dash (and ``-o``, ``-h``).

Exit status: 0 completed, 3 runaway, 4 mechanism, 5 solver failure, 2 bad input,
130 interrupted (records up to the last state are written).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from .errors import InputError

EXIT = {"completed": 0, "runaway": 3, "mechanism": 4, "solver_failure": 5, "interrupted": 130}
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
                and not _is_number(tok):
            petsc.append(tok)
            if i + 1 < len(argv):
                nxt = argv[i + 1]
                if (not nxt.startswith("-") or _is_number(nxt)) and not nxt.endswith(".toml"):
                    petsc.append(nxt)
                    i += 1
        else:
            own.append(tok)
        i += 1
    return own, petsc


def _is_number(s):
    try:
        float(s)
        return True
    except ValueError:
        return False


RUN_EPILOG = """\
configuration keys (TOML sections; defaults are the paper's, MODEL.md section 5):
  [specimen] nx=10 ny=10 ax=1.0 ay=1.0 disorder=0.5 connectivity=1.1 seed=0 positions=""
  [material] c0=1.0 detach_strain=0.005
  [load]     control="stress"|"strain" targets=[0.0,-0.015,0.0] increments=100
             stress_units="raw"|"normalized"
  [scheme]   name="relaxed"|"staggered" reattach="immediate"|"after_leaving" max_rounds=10000
  [solver]   max_halvings=6 runaway_strain=0.1 continuation_steps=20000
  [output]   dir="output/run"

PETSc options (prefix ncd_), e.g.:
  -ncd_snes_monitor -ncd_snes_converged_reason -ncd_snes_rtol 1e-12
  -ncd_ksp_type gmres -ncd_pc_type ilu -ncd_pc_factor_mat_solver_type mumps
  -ncd_snes_linesearch_type l2 -ncd_snes_type newtontr

exit status: 0 completed, 3 runaway, 4 mechanism, 5 solver failure, 2 bad input

examples:
  ncdtruss run                                   # the default specimen
  ncdtruss run --set specimen.disorder=0.3 --set load.increments=200 -o output/l03
  ncdtruss run my.toml -ncd_snes_monitor -ncd_pc_factor_mat_solver_type mumps
"""


def build_parser():
    p = argparse.ArgumentParser(prog="ncdtruss", description="NCD plasticity of disordered bond networks on PETSc.")
    p.add_argument("--version", action="store_true", help="print versions (ncdtruss, PETSc) and exit")
    sub = p.add_subparsers(dest="command")
    r = sub.add_parser("run", help="run one specimen through a load history",
                       description="Run one specimen through its load history and write its records "
                                   "(records.csv, events.csv, summary.json, config.toml, positions.csv).",
                       epilog=RUN_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("config", nargs="?", help="TOML configuration file (default: built-in defaults)")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one configuration key (repeatable), e.g. --set specimen.disorder=0.3")
    r.add_argument("-o", "--output", metavar="DIR", help="output directory (default: output.dir of the config)")
    r.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    own, petsc_args = split_petsc_args(argv)
    parser = build_parser()
    args = parser.parse_args(own)
    if args.version:
        from . import __version__, check_environment

        env = check_environment()
        print(f"ncdtruss {__version__}, PETSc {env['petsc']}, COO assembly: {env['coo_assembly']}")
        return 0
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return _cmd_run(args, petsc_args)
    except InputError as e:
        print(f"ncdtruss: error: {e}", file=sys.stderr)
        return 2


def _cmd_run(args, petsc_args):
    from . import config as config_mod
    from ._petsc import init_petsc

    cfg = config_mod.load(args.config, args.overrides)
    outdir = args.output or cfg.output.dir
    cfg.output.dir = outdir
    init_petsc(petsc_args)
    from .io import write_run
    from .runner import Runner

    runner = Runner(cfg)
    progress = None
    bar = None
    if not args.quiet and not args.no_progress and sys.stderr.isatty():
        from rich.progress import Progress

        bar = Progress(transient=True)
        bar.start()
        task = bar.add_task("increments", total=None)

        def progress(done, total):
            bar.update(task, completed=done, total=total)
    runner.progress = progress
    t0 = time.perf_counter()
    try:
        result = runner.run()
    finally:
        if bar is not None:
            bar.stop()
    write_run(result, outdir, cfg)
    if not args.quiet:
        print(format_summary(result.summary, outdir, time.perf_counter() - t0))
    return EXIT.get(result.outcome, 5)


def format_summary(s, outdir, wall):
    def g(key, fmt="{:.6g}"):
        v = s.get(key)
        return "n/a" if v is None else fmt.format(v)

    lines = [
        f"outcome            {s['outcome']}" + (f"  ({s['reason']})" if s.get("reason") else ""),
        f"scheme, control    {s['scheme']}, {s['control']}",
        f"particles, bonds   {s['particles']}, {s['initial_bonds']} initially, {s['final_bonds']} at the end",
        f"initial E22, nu    {g('E22')} c0/ax ({g('E22_norm')} V_f E), {g('nu')}",
        f"detachments        {s['detachments']}",
        f"attachments        {s['attachments']}",
        f"residual strains   eps11 = {g('residual_eps11')}, eps22 = {g('residual_eps22')}"
        f"  (plastic Poisson ratio {g('plastic_poisson', '{:.3g}')})",
        f"plastic energy     W - U = {g('plastic_energy')} c0 ax (E_det = {g('E_det')})",
        f"states, Newton its {s['states']}, {s['newton_iterations']}",
        f"wall time          {wall:.3g} s",
        f"records            {os.path.join(outdir, 'records.csv')}",
    ]
    if s.get("runaway_sigma22") is not None:
        lines.insert(1, f"runaway at sigma22 {s['runaway_sigma22']:.6g} c0/ax")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
