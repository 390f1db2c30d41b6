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
import importlib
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
  [specimen] nx=10 ny=10 ax=1.0 ay=1.0 disorder=0.5 connectivity=1.1 seed=0 index=-1
             positions="" min_distance=0.001
  [material] c0=1.0 detach_strain=0.005
  [load]     control="stress"|"strain" targets=[0.0,-0.015,0.0] increments=100
             stress_units="raw"|"normalized"
  [scheme]   name="relaxed"|"staggered"|"event" reattach="immediate"|"after_leaving"
             max_rounds=10000 max_step=0.05 load_tol=1e-9   (event: fractions of a branch)
  [solver]   max_halvings=6 runaway_strain=0.1 continuation_steps=20000
  [output]   dir="output/run" write=[] every=1 topology_changes=false fields=[]
             checkpoint_every=0 flush_seconds=30.0

PETSc options (prefix ncd_), e.g.:
  -ncd_snes_monitor -ncd_snes_converged_reason -ncd_snes_rtol 1e-12
  -ncd_ksp_type gmres -ncd_pc_type ilu -ncd_pc_factor_mat_solver_type mumps
  -ncd_snes_linesearch_type l2 -ncd_snes_type newtontr

exit status: 0 completed, 3 runaway, 4 mechanism, 5 solver failure, 2 bad input,
             130 interrupted (records up to the last state are kept)

examples:
  ncdtruss run                                   # the default specimen
  ncdtruss run --set specimen.disorder=0.3 --set load.increments=200 -o output/l03
  ncdtruss run my.toml -ncd_snes_monitor -ncd_pc_factor_mat_solver_type mumps
  ncdtruss run --set scheme.name=event            # step-independent events (docs/accuracy.md)
  ncdtruss run --checkpoint-every 50 -o out/long  # then: ncdtruss run --restart out/long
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
    r.add_argument("--write", metavar="FORMATS",
                   help="write the states as a time series for ParaView: xdmf, vtu or xdmf,vtu "
                        "(output.write); see docs/visualization.md")
    r.add_argument("--every", type=int, metavar="K", help="time series: every K-th state (output.every)")
    r.add_argument("--checkpoint-every", type=int, metavar="N",
                   help="write DIR/checkpoint.npz every N increments (output.checkpoint_every)")
    r.add_argument("--restart", metavar="DIR",
                   help="continue the run in DIR from its last checkpoint (its config.toml is used; "
                        "output goes to DIR unless -o is given)")
    r.add_argument("--topology-changes", action="store_true",
                   help="time series: also every state whose bond set changed (output.topology_changes)")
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
    e.set_defaults(func=_cmd_ensemble)
    for name in ("render", "plots", "paper"):  # subcommands defined next to their code
        mod = importlib.import_module(f".{name}", __package__)
        mod.add_parser(sub)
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
        if args.command != "run":
            return args.func(args, petsc_args)
        return _cmd_run(args, petsc_args)
    except InputError as e:
        print(f"ncdtruss: error: {e}", file=sys.stderr)
        return 2


def _cmd_run(args, petsc_args):
    from . import config as config_mod
    from ._petsc import init_petsc

    if args.restart:
        if args.config or args.overrides:
            raise InputError("--restart DIR continues DIR's own configuration: give no CONFIG or --set with it")
        args.config = os.path.join(args.restart, "config.toml")
        if not os.path.exists(args.config):
            raise InputError(f"--restart {args.restart}: no config.toml there (not a run directory)")
        args.output = args.output or args.restart

    overrides = list(args.overrides)
    if args.write is not None:
        overrides.append(f"output.write={args.write}")
    if args.every is not None:
        overrides.append(f"output.every={args.every}")
    if args.topology_changes:
        overrides.append("output.topology_changes=true")
    if args.checkpoint_every is not None:
        overrides.append(f"output.checkpoint_every={args.checkpoint_every}")
    cfg = config_mod.load(args.config, overrides)
    outdir = args.output or cfg.output.dir
    cfg.output.dir = outdir
    init_petsc(petsc_args)
    from .checkpoint import RunWriter, restore
    from .io import write_records
    from .runner import Runner
    from .series import observers_for

    # under mpiexec the specimen is distributed over the processes (ncdtruss.distributed);
    # rank 0 alone writes files and prints
    PETSc = init_petsc(None)
    world = PETSc.COMM_WORLD
    comm = world if world.getSize() > 1 else None
    root = world.getRank() == 0
    writer = RunWriter(outdir, cfg, cfg.output.checkpoint_every, cfg.output.flush_seconds)
    hooks = [writer] if root else []
    observers = observers_for(cfg, outdir) if root else []
    if args.restart:
        runner = restore(args.restart, observers=observers, hooks=hooks, comm=comm)
    else:
        runner = Runner(cfg, observers=observers, hooks=hooks, comm=comm)
    if root:
        writer.start(runner)
    progress = None
    bar = None
    if root and not args.quiet and not args.no_progress and sys.stderr.isatty():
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
    if root:
        write_records(result, outdir)  # config.toml and positions.csv: written at the start
        cp = os.path.join(outdir, "checkpoint.npz")
        if result.outcome != "interrupted" and os.path.exists(cp):
            os.unlink(cp)  # the run is over: its records are complete
        if not args.quiet:
            print(format_summary(result.summary, outdir, time.perf_counter() - t0))
    return EXIT.get(result.outcome, 5)


def _cmd_ensemble(args, petsc_args):
    from . import config as config_mod
    from ._petsc import init_petsc
    from .ensemble import parse_lambdas, run_ensemble

    cfg = config_mod.load(args.config, args.overrides)
    lambdas = parse_lambdas(args.lambdas)
    init_petsc(petsc_args)
    log = None if args.quiet else print
    try:
        tables = run_ensemble(cfg, lambdas, args.specimens, args.output, jobs=args.jobs, petsc_args=petsc_args,
                              progress=not (args.quiet or args.no_progress), log=log)
    except KeyboardInterrupt as e:
        print(f"ncdtruss: {e}" if str(e) else "ncdtruss: interrupted", file=sys.stderr)
        return 130
    except RuntimeError as e:  # a worker process died
        print(f"ncdtruss: {e}", file=sys.stderr)
        return 5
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
