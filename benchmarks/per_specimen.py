"""Per specimen at the paper's size: ncdtruss's default and each scheme, alone and batched,
against an independent numpy/scipy implementation's relaxed run (100 increments per branch)
measured in the same run; the floor per specimen (its Newton iterations at the cost of one
residual + tangent + LU each), the CLI's start-up, and the error of each scheme against the
event scheme's converged answer.

    python benchmarks/per_specimen.py [--specimens 8] [--repeats 3] [--csv DIR]

Every time is a median over rounds of a whole set of default specimens (10 x 10, lambda
0.5, the paper's cycle; specimen k of seed 0), divided by their number; each round runs
every configuration and the baseline once, in turn, and the ratio to the baseline is the
median of the rounds' ratios, so that the shared host's drift hits all alike."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common as C  # noqa: E402
import numpy as np  # noqa: E402

SCHEMES = [  # (label, sets, batched)
    ("event (default), batch of B", [], True),
    ("event (default), alone", [], False),
    ("event, scalar path (SNES)", ["solver.engine=snes"], False),
    ("relaxed, 100 increments", ["scheme.name=relaxed"], False),
    ("staggered, 100 increments", ["scheme.name=staggered"], False),
]


def cfgs(n, sets):
    return [C.config(10, f"specimen.index={k}", *sets) for k in range(n)]


def ncdtruss_fn(n, sets, batched):
    from ncdtruss import run
    from ncdtruss.batch import run_batch

    def go():
        cs = cfgs(n, sets)
        return run_batch(cs) if batched else [run(c) for c in cs]
    return go


BASELINE = "numpy/scipy baseline, relaxed 100"


def baseline_fn(n):
    import baseline_scipy as B

    def go():
        out = []
        for k in range(n):
            seed = np.random.SeedSequence(0, spawn_key=(k,))
            pos = B.generate(10, 10, 0.5, seed)
            out.append(B.run_relaxed(pos, 10, 10, increments=100))
        return out
    return go


def floor_per_iteration(reps=200):
    """Seconds of one residual + tangent + LU factorization and solve of the default specimen."""
    from ncdtruss.topology import build

    cfg = C.config(10)
    sp, b = C.specimen(cfg)
    problem, solver = build(sp, b, sp.positions, sp.period0)
    q = problem.pack(sp.positions, sp.period0)
    rhs = np.ones(problem.ndof)

    def one():
        problem.residual(q, -0.01)
        return solver.linear_solve(problem.jacobian_values(q, -0.01), rhs, newton_ksp=True)
    t, _ = C.timed(one, reps)
    solver.destroy()
    return t


def _drop_package_bytecode():
    import glob
    import shutil
    import ncdtruss
    for d in glob.glob(os.path.join(os.path.dirname(ncdtruss.__file__), "**", "__pycache__"), recursive=True):
        shutil.rmtree(d, ignore_errors=True)


def startup(reps):
    """Median wall time of ``ncdtruss run`` of one elastic increment: with the package's
    bytecode cache (a normal install; one warm-up run writes it) and without it
    (PYTHONDONTWRITEBYTECODE=1, as in some sandboxes: the package is compiled at every start)."""
    cmd = C.NCDTRUSS + ["run", "-q", "--overwrite", "--set", "load.increments=1", "--set", "load.targets=[0,-0.001]",
                        "-o", os.path.join(os.environ.get("TMPDIR", "/tmp"), "ncd_startup")]
    saved = os.environ.get("PYTHONDONTWRITEBYTECODE")
    out = {}
    try:
        _drop_package_bytecode()
        os.environ["PYTHONDONTWRITEBYTECODE"] = "1"
        without = C.median([C.run_cmd(cmd)["wall"] for _ in range(reps)])
        os.environ.pop("PYTHONDONTWRITEBYTECODE")
        C.run_cmd(cmd)
        out["with the package's .pyc cache"] = C.median([C.run_cmd(cmd)["wall"] for _ in range(reps)])
        out["without (PYTHONDONTWRITEBYTECODE=1)"] = without
    finally:
        os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
        if saved is not None:
            os.environ["PYTHONDONTWRITEBYTECODE"] = saved
            _drop_package_bytecode()
    return out


def main():
    ap = C.parser(__doc__, "2 specimens, 1 repeat")
    ap.add_argument("--specimens", type=int, default=8, help="default specimens per set (the batch size B)")
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    n, reps = (2, 1) if a.quick else (a.specimens, a.repeats)
    C.petsc()
    fns = {BASELINE: baseline_fn(n)}
    fns.update({label: ncdtruss_fn(n, sets, batched) for label, sets, batched in SCHEMES})
    with C.Load():
        times = C.interleaved(fns, reps, "per_specimen")
    base, base_rounds, bres = times[BASELINE]
    base /= n
    t = C.Table("per_specimen", f"Per default specimen (10 x 10, lambda 0.5, the paper's cycle), median of {reps} "
                f"round(s) of {n} (each round runs every configuration once, in turn); baseline: numpy/scipy "
                f"relaxed, 100 increments, {base * 1e3:.0f} ms",
                ["configuration", "ms per specimen", "baseline / this", "Newton its", "states",
                 "floor ms", "resid eps22 err"], [C.load_note()])
    ref = None
    rows = []
    for label, _, _ in SCHEMES:
        sec, rounds, res = times[label]
        # the ratio as the median of each round's (the host's drift between rounds cancels)
        ratio = C.median([b / x for b, x in zip(base_rounds, rounds)])
        rows.append((label, sec / n, ratio, res))
        if ref is None:
            ref = res
    fl = floor_per_iteration()
    for label, sec, ratio, res in rows:
        its = np.mean([r.summary["newton_iterations"] for r in res])
        states = np.mean([r.summary["states"] for r in res])
        err = C.median([abs(r.summary["residual_eps22"] / q.summary["residual_eps22"] - 1)
                        for r, q in zip(res, ref) if r.outcome == q.outcome == "completed"])
        t.add(label, [sec, ratio, its, states, its * fl, err], [C.fmt_ms, ".1f", ".0f", ".0f",
                                                                C.fmt_ms, ".1e"])
    its_b = np.mean([r["summary"]["newton_iterations"] for r in bres])
    t.add(BASELINE, [base, 1.0, its_b, np.nan, np.nan, np.nan],
          [C.fmt_ms, ".1f", ".0f", "", "", ""])
    t.notes.append(f"floor per Newton iteration (residual + tangent + PETSc LU of one specimen): {fl * 1e3:.3f} ms")
    su = startup(max(reps, 5))
    t.notes.append("ncdtruss run of one elastic increment (start-up included), median: "
                   + ", ".join(f"{v:.2f} s {k}" for k, v in su.items()))
    C.write_tables([t], a.csv)


if __name__ == "__main__":
    main()
