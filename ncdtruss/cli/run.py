"""``ncdtruss run``: one specimen through its load history."""
from __future__ import annotations

import argparse
import os
import sys
import time

from ..errors import InputError
from ..outcomes import exit_help, exit_status

def epilog() -> str:
    from ..config import describe_keys

    return f"""\
configuration keys (TOML sections, or --set section.key=value; every key with its default;
the model and what each key means: docs/model.md):
{describe_keys()}

PETSc options (prefix ncd_; the descent path's linear solver ncd_descent_, the t = 0
moduli's ncd_moduli_), e.g.:
  -ncd_snes_monitor -ncd_snes_converged_reason -ncd_snes_rtol 1e-12
  -ncd_ksp_type gmres -ncd_pc_type ilu -ncd_pc_factor_mat_solver_type mumps
  -ncd_snes_linesearch_type l2 -ncd_snes_type newtontr
  options no solver read are named in a warning at the end (a misspelling?)

{exit_help()}

examples:
  ncdtruss run                                   # the default specimen
  ncdtruss run --set specimen.disorder=0.3 --set load.increments=200 -o output/l03
  ncdtruss run my.toml -ncd_snes_monitor -ncd_pc_factor_mat_solver_type mumps
  ncdtruss run --set specimen.network=my_network.msh   # a network of one's own (any meshio format)
  ncdtruss run --checkpoint-every 50 -o out/long  # then: ncdtruss run --restart out/long
  mpiexec -n 2 python -m ncdtruss run --set specimen.nx=300 --set specimen.ny=300
      # on strips: each process holds its rows, writes its pieces of a series (--write)
      # and its own checkpoint; restart with the same -n
"""


def add_parser(sub):
    r = sub.add_parser("run", help="run one specimen through a load history",
                       description="Run one specimen through its load history and write its records "
                                   "(records.csv, events.csv, summary.json, config.toml, positions.csv).",
                       epilog=epilog(), formatter_class=argparse.RawDescriptionHelpFormatter)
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
    r.add_argument("--overwrite", action="store_true",
                   help="replace the run an output directory already holds (default: refuse)")
    r.set_defaults(func=main)
    return r


def _config(args):
    """The run's configuration from CONFIG, --set and the shortcut options."""
    from .. import config as config_mod

    if args.restart:
        if args.config or args.overrides:
            raise InputError("--restart DIR continues DIR's own configuration: give no CONFIG or --set with it")
        args.config = os.path.join(args.restart, "config.toml")
        if not os.path.exists(args.config):
            raise InputError(f"--restart {args.restart}: no config.toml there (not a run directory)")
        args.output = args.output or args.restart
    overrides = list(args.overrides)
    for opt, key in (("write", "output.write"), ("every", "output.every"),
                     ("checkpoint_every", "output.checkpoint_every")):
        if getattr(args, opt) is not None:
            overrides.append(f"{key}={getattr(args, opt)}")
    if args.topology_changes:
        overrides.append("output.topology_changes=true")
    cfg = config_mod.load(args.config, overrides)
    cfg.output.dir = args.output or cfg.output.dir
    return cfg


class ProgressBar:
    """Run observer: a rich progress bar of the increments (on a terminal only)."""

    def __init__(self):
        from rich.progress import Progress

        self.bar = Progress(transient=True)
        self.task = self.bar.add_task("increments", total=None)

    def start(self, run):
        self.bar.start()

    def on_increment(self, run, done, total):
        self.bar.update(self.task, completed=done, total=total)

    def close(self, run):
        self.bar.stop()


def make_observers(cfg, args) -> list:
    """What watches a run of the command line: the run writer (records, checkpoints), the
    time series if asked for, and a progress bar on a terminal."""
    from ..io.checkpoint import RunWriter
    from ..io.series import observers_for

    out = cfg.output
    observers = [RunWriter(out.dir, cfg, out.checkpoint_every, out.flush_seconds)] + observers_for(cfg, out.dir)
    if not args.quiet and not args.no_progress and sys.stderr.isatty():
        observers.append(ProgressBar())
    return observers


def check_output_dir(outdir, args):
    """Refuse to write over the run that ``outdir`` holds, unless asked (--overwrite) or
    continuing it (--restart)."""
    if args.restart or args.overwrite or not os.path.isdir(outdir):
        return
    held = [f for f in ("records.csv", "summary.json", "checkpoint.npz") if os.path.exists(os.path.join(outdir, f))]
    if held:
        raise InputError(f"-o {outdir}: the directory holds a run ({', '.join(held)}); give another -o DIR, "
                         f"--overwrite to replace it, or --restart {outdir} to continue it from its checkpoint")


def main(args, petsc_args):
    from .._petsc import check_options, init_petsc, warn_unused_options

    cfg = _config(args)
    outdir = cfg.output.dir
    PETSc = init_petsc(petsc_args)
    from ..io.checkpoint import CHECKPOINT, RunWriter, remove_pieces, restore
    from ..io.files import write_records
    from ..outcomes import INTERRUPTED
    from ..execute import execute, make_run

    # under mpiexec the specimen is distributed over the processes (on strips,
    # ncdtruss.strip_run; else replicated, ncdtruss.distributed); rank 0 alone writes the
    # records and prints, but for the time series' pieces, which every rank writes (its own
    # particles: ncdtruss.io.series), and on strips each rank's checkpoint piece
    from ..io.series import observers_for

    world = PETSc.COMM_WORLD
    comm = world if world.getSize() > 1 else None
    root = world.getRank() == 0
    check_output_dir(outdir, args)
    check_options()
    # (the other ranks' run writers act only for a run on strips: its checkpoint and
    # periodic writes are collective)
    observers = make_observers(cfg, args) if root else \
        [RunWriter(outdir, cfg, cfg.output.checkpoint_every, cfg.output.flush_seconds, root=False)] + \
        observers_for(cfg, outdir)
    s = cfg.specimen
    generated = not (args.restart or s.positions or s.network)
    if generated:   # before the specimen is made (10^7 particles take minutes and GB to make)
        _say_memory(cfg, s.nx * s.ny, world, root)
    run = restore(args.restart, observers, comm=comm) if args.restart else make_run(cfg, observers, comm, outdir=outdir)
    if not generated:
        _say_memory(cfg, run.particle_count, world, root)
    if root and not args.quiet:
        _say_series_size(cfg, run)
        _say_events(cfg, run)
    t0 = time.perf_counter()
    try:
        result = execute(run, restart=bool(args.restart))
    except Exception:
        if root:  # a bug: keep what was computed, then show the traceback
            write_records(run.result(time.perf_counter() - t0), outdir)
            print(f"ncdtruss: internal error; the records up to state {len(run.state.records) - 1} are in "
                  f"{outdir}", file=sys.stderr)
        raise
    if root:
        write_records(result, outdir)  # config.toml and positions.csv: written at the start
        cp = os.path.join(outdir, CHECKPOINT)
        if result.outcome != INTERRUPTED and os.path.exists(cp):
            os.unlink(cp)  # the run is over: its records are complete
            remove_pieces(outdir)
        if not args.quiet:
            print(format_summary(result.summary, outdir, time.perf_counter() - t0))
        if petsc_args:
            warn_unused_options()
    return exit_status(result.outcome)


def _events(cfg, run) -> int:
    """About how many attach/detach events the run takes (budget.estimate_events)."""
    import math

    from ..budget import estimate_events

    # the initial modulus of the infinite lambda = 0 lattice (sqrt 2 c0/ax): an order of magnitude
    return estimate_events(cfg, run.bond_count, math.sqrt(2.0) * cfg.material.c0 / cfg.specimen.ax)


def _say_memory(cfg, particles, world, root):
    """Before a run that would not fit: what it needs (:func:`~ncdtruss.budget.memory_check`)
    against what each node has available, as a warning (collective: every process calls it).
    A GAMG run under MPI that would not fit takes PETSc's memory-lean Galerkin products
    (:data:`~ncdtruss.budget.LEAN_PTAP`; slower GAMG set-ups) unless the command line chose
    the products' algorithm, and says so."""
    from .. import budget
    from .._petsc import OWN_OPTIONS, get_petsc
    from ..newton import linear_kind

    size = world.getSize()
    kind = linear_kind(cfg.solver.linear, 2 * int(particles), int(cfg.solver.direct_max_dofs), size)
    said = budget.memory_check(kind, particles, world.tompi4py())
    opts = get_petsc().Options()
    name, value = budget.LEAN_PTAP
    if said and budget.lean_products_possible(kind, size) and not opts.hasName(name):
        opts[name] = value                          # (every process: memory_check's answer is collective)
        OWN_OPTIONS.add(name)
        lean = budget.memory_check(kind, particles, world.tompi4py(), lean=True)
        if root:
            need = budget.estimate_peak_memory(kind, particles, size, lean=True)
            print(f"ncdtruss: {said} with PETSc's default Galerkin products in GAMG; taking the memory-lean ones "
                  f"(-{name} {value}: about {need / 1e9:.1f} GB, each GAMG set-up slower; -{name} nonscalable "
                  "keeps the default)", file=sys.stderr)
        said = lean
    if root and said:
        other = "" if kind == "gamg" else ", or --set solver.linear=gamg (less memory than a direct solver)"
        print(f"ncdtruss: {said}; expect it to be killed for memory (the records are written as it goes, "
              f"output.flush_seconds); use more nodes (mpiexec -n K) or a smaller specimen{other} "
              "(docs/scaling.md, memory)", file=sys.stderr)


def _say_events(cfg, run):
    """Before a run with very many events (dense slips): about how many, and the budget."""
    from ..budget import MANY_EVENTS

    est = _events(cfg, run)
    if est > MANY_EVENTS:
        sc = cfg.scheme
        limit = f"scheme.max_events = {sc.max_events}" if sc.max_events else "no scheme.max_events limit"
        print(f"ncdtruss: this history takes about {est:,} attach/detach events (an estimate from S, the strain "
              f"path and {run.bond_count} bonds; within a factor of about 3), each resolved by the "
              f"{sc.name} scheme; {limit}, scheme.max_seconds = {sc.max_seconds or 'none'}: past them the run "
              "ends with the outcome 'budget', its records kept (docs/accuracy.md: when to switch)", file=sys.stderr)


def _say_series_size(cfg, run):
    """Before a large time series starts: its estimated size and how to thin it."""
    from ..io.series import estimate_size

    est = estimate_size(cfg, run.particle_count, run.bond_count, _events(cfg, run))
    if est is not None and est[2] > 100e6:
        states, per_state, total = est
        print(f"ncdtruss: the time series will be about {states} states x {per_state / 1e3:.0f} kB = "
              f"{total / 1e9:.2f} GB in {cfg.output.dir}; thin it with --every K (output.every), fewer "
              f"output.fields, or one format (--write vtu)", file=sys.stderr)


def format_summary(s, outdir, wall):
    """The summary printed at the end of ``ncdtruss run``: residual strains and plastic
    energy only for a specimen unloaded to zero stress; else the final strains at the
    final stress."""
    def g(key, fmt="{:.6g}"):
        v = s.get(key)
        return "n/a" if v is None else fmt.format(v)

    if s.get("residual_eps22") is not None:
        strains = (f"residual strains   eps11 = {g('residual_eps11')}, eps22 = {g('residual_eps22')}"
                   + (f"  (plastic Poisson ratio {g('plastic_poisson', '{:.3g}')})"
                      if s.get("plastic_poisson") is not None else ""))
        energy = f"plastic energy     W - U = {g('plastic_energy')} c0 ax (E_det = {g('E_det')})"
    else:
        strains = (f"final strains      eps11 = {g('final_eps11')}, eps22 = {g('final_eps22')} at sigma22 = "
                   f"{g('final_sigma22')} c0/ax (not unloaded to zero stress: no residual strain)")
        energy = f"dissipation        W - U = {g('dissipation')} c0 ax (E_det = {g('E_det')})"
    lines = [
        f"outcome            {s['outcome']}" + (f"  ({s['reason']})" if s.get("reason") else ""),
        f"scheme, control    {s['scheme']}, {s['control']}",
        f"particles, bonds   {s['particles']}, {s['initial_bonds']} initially, {s['final_bonds']} at the end",
        f"initial E22, nu    {g('E22')} c0/ax ({g('E22_norm')} V_f E), {g('nu')}",
        f"detachments        {s['detachments']}",
        f"attachments        {s['attachments']}",
        strains,
        energy,
        f"states, Newton its {s['states']}, {s['newton_iterations']}",
        f"wall time          {wall:.3g} s",
        f"records            {os.path.join(outdir, 'records.csv')}",
    ]
    if s.get("runaway_sigma22") is not None:
        lines.insert(1, f"runaway at sigma22 {s['runaway_sigma22']:.6g} c0/ax")
    return "\n".join(lines)
