"""``ncdtruss run``: one specimen through its load history."""
from __future__ import annotations

import argparse
import os
import sys
import time

from ..errors import InputError
from ..outcomes import exit_help, exit_status

RUN_EPILOG = f"""\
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

{exit_help()}

examples:
  ncdtruss run                                   # the default specimen
  ncdtruss run --set specimen.disorder=0.3 --set load.increments=200 -o output/l03
  ncdtruss run my.toml -ncd_snes_monitor -ncd_pc_factor_mat_solver_type mumps
  ncdtruss run --set scheme.name=event            # step-independent events (docs/accuracy.md)
  ncdtruss run --checkpoint-every 50 -o out/long  # then: ncdtruss run --restart out/long
"""




def add_parser(sub):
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


def main(args, petsc_args):
    from .._petsc import init_petsc

    cfg = _config(args)
    outdir = cfg.output.dir
    PETSc = init_petsc(petsc_args)
    from ..io.checkpoint import CHECKPOINT, restore
    from ..io.files import write_records
    from ..outcomes import INTERRUPTED
    from ..driver import Run

    # under mpiexec the specimen is distributed over the processes (ncdtruss.distributed);
    # rank 0 alone writes files and prints
    world = PETSc.COMM_WORLD
    comm = world if world.getSize() > 1 else None
    root = world.getRank() == 0
    observers = make_observers(cfg, args) if root else []
    run = restore(args.restart, observers, comm=comm) if args.restart else Run(cfg, observers=observers, comm=comm)
    t0 = time.perf_counter()
    try:
        result = run.run()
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
        if not args.quiet:
            print(format_summary(result.summary, outdir, time.perf_counter() - t0))
    return exit_status(result.outcome)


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


