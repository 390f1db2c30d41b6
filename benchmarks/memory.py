#!/usr/bin/env python
"""Memory per particle of one loading increment, phase by phase (peak RSS per rank and
summed over ranks).

One run per size and rank count, each in a process of its own: the first loading
increment of a lambda = 0.5 n x n specimen under stress control (as benchmarks/scaling.py:
sigma22 0 -> -1.5e-4, relaxed, one increment), GAMG. The peak resident set is read
(getrusage: the high-water mark so far) after each phase of the set-up and the solve:

    interpreter   ncdtruss, numpy and PETSc imported and initialised (the baseline)
    specimen      positions generated
    bonds         the initial bonds (pairs within R)
    topology      the first topology: DOF map, sparsity pattern, PETSc matrix and SNES
    moduli        the t = 0 moduli (a linear solve: under GAMG its hierarchy is set up)
    increment     state 0 and the loading increment (Newton, assembly, GAMG)

and printed as MB and as bytes per particle above the interpreter's baseline (the
memory the specimen costs). glibc keeps freed memory, so a phase's peak is set by its
largest transient, and a later phase grows the peak only past it.

    python benchmarks/memory.py                          # 10^4 and 10^5 particles, 1 rank
    python benchmarks/memory.py --sizes 1000 --ranks 1,2 --csv output/bench/memory.csv
    python benchmarks/memory.py --quick                  # 10^4 only
    python benchmarks/memory.py --sizes 300 --ranks 2 --network   # the same specimen read as a network

With ``--network`` the specimen is written first as a network file (its bonds: the pairs
within R, ncdtruss.io.mesh.write_network) and each run reads it (specimen.network): the
"specimen" phase is the reading (on strips rank 0 reads, sends, drops), and "bonds"
comes with it.
"""
import json
import os
import sys

from common import Table, fmt_n, parser, progress, run_cmd, write_tables

PHASES = ("interpreter", "specimen", "bonds", "topology", "moduli", "increment")
BASE = ["specimen.disorder=0.5", "specimen.connectivity=1.1", "load.targets=[0,-0.00015]", "load.increments=1",
        "scheme.name=relaxed", "solver.linear=gamg"]


def child(n, out, replicated=False, network=None):
    """One run, the high-water mark after each phase written to ``out`` (one file per rank)."""
    import resource

    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    import common as C

    PETSc = C.petsc()
    from ncdtruss import driver, moduli, topology
    from ncdtruss.config import load

    peaks = {}

    def mark(name):
        peaks.setdefault(name, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3)   # MB

    def after(mod, name, phase, target=None):
        fn = getattr(mod, name)

        def wrapped(*a, **k):
            out = fn(*a, **k)
            mark(phase)
            return out
        setattr(target or mod, name, wrapped)

    from ncdtruss import strip_run
    from ncdtruss.execute import make_run

    after(driver, "generate", "specimen")
    after(driver, "initial_bonds_and_near", "bonds")
    after(topology, "build", "topology")
    after(moduli, "initial_moduli", "moduli", target=driver)
    # the same phases of a run on strips (mpiexec; --replicated: the replicated run)
    after(strip_run, "generate_local", "specimen")
    after(strip_run, "local_pairs", "bonds")
    after(strip_run.StripTopology, "_build", "topology")
    after(strip_run, "strip_moduli", "moduli")
    if network:                  # (the bonds are read with the specimen)
        after(driver, "make_specimen", "specimen")
        after(strip_run, "read_network_strip", "specimen")
        after(topology.LiveTopology, "_pattern_pairs", "bonds")
    mark("interpreter")
    world = PETSc.COMM_WORLD
    cfg = load(None, [f"specimen.nx={n}", f"specimen.ny={n}", *BASE]
               + ([f"specimen.network={network}"] if network else [])).validate()
    comm = world if world.getSize() > 1 else None
    run = driver.Run(cfg, comm=comm) if replicated else make_run(cfg, comm=comm)
    summary = run.run().summary
    mark("increment")
    with open(f"{out}.{world.getRank():04d}.json", "w") as fh:
        json.dump({"peaks": peaks, "outcome": summary["outcome"]}, fh)


def write_network_of(n, path):
    """The n x n specimen of BASE as a network file (its bonds: the pairs within R)."""
    from ncdtruss.bonds import initial_bonds, interaction_radius
    from ncdtruss.config import load
    from ncdtruss.driver import make_specimen
    from ncdtruss.io.mesh import write_network

    cfg = load(None, [f"specimen.nx={n}", f"specimen.ny={n}", *BASE]).validate()
    sp = make_specimen(cfg)
    b = initial_bonds(sp.positions, sp.period0, interaction_radius(cfg.specimen.connectivity, 1.0, 1.0))
    write_network(path, sp.positions, sp.period0, b.i, b.j, b.shift, b.d0, bottom=sp.bottom, top=sp.top)


def measure(n, ranks, timeout, replicated=False, network=False):
    import tempfile

    with tempfile.TemporaryDirectory(prefix="ncd_mem_") as tmp:
        cmd = [sys.executable, os.path.abspath(__file__), "--child", str(n), os.path.join(tmp, "r")]
        if replicated:
            cmd.append("--replicated")
        if network:          # (in a process of its own: its peak must not be the child's baseline)
            net = os.path.join(tmp, "net.vtu")
            wrote = run_cmd([sys.executable, os.path.abspath(__file__), "--write-network", str(n), net], timeout)
            if wrote["rc"] != 0:
                return None, (wrote["stderr"].strip().splitlines() or ["writing the network failed"])[-1]
            cmd += ["--network-file", net]
        if ranks > 1:
            cmd = ["mpiexec", "-n", str(ranks)] + cmd
        res = run_cmd(cmd, timeout)
        files = sorted(f for f in os.listdir(tmp) if f.endswith(".json"))
        got = [json.load(open(os.path.join(tmp, f))) for f in files]
    if res["rc"] != 0 or len(got) != ranks:
        return None, (res["stderr"].strip().splitlines() or ["failed"])[-1]
    return got, None


def main(argv=None):
    ap = parser(__doc__, "10^4 particles only", mpi=False)
    ap.add_argument("--sizes", default="100,316", help="comma list of n (n x n particles)")
    ap.add_argument("--ranks", default="1", help="comma list of MPI rank counts")
    ap.add_argument("--timeout", type=float, default=1800.0)
    ap.add_argument("--replicated", action="store_true",
                    help="under MPI, the replicated run (every rank holds the specimen) instead of strips")
    ap.add_argument("--network", action="store_true",
                    help="the specimen written as a network file and read from it (specimen.network)")
    ap.add_argument("--child", nargs=2, help=argparse_suppress())
    ap.add_argument("--network-file", help=argparse_suppress())
    ap.add_argument("--write-network", nargs=2, help=argparse_suppress())
    a = ap.parse_args(argv)
    if a.write_network:
        return write_network_of(int(a.write_network[0]), a.write_network[1])
    if a.child:
        return child(int(a.child[0]), a.child[1], a.replicated, a.network_file)
    sizes = [100] if a.quick else [int(s) for s in a.sizes.split(",")]
    head = ["n x n", "N", "ranks"] + [f"{p} MB" for p in PHASES] + ["largest rank MB", "B/particle", "status"]
    table = Table("memory", "peak RSS after each phase, summed over ranks (MB); B/particle = (peak - interpreter) / N",
                  head)
    for n in sizes:
        for ranks in [int(r) for r in a.ranks.split(",")]:
            progress("memory", f"{n} x {n} on {ranks} rank(s)")
            got, err = measure(n, ranks, a.timeout, a.replicated, a.network)
            N = n * n
            if got is None:
                table.add(f"{n} x {n}", [fmt_n(N), ranks] + [None] * (len(PHASES) + 2) + [err])
                continue
            summed = [sum(g["peaks"].get(p, float("nan")) for g in got) for p in PHASES]
            per_particle = (summed[-1] - summed[0]) * 1e6 / N
            largest = max(g["peaks"]["increment"] for g in got)
            table.add(f"{n} x {n}", [fmt_n(N), ranks] + [round(v) for v in summed]
                      + [round(largest), round(per_particle), got[0]["outcome"]])
    write_tables([table], a.csv, one_file=True)
    return 0


def argparse_suppress():
    import argparse

    return argparse.SUPPRESS


if __name__ == "__main__":
    sys.exit(main())
