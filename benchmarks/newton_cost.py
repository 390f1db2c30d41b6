#!/usr/bin/env python
"""Cost of one ncdtruss Newton iteration and of one load increment, split by phase,
against its floor and a scipy baseline, at 10 x 10, 100 x 100 and 1000 x 1000.

Every size is a lambda = 0.5 specimen with the default config otherwise (the specimen
the runner builds; ``solver.linear = auto``: PETSc LU up to ``direct_max_dofs``
unknowns, GMRES + GAMG above; the tables say which). Five tables:

newton     one Newton iteration. 10 x 10 and 100 x 100: repeated SNES solves at
           sigma = -0.005 from the initial state q0 (about 3 iterations each), time per
           solve / its, and the phases in isolation on q0, many times:
             element kernels  geometry + axial forces + element force vectors (residual)
                              and geometry + element tangents (Jacobian), the numpy work
                              before any scatter;
             assembly         the residual bincount, ``Pattern.values`` (bincount into
                              the CSR values) and ``PetscMatrix.set_values``
                              (setValuesCSR + assemble);
             linear solve     ``ksp.solve`` of the SNES's own KSP on the assembled matrix
                              (LU: numeric factorization + triangular solves);
           each scaled by the residual / Jacobian evaluations per SNES iteration
           (counted on a real solve); the rest = full - the three (SNES, line search,
           Python callbacks, Vec get/set, norms). The SNES solves, the baseline solves
           and the linear solves (the SNES's KSP, the floor's) take turns round by
           round, so that a change in the machine's load hits them alike. Also the
           setup of one topology (``Equilibrium()`` + the symbolic LU of its first solve).
           Sizes above 100 (1000 x 1000): the full iteration, the linear solve (PETSc's
           PCSetUp + KSPSolve events: GAMG) and the evaluation counts come from the one
           real load increment of the increment table, divided by its Newton iterations;
           kernels and assembly are timed once each on the stress-free state.
floor      the bare floor of a Newton iteration = element kernels (one residual + one
           tangent) + PETSc LU factor + solve on the same assembled matrix (a KSP
           preonly + LU of its own, called directly), against the full iteration. The
           issue's goal: full / floor <= 3 at 10 x 10 (paper size); 100 x 100 for
           information. LU sizes only.
baseline   the same Newton iteration with the same kernels, ``Pattern.to_scipy`` and
           ``scipy.sparse.linalg.spsolve`` (plain Newton, same tolerances), phase by
           phase, and ncdtruss / baseline. Skipped above 100 x 100 unless
           ``--baseline-large`` (SuperLU on 2e6 unknowns: long and many GB).
increment  one load increment = Newton solve(s) + attach-detach update + record, timed
           inside the runner (a ``Runner`` subclass that times its own methods) on the
           real increments of the default cycle: all 200 at 10 x 10, the 8 of the
           shortened cycle at 100 x 100 (``load.increments = 4`` per branch, each one 25
           default increments of load; ``--full-cycle`` runs the 200). Above 100: ONE
           loading increment from the stress-free state, sigma22 0 -> -1.5e-4 (the
           default cycle's first). Medians (means) over the increments of: the Newton
           solves, inside them the SNES callbacks (kernels + assembly) and the linear
           solve from PETSc's event log; topology setup (``Equilibrium()``); the rules
           (``apply_rules``), inside them ``attach_detach.update`` and inside that the
           Verlet list's ``pairs_within``; ``record``. Then, in isolation on the last
           state (per call): the neighbour search (k-d tree ``pairs_within`` at R, the
           Verlet list when no rebuild is needed, a rebuild), ``write_records`` of one
           state's records, and one VTU state of the time series (``network_frame`` +
           ``VtuSeries.add``).
cycle      the wall time of the default load cycle (10 x 10; 100 x 100 shortened), split
           with PETSc's event log into LU numeric factorization + solves, symbolic LU +
           ordering, the SNES callbacks and everything else, and the mean LU
           factorization over the cycle against the one at the initial state.

PETSc's logging is switched on only after the per-iteration timings of the small sizes
(it cannot be switched off again); a few more SNES solves then cross-check the isolated
LU time against PETSc's own PCSetUp + KSPSolve events, and the cycles and the large
increment run with it on.

All figures are medians on a shared 2-core machine; expect 10-20 % noise. 1000 x 1000
runs every piece once: ~4-5 min, ~6 GB peak RSS (the Equilibrium ~5 GB; GAMG, ~45
Krylov iterations and ~1 min per Newton iteration, 2e6 unknowns). Run times here:

    .venv/bin/python benchmarks/newton_cost.py                    # 10, 100, 1000 (~10 min, 6 GB)
    .venv/bin/python benchmarks/newton_cost.py --sizes 10,100     # ~5-6 min (the 100 x 100 cycle ~4)
    .venv/bin/python benchmarks/newton_cost.py --quick            # 10 x 10 only (~2 s)
    .venv/bin/python benchmarks/newton_cost.py --sizes 1000       # the large one alone (~4-5 min)
    .venv/bin/python benchmarks/newton_cost.py --csv output/bench # also DIR/<table>.csv
    --no-cycle (no cycles, no increment table at <= 100), --full-cycle (the 200-increment
    100 x 100 cycle: long, not timed here), --baseline-large (scipy at 1000 x 1000: SuperLU, long, many GB)
"""
from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time

# as `make` does: one BLAS/OpenMP thread, so that timings are not thread-scheduling noise
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.sparse.linalg import spsolve  # noqa: E402

import ncdtruss.runner as nrun  # noqa: E402
from ncdtruss import Config  # noqa: E402
from ncdtruss._petsc import get_petsc  # noqa: E402
from ncdtruss.bonds import VerletList, initial_bonds, interaction_radius, pairs_within  # noqa: E402
from ncdtruss.config import SERIES_FIELDS  # noqa: E402
from ncdtruss.element import element_forces, element_tangents  # noqa: E402
from ncdtruss.io.files import atomic_write, table_csv, write_records  # noqa: E402
from ncdtruss.io.series import VTU_DIR, VtuSeries, network_frame  # noqa: E402
from ncdtruss.solver import SNES_ATOL, SNES_MAX_IT, SNES_RTOL, Equilibrium  # noqa: E402

SIGMA = -0.005
DISORDER = 0.5
# the full 100 x 100 default cycle takes far longer than the ~3 min budget of a
# benchmark run; it is run with fewer increments per branch unless --full-cycle
REDUCED_INCREMENTS = 4
DEFAULT_SIZES = "10,100,1000"
# sizes above this: no cycle, one loading increment, every piece timed once
LARGE = 100
# the default cycle's first loading increment: 0 -> -0.015 in 100 increments
INCREMENT_SIGMA = -0.015 / 100
FLOOR_GOAL = 3.0

perf = time.perf_counter


def interleaved(jobs, reps, block=1):
    """Median wall time of each job over ``reps`` calls, the jobs taking turns in blocks
    of ``block`` calls (a change in the machine's load then hits all of them alike; a
    block of a few keeps a small job's caches warm as in a run of it). A job is
    (fn, before, per): ``before()`` runs untimed first (None: nothing), and the time of
    ``fn()`` is divided by ``per(its result)`` (None: not divided)."""
    ts = {k: [] for k in jobs}
    block = max(1, min(block, reps))
    for _ in range(-(-reps // block)):
        for k, (fn, before, per) in jobs.items():
            for _ in range(block):
                if before is not None:
                    before()
                t0 = perf()
                res = fn()
                dt = perf() - t0
                ts[k].append(dt / max(per(res), 1) if per is not None else dt)
    return {k: float(np.median(v[:reps])) for k, v in ts.items()}


def median_time(fn, reps, before=None):
    """Median wall time of ``fn()`` over ``reps`` calls; ``before()`` runs untimed."""
    return interleaved({"t": (fn, before, None)}, reps)["t"]


def make_config(n):
    cfg = Config()
    cfg.specimen.nx = cfg.specimen.ny = n
    cfg.specimen.disorder = DISORDER
    return cfg.validate()


def plan(n, quick):
    """(repetitions of a piece timed alone, repetitions of the interleaved set of the
    phases, whole solves and linear solves) at size n."""
    if n > LARGE:
        return 1, 1
    if quick:
        return 30, 30
    return (200, 100) if n <= 10 else (15, 10)


def peak_rss_gb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def progress(msg):
    print(f"[newton_cost {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


class Case:
    """One specimen (the runner's for the default config), its Equilibrium and the
    state q0 the timings use: a new specimen's initial bonds, or the bonds and the
    Equilibrium of ``runner``; q0 is the specimen's stress-free state."""

    def __init__(self, n, runner=None):
        self.n = n
        if runner is None:
            self.cfg = cfg = make_config(n)
            self.sp = nrun.make_specimen(cfg)
            self.radius = interaction_radius(cfg.specimen.connectivity, self.sp.ax, self.sp.ay)
            self.bonds = initial_bonds(self.sp.positions, self.sp.period0, self.radius)
        else:
            self.cfg, self.sp, self.radius, self.bonds = runner.cfg, runner.specimen, runner.radius, runner.bonds
        self.c0 = self.cfg.material.c0
        self.eq = self.new_eq() if runner is None else runner.equilibrium()
        self.q0 = self.eq.pack(self.sp.positions, self.sp.period0)

    def new_eq(self):
        return Equilibrium(self.sp, self.bonds, self.sp.positions, self.sp.period0,
                           self.cfg.load.control, self.c0)


# -- the phases, written out as Equilibrium.residual / jacobian_values do them ------
def kernel_residual(eq, q):
    x, period = eq.unpack(q)
    d, n, f = eq._bond_state(x, period)
    return element_forces(n, f, eq.bs).reshape(-1), period


def scatter_residual(eq, fe, period, sigma):
    R = np.bincount(eq._fdofs, weights=fe[eq._fvalid], minlength=eq.ndof)
    R[eq._ty] -= sigma * period / eq.ntop
    return R


def kernel_jacobian(eq, q):
    x, period = eq.unpack(q)
    d, n, f = eq._bond_state(x, period)
    return element_tangents(n, d, eq.bd0, f, eq.bs, eq.c0)


def load_extra(eq, sigma):
    if len(eq._load_rows):
        return np.full(len(eq._load_rows), -sigma / eq.ntop)
    return None


def count_evaluations(eq, q0, sigma):
    """(iterations, residual evaluations, Jacobian evaluations) of one SNES solve."""
    counts = {"F": 0, "J": 0}
    res, jac = eq.residual, eq.jacobian_values

    def residual(q, s=None):
        counts["F"] += 1
        return res(q, s)

    def jacobian_values(q, s=None, **kw):
        counts["J"] += 1
        return jac(q, s, **kw)

    eq.residual, eq.jacobian_values = residual, jacobian_values
    try:
        q, ok, reason, its = eq.solve(q0, sigma)
    finally:
        del eq.residual, eq.jacobian_values
    if not ok:
        raise RuntimeError(f"SNES did not converge (reason {reason})")
    return its, counts["F"], counts["J"], q


def scipy_newton(eq, q0, sigma):
    """Plain Newton with scipy.sparse + spsolve, SNES's fnorm tolerances."""
    q = q0.copy()
    R = eq.residual(q, sigma)
    r0 = np.linalg.norm(R)
    tol = max(getattr(eq, "atol", SNES_ATOL * eq.c0), SNES_RTOL * r0)  # the SNES's absolute tolerance
    its = 0
    while np.linalg.norm(R) > tol and its < SNES_MAX_IT:
        A = eq.pattern.to_scipy(eq.jacobian_values(q, sigma))
        q += spsolve(A, -R)
        R = eq.residual(q, sigma)
        its += 1
    return q, its


# -- PETSc's event log ------------------------------------------------------------------
CYCLE_EVENTS = ("MatLUFactorNum", "MatSolve", "MatLUFactorSym", "MatGetOrdering",
                "SNESFunctionEval", "SNESJacobianEval", "SNESSolve")
EVENTS = CYCLE_EVENTS + ("PCSetUp", "KSPSolve")


def event_clock(names=EVENTS):
    """A function returning {event: (seconds, count)}: PETSc's totals so far (logging on)."""
    PETSc = get_petsc()
    ev = {n: PETSc.Log.Event(n) for n in names}

    def snap():
        return {n: (ev[n].getPerfInfo()["time"], ev[n].getPerfInfo()["count"]) for n in names}

    return snap


def event_diff(before, after):
    return {n: (after[n][0] - before[n][0], after[n][1] - before[n][1]) for n in before}


# -- measurements: one Newton iteration ------------------------------------------------
def describe(case):
    eq = case.eq
    return {"particles": case.sp.n, "bonds": int(len(eq.bi)), "ndof": eq.ndof, "nnz": eq.pattern.nnz,
            "kind": eq.linear_kind()}


def measure_setup(case, sigma, reps):
    """One topology's setup: Equilibrium() + the first solve's extra (symbolic LU, ...)."""
    eq, q0 = case.eq, case.q0
    eq.solve(q0, sigma)  # warm up caches / imports
    t_steady = median_time(lambda: eq.solve(q0, sigma), reps)
    builds, firsts = [], []
    for _ in range(reps):
        t0 = perf()
        e = case.new_eq()
        t1 = perf()
        e.solve(q0, sigma)
        t2 = perf()
        e.destroy()
        builds.append(t1 - t0)
        firsts.append(t2 - t1)
    return float(np.median(builds)) + max(float(np.median(firsts)) - t_steady, 0.0)


def phase_jobs(case, sigma):
    """The kernels and the assembly of one iteration on q0 as :func:`interleaved` jobs
    (keys t_kF, t_kJ, t_aF, t_values, t_fill), and the assembled values and the
    residual that the linear solves reuse."""
    eq, q0 = case.eq, case.q0
    fe, period = kernel_residual(eq, q0)
    ke = kernel_jacobian(eq, q0)
    extra = load_extra(eq, sigma)
    data = eq.pattern.values(ke, extra)
    jobs = {"t_kF": (lambda: kernel_residual(eq, q0), None, None),
            "t_kJ": (lambda: kernel_jacobian(eq, q0), None, None),
            "t_aF": (lambda: scatter_residual(eq, fe, period, sigma), None, None),
            "t_values": (lambda: eq.pattern.values(ke, extra), None, None),
            "t_fill": (lambda: eq.A.set_values(data), None, None)}
    return jobs, {"data": data, "R0": eq.residual(q0, sigma)}


def scale_phases(ph, out):
    """Kernels and assembly per Newton iteration (into ``out``): the phase times in
    ``ph`` scaled by the evaluations per SNES iteration in ``out``."""
    its, nF, nJ = max(out["its"], 1), out["nF"], out["nJ"]
    out["kernels"] = (nF * ph["t_kF"] + nJ * ph["t_kJ"]) / its
    out["assembly"] = (nF * ph["t_aF"] + nJ * (ph["t_values"] + ph["t_fill"])) / its
    out["assembly_petsc"] = nJ * ph["t_fill"] / its


class KspJob:
    """``ksp.solve`` on the case's assembled matrix as an :func:`interleaved` job, the
    matrix refactored every time (``set_values``, untimed, bumps its state)."""

    def __init__(self, ksp, case, ph):
        eq = case.eq
        ksp.setOperators(eq.A.mat)
        self.b, self.x = eq._rv.duplicate(), eq._rv.duplicate()
        self.b.setArray(-ph["R0"])
        self.job = (lambda: ksp.solve(self.b, self.x), lambda: eq.A.set_values(ph["data"]), None)

    def solution(self):
        return self.x.getArray(readonly=True).copy()

    def destroy(self):
        self.b.destroy()
        self.x.destroy()


def direct_lu_ksp(eq):
    """The floor's linear solve: a KSP of its own, preonly + PETSc LU with the package's
    LU defaults (AMD ordering; options prefix floor_), so that floor and Newton factor
    the same way."""
    PETSc = get_petsc()
    ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
    ksp.setOptionsPrefix("floor_")
    eq._configure_ksp(ksp, "lu")
    ksp.setFromOptions()
    return ksp


def rel_diff(a, ref):
    return float(np.abs(a - ref).max() / max(np.abs(ref).max(), 1e-300))


def baseline_solve(case, sigma, q_ref, out):
    """One scipy Newton solve from q0: its iterations, its distance to ``q_ref`` and,
    from this one solve, its time per iteration (into ``out``)."""
    t0 = perf()
    q_sp, out["b_its"] = scipy_newton(case.eq, case.q0, sigma)
    out["b_full"] = (perf() - t0) / max(out["b_its"], 1)
    out["b_dq"] = float(np.abs(q_sp - q_ref).max())


def measure_baseline(case, ph, reps, out):
    """The baseline's phases in isolation (its iterations and full time already in ``out``)."""
    eq = case.eq
    b_its = out["b_its"]
    bF = b_its + 1  # residual evaluations per baseline solve
    data = ph["data"]
    t_csr = median_time(lambda: eq.pattern.to_scipy(data), reps)
    # a fresh matrix each time, as in the loop (spsolve's canonical-format check is cached)
    fresh = [None]
    out["b_linear"] = median_time(lambda: spsolve(fresh[0], -ph["R0"]), reps,
                                  before=lambda: fresh.__setitem__(0, eq.pattern.to_scipy(data)))
    out["b_kernels"] = (bF * ph["t_kF"] + b_its * ph["t_kJ"]) / b_its
    out["b_assembly"] = (bF * ph["t_aF"] + b_its * (ph["t_values"] + t_csr)) / b_its
    out["b_rest"] = out["b_full"] - out["b_kernels"] - out["b_assembly"] - out["b_linear"]
    if out.get("dq_petsc") is not None:
        out["lin_diff"] = rel_diff(out["dq_petsc"], spsolve(eq.pattern.to_scipy(data), -ph["R0"]))


def measure(case, reps, solve_reps):
    """Everything of the newton, floor and baseline tables at a small size."""
    eq, q0, sigma = case.eq, case.q0, SIGMA
    out = describe(case)
    out["setup"] = measure_setup(case, sigma, max(3, solve_reps // 2))
    its, nF, nJ, q_snes = count_evaluations(eq, q0, sigma)
    out.update(its=its, nF=nF, nJ=nJ)
    baseline_solve(case, sigma, q_snes, out)
    # the phases, the whole iterations (SNES, baseline) and the linear solves (the SNES's
    # KSP, the floor's) in turns, so that the ratios between them see the same machine
    jobs, ph = phase_jobs(case, sigma)
    floor = direct_lu_ksp(eq) if out["kind"] == "lu" else None
    kj = {"linear": KspJob(eq._snes.getKSP(), case, ph)}
    if floor is not None:
        kj["floor_lu"] = KspJob(floor, case, ph)
    jobs.update({"full": (lambda: eq.solve(q0, sigma)[3], None, int),
                 "b_full": (lambda: scipy_newton(eq, q0, sigma)[1], None, int),
                 **{k: j.job for k, j in kj.items()}})
    try:
        # one linear solve per iteration; about ten rounds of blocks of the whole set
        t = interleaved(jobs, solve_reps, block=solve_reps // 10)
        ph.update({k: t.pop(k) for k in ("t_kF", "t_kJ", "t_aF", "t_values", "t_fill")})
        out.update(t)
        out["dq_petsc"] = kj["linear"].solution()
        if floor is not None:
            out["floor_dq"] = rel_diff(kj["floor_lu"].solution(), out["dq_petsc"])
    finally:
        for j in kj.values():
            j.destroy()
        if floor is not None:
            floor.destroy()
    scale_phases(ph, out)
    out["rest"] = out["full"] - out["kernels"] - out["assembly"] - out["linear"]
    if floor is not None:
        out["floor_kernels"] = ph["t_kF"] + ph["t_kJ"]
        out["floor"] = out["floor_kernels"] + out["floor_lu"]
    measure_baseline(case, ph, reps, out)
    return out


def petsc_log_check(case, solves):
    """LU time per Newton iteration and per factorization from PETSc's own events
    (logging is on by now)."""
    snap = event_clock()
    case.eq.solve(case.q0, SIGMA)
    t0 = snap()
    its = 0
    for _ in range(solves):
        its += case.eq.solve(case.q0, SIGMA)[3]
    d = event_diff(t0, snap())
    return {"lu": (d["PCSetUp"][0] + d["KSPSolve"][0]) / its,
            "lu_num_mean": d["MatLUFactorNum"][0] / max(d["MatLUFactorNum"][1], 1)}


# -- measurements: load increments -----------------------------------------------------
PIECES = ("solve", "setup", "rules", "update", "search", "record")
COUNTS = ("its", "ksp_its", "topologies", "rebuilds", "searches")


class TimedRunner(nrun.Runner):
    """The Runner, with the wall time of its pieces summed per load increment.

    Every call of ``advance`` / ``advance_event`` (one increment of the history) appends
    to ``increments`` a dict: its wall time; the time in the Newton solves
    (``try_solve``), in topology setup (``equilibrium()`` building an Equilibrium), in
    ``apply_rules``, inside it ``attach_detach.update`` and inside that the Verlet
    list's ``pairs_within``, and in ``record`` (setup that happens inside a timed piece
    is counted as setup only); the Newton and Krylov iterations, topologies built,
    Verlet rebuilds; and the deltas of PETSc's event totals (logging must be on).
    """

    def __init__(self, cfg, **kw):
        super().__init__(cfg, **kw)
        self.acc = self._zero()
        self.increments = []
        self.setup_times = []
        self._snap = event_clock()
        vl = self.verlet
        search = vl.pairs_within

        def timed_search(x, period):
            b0, t0 = vl.builds, perf()
            try:
                return search(x, period)
            finally:
                self.acc["search"] += perf() - t0
                self.acc["rebuilds"] += vl.builds - b0
                self.acc["searches"] += 1

        vl.pairs_within = timed_search

    @staticmethod
    def _zero():
        return {**dict.fromkeys(PIECES, 0.0), **dict.fromkeys(COUNTS, 0)}

    def _timed(self, key, fn, *args):
        s0, t0 = self.acc["setup"], perf()
        try:
            return fn(*args)
        finally:
            self.acc[key] += perf() - t0 - (self.acc["setup"] - s0)

    def equilibrium(self):
        if self.eq is not None:
            return self.eq
        t0 = perf()
        eq = super().equilibrium()
        dt = perf() - t0
        self.acc["setup"] += dt
        self.acc["topologies"] += 1
        self.setup_times.append(dt)
        return eq

    def try_solve(self, load):
        n0 = self.newton_total
        ok = self._timed("solve", super().try_solve, load)
        its = self.newton_total - n0
        self.acc["its"] += its
        if its and self.eq is not None:
            self.acc["ksp_its"] += self.eq._snes.getLinearSolveIterations()
        return ok

    def apply_rules(self):
        orig = nrun.ad_update

        def update(*a, **kw):
            t0 = perf()
            try:
                return orig(*a, **kw)
            finally:
                self.acc["update"] += perf() - t0

        nrun.ad_update = update
        try:
            return self._timed("rules", super().apply_rules)
        finally:
            nrun.ad_update = orig

    def record(self, *args):
        return self._timed("record", super().record, *args)

    def advance(self, *args):
        return self._increment(super().advance, args)

    def advance_event(self, *args):
        return self._increment(super().advance_event, args)

    def _increment(self, step, args):
        self.acc = self._zero()
        e0, t0 = self._snap(), perf()
        ok = step(*args)
        wall = perf() - t0
        d = event_diff(e0, self._snap())
        self.increments.append({
            **self.acc, "wall": wall, "dload": args[1] - args[0], "ok": ok,
            "snes": d["SNESSolve"][0], "callbacks": d["SNESFunctionEval"][0] + d["SNESJacobianEval"][0],
            "linear": d["PCSetUp"][0] + d["KSPSolve"][0], "pcsetup": d["PCSetUp"][0],
            "nF": d["SNESFunctionEval"][1], "nJ": d["SNESJacobianEval"][1]})
        return ok


def run_cycle(cfg):
    """The default cycle (as ``ncdtruss.run``) in a TimedRunner, PETSc logging on: wall
    time, Newton iterations, topologies and the PETSc event totals; and the runner."""
    snap = event_clock()
    runner = TimedRunner(cfg.validate())
    before = snap()
    res = runner.run()
    d = event_diff(before, snap())
    out = {"wall": res.summary["wall_time_s"], "its": res.summary["newton_iterations"],
           "topo": len(runner.setup_times), "outcome": res.summary["outcome"], "increments": cfg.load.increments}
    out["lu_num"] = d["MatLUFactorNum"][0] + d["MatSolve"][0]
    out["lu_num_mean"] = d["MatLUFactorNum"][0] / max(d["MatLUFactorNum"][1], 1)
    out["lu_sym"] = d["MatLUFactorSym"][0] + d["MatGetOrdering"][0]
    out["callbacks"] = d["SNESFunctionEval"][0] + d["SNESJacobianEval"][0]
    out["snes"] = d["SNESSolve"][0]
    out["other"] = out["wall"] - out["lu_num"] - out["lu_sym"] - out["callbacks"]
    return out, runner


def measure_search(runner, reps):
    """The neighbour search at the runner's state: k-d tree at R, the Verlet list when
    no rebuild is needed, and a rebuild (the tree search at R + skin)."""
    x, period, radius = runner.x, runner.period, runner.radius
    vl = VerletList(radius)
    vl.pairs_within(x, period)  # built here
    out = {"tree": median_time(lambda: pairs_within(x, period, radius), reps),
           "verlet": median_time(lambda: vl.pairs_within(x, period), reps),
           "rebuild": median_time(lambda: pairs_within(x, period, radius + vl.skin), reps)}
    assert vl.builds == 1
    return out


def measure_output(runner, reps):
    """``write_records`` of the runner's last state (its records row and the events of
    that state) and one VTU state of the time series (frame + file + pvd), to a
    temporary directory."""
    res = runner.partial_result()
    last = res.records["state"][-1]
    keep = np.asarray(res.events["state"]) == last
    one = nrun.Result({k: v[-1:] for k, v in res.records.items()},
                      {k: np.asarray(v)[keep] for k, v in res.events.items()}, res.summary)
    sp = runner.specimen

    def vtu(tmp):
        frame = network_frame(runner.x, runner.period, runner.bonds, sp.positions, sp.bottom, sp.top,
                              runner.c0, SERIES_FIELDS, None, runner.rows[-1])
        VtuSeries(tmp).add(frame)

    with tempfile.TemporaryDirectory(prefix="newton_cost_") as tmp:
        out = {"records": median_time(lambda: write_records(one, tmp), reps),
               "vtu": median_time(lambda: vtu(tmp), reps)}
        vdir = os.path.join(tmp, VTU_DIR)
        out["vtu_mb"] = sum(os.path.getsize(os.path.join(vdir, f)) for f in os.listdir(vdir)) / 1e6
    return out


def increment_stats(runner, reps):
    """The increment table's column: the runner's increments, and the isolated search
    and output timings on its last state."""
    return {"incs": runner.increments, "search": measure_search(runner, reps),
            "output": measure_output(runner, min(reps, 50)), "rss": peak_rss_gb()}


def measure_large(n, baseline):
    """Above LARGE: one loading increment from the stress-free state in a TimedRunner,
    its pieces, and the newton table's column from it (kernels and assembly timed once
    in isolation); (newton/baseline column, increment column)."""
    cfg = make_config(n)
    progress(f"{n} x {n}: specimen and initial bonds ...")
    t0 = perf()
    runner = TimedRunner(cfg)
    t_build = perf() - t0
    runner.moduli = (float("nan"), float("nan"))  # not part of an increment
    runner._branch_ends = (0.0, INCREMENT_SIGMA)  # the event scheme's step sizes
    progress(f"{n} x {n}: Equilibrium() and the stress-free state ({t_build:.1f} s so far) ...")
    if not runner.try_solve(0.0):
        raise RuntimeError(f"{n} x {n}: no equilibrium at zero load")
    runner.record(0, 0, 0)
    progress(f"{n} x {n}: one loading increment, sigma22 0 -> {INCREMENT_SIGMA:g} "
             f"(Equilibrium() {runner.setup_times[0]:.1f} s) ...")
    step = runner.advance_event if cfg.scheme.name == "event" else runner.advance
    if not step(0.0, INCREMENT_SIGMA, 0, 1):
        raise RuntimeError(f"{n} x {n}: the increment failed ({runner.outcome}: {runner.reason})")
    inc = runner.increments[0]
    progress(f"{n} x {n}: increment {inc['wall']:.1f} s, {inc['its']} Newton its; isolated phases ...")
    case = Case(n, runner)
    out = describe(case)
    its = max(inc["its"], 1)
    out.update(its=inc["its"], nF=inc["nF"], nJ=inc["nJ"], build=t_build, setup=runner.setup_times[0],
               full=inc["snes"] / its, linear=inc["linear"] / its, ksp_its=inc["ksp_its"] / its)
    jobs, ph = phase_jobs(case, INCREMENT_SIGMA)
    ph.update(interleaved(jobs, 1))
    del jobs
    scale_phases(ph, out)
    out["rest"] = out["full"] - out["kernels"] - out["assembly"] - out["linear"]
    if baseline:
        progress(f"{n} x {n}: scipy baseline ...")
        baseline_solve(case, INCREMENT_SIGMA, case.eq.pack(runner.x, runner.period), out)
        measure_baseline(case, ph, 1, out)
    del ph
    progress(f"{n} x {n}: neighbour search and output ...")
    stats = increment_stats(runner, 1)
    runner._drop_eq()
    return out, stats


# -- tables ----------------------------------------------------------------------------
def fmt_ms(t):
    """Seconds -> ms with about four significant digits; from 10 s on, seconds marked "s"."""
    if t is None:
        return "-"
    v = 1e3 * t
    return f"{v:.3f}" if abs(v) < 100 else f"{v:.1f}" if abs(v) < 1e4 else f"{t:.1f} s"


SOLVER_NAMES = {"lu": "PETSc LU", "gamg": "GMRES+GAMG", "mumps": "MUMPS"}


def ms(t):
    return None if t is None else 1e3 * t


class Table:
    """A table with one column per specimen size: printed, and written as CSV."""
    W = 48
    C = 20

    def __init__(self, name, sizes):
        self.name, self.sizes = name, sizes
        self.title, head = HEADS[name]
        self.head = list(head)
        self.rows = []
        self.notes = []

    def rule(self):
        self.rows.append(None)

    def add(self, key, label, cells, raw=None, more=()):
        """``cells``: the printed strings (None: "-"); ``raw``: the CSV values (default
        the cells; no commas); ``more``: (key, values) rows for the CSV only."""
        self.rows.append((key, label, ["-" if c is None else str(c) for c in cells],
                          list(cells) if raw is None else list(raw)))
        self.rows.extend((k, None, None, list(v)) for k, v in more)

    def show(self):
        line = "-" * (self.W + self.C * len(self.sizes))
        print()
        print(self.title)
        for h in self.head:
            print(h)
        print(line)
        print(f"{'specimen':<{self.W}}" + "".join(f"{f'{n} x {n}':>{self.C}}" for n in self.sizes))
        print(line)
        for r in self.rows:
            if r is None:
                print(line)
            elif r[1] is not None:
                print(f"{r[1]:<{self.W}}" + "".join(f"{c:>{self.C}}" for c in r[2]))
        print(line)
        for n in self.notes:
            print(n)

    def write_csv(self, outdir):
        rows = [r for r in self.rows if r is not None]
        cols = {"quantity": [r[0] for r in rows]}
        for k, n in enumerate(self.sizes):
            cols[f"{n}x{n}"] = [r[3][k] for r in rows]
        path = os.path.join(outdir, f"{self.name}.csv")
        atomic_write(path, table_csv(cols, [self.title, *self.head, *self.notes]))
        return path


# title and header lines (what is measured, the goal) of each table
HEADS = {
    "newton": (
        "ONE NEWTON ITERATION, by phase: ms per iteration, s where marked (share of the full iteration)",
        [f"lambda = {DISORDER}, default config; sizes <= {LARGE}: SNES solves at sigma = {SIGMA} from the initial "
         "state, phases timed alone, interleaved with the solves; larger: the one real increment (sigma22 0 -> "
         f"{INCREMENT_SIGMA:g}), kernels/assembly timed once",
         "goal: see where the time goes, 'the rest' (SNES + Python overhead) small; medians, shared 2-core "
         "machine (10-20 % noise)"]),
    "floor": (
        "FLOOR RATIO: full Newton iteration / bare floor, ms per iteration",
        ["floor = element kernels (1 residual + 1 tangent) + PETSc LU factor + solve of the same assembled "
         "matrix (a KSP preonly + LU of its own); full = SNES solve / its",
         f"goal (issue): full / floor <= {FLOOR_GOAL:g} at 10 x 10 (paper size); 100 x 100 for information; "
         "LU sizes only"]),
    "baseline": (
        "SCIPY BASELINE: the same Newton iteration with scipy.sparse + spsolve (SuperLU), ms per iteration (share)",
        ["same kernels, Pattern.to_scipy, spsolve; plain Newton, SNES's tolerances; ratio = ncdtruss / baseline",
         f"goal: ratio < 1 (ncdtruss faster than the plain scipy loop); above {LARGE} x {LARGE} only with "
         "--baseline-large"]),
    "increment": (
        "ONE LOAD INCREMENT, by phase: ms per increment, s where marked; median (mean) over the increments",
        ["increment = Newton solve(s) + attach-detach update + record, timed inside the runner; 10 x 10: the 200 "
         f"of the default cycle; 100 x 100: the {2 * REDUCED_INCREMENTS} of the shortened cycle; larger: one "
         f"loading increment, sigma22 0 -> {INCREMENT_SIGMA:g}",
         "goal: see where an increment's time goes as the specimen grows; medians, shared 2-core machine "
         "(10-20 % noise)"]),
    "cycle": (
        "DEFAULT CYCLE: ncdtruss.run(cfg) wall time, split with PETSc's event log",
        [f"the default load cycle 0 -> -0.015 -> 0 (100 x 100 shortened unless --full-cycle); not run above "
         f"{LARGE} x {LARGE}",
         "goal: see whether the cycle's time goes where one iteration's does (LU vs callbacks vs the rest)"]),
}


def newton_table(sizes, res, checks):
    t = Table("newton", sizes)
    r = [res.get(n) for n in sizes]

    def get(key):
        return [x[key] if x is not None else None for x in r]

    def phase(key, label, total="full"):
        cells = [f"{fmt_ms(x[key])} {100 * x[key] / x[total]:5.1f} %" if x is not None and x.get(key) is not None
                 else None for x in r]
        t.add(key + "_ms", label, cells, [ms(x[key]) if x is not None and x.get(key) is not None else None
                                          for x in r])

    t.add("particles", "particles", get("particles"))
    t.add("bonds", "active bonds", get("bonds"))
    t.add("unknowns", "unknowns", get("ndof"))
    t.add("nonzeros", "matrix nonzeros", get("nnz"))
    t.add("its_F_J", "SNES solve: its / F evals / J evals",
          [f"{x['its']} / {x['nF']} / {x['nJ']}" if x else None for x in r],
          [f"{x['its']}/{x['nF']}/{x['nJ']}" if x else None for x in r])
    t.add("linear_solver", "linear solver (solver.linear = auto)",
          [SOLVER_NAMES.get(x["kind"], x["kind"]) if x else None for x in r], get("kind"))
    t.add("ksp_its", "  Krylov its per Newton it", [f"{x['ksp_its']:.0f}" if x and "ksp_its" in x else
                                                    ("1 (direct)" if x else None) for x in r],
          [x.get("ksp_its", 1) if x else None for x in r])
    t.rule()
    phase("kernels", "element kernels (geometry, forces, K_e)")
    phase("assembly", "assembly (bincount + PETSc fill)")
    phase("assembly_petsc", "  of which setValuesCSR + assemble")
    phase("linear", "linear solve (the SNES's KSP)")
    phase("rest", "the rest (SNES, line search, callbacks)")
    phase("full", "full Newton iteration (SNES solve / its)")
    t.add("check_lu_ms", "check: PETSc log PCSetUp + KSPSolve",
          [fmt_ms(checks[n]["lu"]) if n in checks else None for n in sizes],
          [ms(checks[n]["lu"]) if n in checks else None for n in sizes])
    t.rule()
    t.add("setup_ms", "per topology (ms): Equilibrium() (+ symb. LU)", [fmt_ms(x["setup"]) if x else None for x in r],
          [ms(x["setup"]) if x else None for x in r])
    t.add("build_ms", "specimen + initial bonds, k-d tree (ms)", [fmt_ms(x.get("build")) if x else None for x in r],
          [ms(x.get("build")) if x else None for x in r])
    t.notes.append("* sizes <= 100: phases timed in isolation on the initial state and scaled by the evaluations "
                   "per SNES iteration; 'the rest' = the full iteration minus them.")
    t.notes.append("* larger: full = SNESSolve event / its, linear = PCSetUp + KSPSolve events / its, evaluation "
                   "counts from the events, of the one real increment (GAMG setup included); 'per topology' = "
                   "Equilibrium() alone, without its GAMG setup (in the first iteration's linear solve); 'specimen + "
                   "initial bonds' = Runner() (generate + k-d tree).")
    return t


def floor_table(sizes, res):
    t = Table("floor", sizes)
    r = [res.get(n) if res.get(n) and "floor" in res.get(n) else None for n in sizes]

    def row(key, label, fn, raw=None):
        t.add(key, label, [fn(x) if x else None for x in r], [(raw or fn)(x) if x else None for x in r])

    row("floor_kernels_ms", "element kernels: 1 residual + 1 tangent", lambda x: fmt_ms(x["floor_kernels"]),
        lambda x: ms(x["floor_kernels"]))
    row("floor_lu_ms", "PETSc LU factor + solve (direct KSP)", lambda x: fmt_ms(x["floor_lu"]),
        lambda x: ms(x["floor_lu"]))
    row("floor_ms", "floor", lambda x: fmt_ms(x["floor"]), lambda x: ms(x["floor"]))
    row("full_ms", "full Newton iteration (SNES solve / its)", lambda x: fmt_ms(x["full"]), lambda x: ms(x["full"]))
    row("full_over_floor", "full / floor", lambda x: f"{x['full'] / x['floor']:.2f}",
        lambda x: x["full"] / x["floor"])
    row("goal_met", f"goal full / floor <= {FLOOR_GOAL:g}",
        lambda x: "met" if x["full"] / x["floor"] <= FLOOR_GOAL else "NOT met")
    row("floor_dq", "max |dq_floor - dq_snes_ksp| / max |dq|", lambda x: f"{x['floor_dq']:.1e}",
        lambda x: x["floor_dq"])
    t.notes.append("* the gap full - floor is assembly (bincount + setValuesCSR), the extra residual of the line "
                   "search and SNES/Python overhead: see the newton table.")
    return t


def baseline_table(sizes, res):
    t = Table("baseline", sizes)
    r = [res.get(n) if res.get(n) and "b_full" in res.get(n) else None for n in sizes]

    def phase(key, label):
        t.add(key + "_ms", label,
              [f"{fmt_ms(x[key])} {100 * x[key] / x['b_full']:5.1f} %" if x else None for x in r],
              [ms(x[key]) if x else None for x in r])

    def ratio(key, bkey, label):
        t.add(f"ratio_{key}", label, [f"{x[key] / x[bkey]:.2f}" if x else None for x in r],
              [x[key] / x[bkey] if x else None for x in r])

    t.add("b_its", "Newton its (plain Newton, same tol)", [x["b_its"] if x else None for x in r])
    phase("b_kernels", "element kernels (same code)")
    phase("b_assembly", "assembly (bincount + csr_matrix)")
    phase("b_linear", "linear solve (spsolve)")
    phase("b_rest", "the rest (Python loop, norms)")
    phase("b_full", "full Newton iteration")
    t.add("b_dq", "max |q_scipy - q_snes|", [f"{x['b_dq']:.1e}" if x else None for x in r],
          [x["b_dq"] if x else None for x in r])
    t.add("lin_diff", "max |dq_scipy - dq_petsc| / max |dq|",
          [f"{x['lin_diff']:.1e}" if x and "lin_diff" in x else None for x in r],
          [x.get("lin_diff") if x else None for x in r])
    t.rule()
    ratio("full", "b_full", "ratio ncdtruss / baseline: full iteration")
    ratio("linear", "b_linear", "                           linear solve")
    ratio("assembly", "b_assembly", "                           assembly")
    return t


def increment_table(sizes, stats, cycles):
    t = Table("increment", sizes)
    st = [stats.get(n) if stats.get(n) and stats[n]["incs"] else None for n in sizes]

    def stat(fn):
        """(median, mean) of fn(increment) over the increments of each size."""
        out = []
        for s in st:
            v = np.array([fn(i) for i in s["incs"]], float) if s else np.zeros(0)
            v = v[np.isfinite(v)]
            out.append((float(np.median(v)), float(v.mean()), len(v)) if len(v) else None)
        return out

    def row(key, label, fn, fmt=fmt_ms, scale=ms):
        mm = stat(fn)
        t.add(key, label, [None if m is None else fmt(m[0]) if m[2] == 1 else f"{fmt(m[0])} ({fmt(m[1])})"
                           for m in mm],
              [None if m is None else scale(m[0]) for m in mm],
              more=[(key + "_mean", [None if m is None else scale(m[1]) for m in mm])])

    def count(v):
        return f"{v:.3g}"

    def isolated(key, label, part, name):
        t.add(key, label, [fmt_ms(s[part][name]) if s else None for s in st],
              [ms(s[part][name]) if s else None for s in st])

    t.add("increments", "increments measured", [len(s["incs"]) if s else None for s in st])
    t.add("dload", "load step per increment (sigma22, c0/ax)", [f"{s['incs'][0]['dload']:.3g}" if s else None
                                                               for s in st],
          [s["incs"][0]["dload"] if s else None for s in st])
    t.add("linear_solver", "linear solver (auto)", [SOLVER_NAMES.get(stats[n]["kind"]) if n in stats else None
                                                    for n in sizes], [stats.get(n, {}).get("kind") for n in sizes])
    row("newton_its", "Newton iterations per increment", lambda i: i["its"], count, float)
    row("ksp_per_it", "Krylov its per Newton it", lambda i: i["ksp_its"] / max(i["its"], 1), count, float)
    row("topologies", "topologies built per increment", lambda i: i["topologies"], count, float)
    t.rule()
    row("wall_ms", "increment wall time", lambda i: i["wall"])
    row("solve_ms", "  Newton solves (try_solve, excl. setup)", lambda i: i["solve"])
    row("callbacks_ms", "    SNES callbacks: kernels + assembly", lambda i: i["callbacks"])
    row("linear_ms", "    linear solve: PCSetUp + KSPSolve", lambda i: i["linear"])
    row("pcsetup_ms", "      of which PCSetUp (LU factor / AMG setup)", lambda i: i["pcsetup"])
    row("solve_rest_ms", "    rest of the solves (SNES, pack, ...)", lambda i: i["solve"] - i["callbacks"]
        - i["linear"])
    row("setup_ms", "  topology setup: Equilibrium()", lambda i: i["setup"])
    row("rules_ms", "  attach-detach rules (apply_rules)", lambda i: i["rules"])
    row("update_ms", "    attach_detach.update", lambda i: i["update"])
    row("search_ms", "      Verlet list pairs_within (+rebuilds)", lambda i: i["search"])
    row("record_ms", "  record (Runner.record)", lambda i: i["record"])
    row("other_ms", "  other (halvings, scheme bookkeeping)", lambda i: i["wall"] - i["solve"] - i["setup"]
        - i["rules"] - i["record"])
    row("per_it_ms", "Newton solve / its (increments with its > 0)",
        lambda i: i["solve"] / i["its"] if i["its"] else np.nan)
    t.add("rebuilds", "Verlet rebuilds / calls (all increments)",
          [f"{sum(i['rebuilds'] for i in s['incs'])} / {sum(i['searches'] for i in s['incs'])}" if s else None
           for s in st],
          [f"{sum(i['rebuilds'] for i in s['incs'])}/{sum(i['searches'] for i in s['incs'])}" if s else None
           for s in st])
    t.rule()
    t.add("isolated", "isolated, per call, on the last state:", ["" for _ in st])
    isolated("tree_ms", "  neighbour search: k-d tree pairs_within(R)", "search", "tree")
    isolated("verlet_ms", "  neighbour search: Verlet list, no rebuild", "search", "verlet")
    isolated("rebuild_ms", "  Verlet rebuild (k-d tree at R + skin)", "search", "rebuild")
    isolated("records_ms", "  output: write_records of one state", "output", "records")
    isolated("vtu_ms", "  output: one VTU state (frame + file)", "output", "vtu")
    t.add("vtu_mb", "    VTU file size (MB)", [f"{s['output']['vtu_mb']:.3g}" if s else None for s in st],
          [s["output"]["vtu_mb"] if s else None for s in st])
    with_out = [float(np.median([i["wall"] for i in s["incs"]])) + s["output"]["records"] + s["output"]["vtu"]
                if s else None for s in st]
    t.add("with_output_ms", "increment (median) + records + VTU state", [fmt_ms(v) for v in with_out],
          [ms(v) for v in with_out])
    t.add("rss_gb", "peak RSS of the process so far (GB)", [f"{s['rss']:.2f}" if s else None for s in st],
          [s["rss"] if s else None for s in st])
    if any(n <= LARGE and n >= 100 and cycles.get(n) and cycles[n]["reduced"] for n in sizes):
        t.notes.append(f"* 100 x 100: the shortened cycle's increments are {100 // REDUCED_INCREMENTS} default "
                       "increments of load each (more Newton its and events per increment than the default's).")
    t.notes.append("* the callbacks and the linear solve are PETSc's event totals per increment; the linear solve "
                   "includes the symbolic LU (or GAMG setup) of new topologies.")
    t.notes.append("* output is not part of an increment in a run (records are flushed every output.flush_seconds, "
                   "the series written per state only with output.write); it is timed on its own.")
    return t


def cycle_table(sizes, cycles, checks):
    t = Table("cycle", sizes)
    c = [cycles.get(n) for n in sizes]

    def share(key, label):
        t.add(key + "_s", label, [f"{x[key]:8.2f} s {100 * x[key] / x['wall']:4.0f}%" if x else None for x in c],
              [x[key] if x else None for x in c])

    t.add("increments", "load.increments per branch", [x["increments"] if x else None for x in c])
    t.add("wall_s", "wall time (s)", [f"{x['wall']:.2f} s" if x else None for x in c],
          [x["wall"] if x else None for x in c])
    t.add("its_topologies", "Newton iterations / topologies built",
          [f"{x['its']} / {x['topo']}" if x else None for x in c], [f"{x['its']}/{x['topo']}" if x else None
                                                                   for x in c])
    share("lu_num", "LU numeric factor + solve (share)")
    share("lu_sym", "LU symbolic + ordering (share)")
    share("callbacks", "SNES callbacks: kernels+assembly (share)")
    share("other", "everything else (share)")
    t.add("lu_mean_ms", "mean LU factorization: cycle / t = 0",
          [f"{1e3 * x['lu_num_mean']:.3g} / {1e3 * checks[n]['lu_num_mean']:.3g} ms" if x else None
           for n, x in zip(sizes, c)],
          [f"{1e3 * x['lu_num_mean']:.4g}/{1e3 * checks[n]['lu_num_mean']:.4g}" if x else None
           for n, x in zip(sizes, c)])
    if any(x and x["reduced"] for x in c):
        t.notes.append(f"* 100 x 100 cycle run with load.increments = {REDUCED_INCREMENTS} instead of 100 (the full "
                       "one takes far longer than ~3 min; --full-cycle runs it); wall time as measured, not rescaled.")
    t.notes.append("* all LU of the cycle, incl. the moduli and descent solves; 'everything else' = SNES internals, "
                   "Equilibrium() setup, attach/detach rules, records.")
    for n, x in zip(sizes, c):
        if x and x["outcome"] != "completed":
            t.notes.append(f"* note: the {n} x {n} cycle ended with outcome {x['outcome']!r}")
    return t


def parse_sizes(text):
    try:
        sizes = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise SystemExit(f"--sizes {text!r}: expected comma-separated integers, e.g. 10,100,1000")
    if not sizes or min(sizes) < 4:
        raise SystemExit(f"--sizes {text!r}: every size must be >= 4 (R < L/2)")
    return sizes


def main(argv=None):
    ap = argparse.ArgumentParser(
        description="Median cost of one ncdtruss Newton iteration and of one load increment, split by phase "
                    "(neighbour search, element kernels, assembly, linear solve, attach-detach update, record, "
                    "output), its floor ratio and a scipy.sparse + spsolve baseline, at 10 x 10, 100 x 100 and "
                    "1000 x 1000 specimens, lambda = 0.5.")
    ap.add_argument("--sizes", default=DEFAULT_SIZES,
                    help=f"comma-separated specimen sizes n (n x n particles; default {DEFAULT_SIZES}; sizes above "
                         f"{LARGE} time one increment, each piece once: 1000 takes ~4-5 min and ~6 GB)")
    ap.add_argument("--quick", action="store_true",
                    help="10 x 10 only, fewer repetitions (a few seconds); overrides --sizes")
    ap.add_argument("--full-cycle", action="store_true",
                    help=f"run the 100 x 100 default cycle with the default 100 increments per branch "
                         f"(long) instead of {REDUCED_INCREMENTS}")
    ap.add_argument("--no-cycle", action="store_true",
                    help="skip the default cycles (and so the increment table) at sizes <= 100")
    ap.add_argument("--baseline-large", action="store_true",
                    help=f"also run the scipy baseline above {LARGE} x {LARGE} (SuperLU: long, many GB)")
    ap.add_argument("--csv", metavar="DIR", help="also write each table to DIR/<table>.csv")
    args = ap.parse_args(argv)

    t_start = perf()
    sizes = [10] if args.quick else parse_sizes(args.sizes)
    small = [n for n in sizes if n <= LARGE]
    results, cases = {}, {}
    for n in small:
        progress(f"{n} x {n}: timing one Newton iteration's phases ...")
        cases[n] = Case(n)
        results[n] = measure(cases[n], *plan(n, args.quick))

    # PETSc's logging from here on (once on, it cannot be switched off): the cross-check
    # of the LU time inside SNES, the split of the cycles' wall time, the increments
    get_petsc().Log.begin()
    checks = {n: petsc_log_check(c, 20 if n <= 10 else 3) for n, c in cases.items()}
    for c in cases.values():
        c.eq.destroy()
    del cases

    cycles, stats = {}, {}
    for n in small:
        if args.no_cycle:
            continue
        cfg = make_config(n)
        reduced = n >= 100 and not args.full_cycle
        if reduced:
            cfg.load.increments = REDUCED_INCREMENTS
        progress(f"{n} x {n}: default cycle (load.increments = {cfg.load.increments}) ...")
        cycles[n], runner = run_cycle(cfg)
        cycles[n]["reduced"] = reduced
        progress(f"{n} x {n}: neighbour search and output on the last state ...")
        stats[n] = increment_stats(runner, plan(n, args.quick)[0])
        stats[n]["kind"] = results[n]["kind"]
    for n in sizes:
        if n > LARGE:
            results[n], stats[n] = measure_large(n, args.baseline_large)
            stats[n]["kind"] = results[n]["kind"]

    tables = [newton_table(sizes, results, checks), floor_table(sizes, results),
              baseline_table(sizes, results), increment_table(sizes, stats, cycles),
              cycle_table(sizes, cycles, checks)]
    for t in tables:
        t.show()
    if args.csv:
        paths = [t.write_csv(args.csv) for t in tables]
        print(f"\nCSV: {', '.join(paths)}")
    print(f"\ntotal wall time of this benchmark: {perf() - t_start:.1f} s (peak RSS {peak_rss_gb():.2f} GB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
