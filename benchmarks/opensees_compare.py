#!/usr/bin/env python
"""The same network, one elastic increment, in ncdtruss and in OpenSees: time ratio.

Issue "One specimen of any size", the mid-size comparison: 100 x 100 and 200 x 200
networks, one thread each, back to back; goal >= 3x OpenSees's Newton solve.

The network
    ``ncdtruss.generate(n, n, 0.5, seed)`` and ``ncdtruss.initial_bonds(positions,
    period0, interaction_radius(1.1, 1, 1))`` (bond i -- image of j at x_j + s L, rest
    length d0 = d), built once here and handed to both codes as a .npz file.

The problem (why strain control, and how the free period is modelled in OpenSees)
    ncdtruss's period L is an unknown of every solve (macro sigma11 = 0, docs/model.md §6), and
    the public interface (``Config``, ``run``) cannot fix it; a fixed period in OpenSees
    alone would be a different problem (dL/L0 = 3.3e-4 at eps22 = -1e-3: positions off by
    up to ~0.07 ax at 200^2). So OpenSees gets L as an unknown too, through a *stitching
    node* P (ndf 1) whose one DOF is the period change dL: the image of a seam particle J
    at x_J + L is a ghost node G with u_G = u_J + dL e1. openseespy has no multi-node MP
    constraint, corotTruss needs the same ndf at both ends, and under the Lagrange handler
    an MP constraint must constrain every DOF of its constrained node, so the relation is a
    chain of exact linear constraints, per ghosted particle J:

        M (ndf 3, at G + (0, 1)), free         equalDOF(M, J, 1, 2):   u_J = u_M
        Q (ndf 3, at G)   rigidLink beam M->Q:  u_Qx = u_Mx - theta_M (y_Q - y_M) = u_Mx + theta_M
        G (ndf 2, at (x_J + L0, y_J))           equalDOF(Q, G, 1, 2):  u_G = u_Q (the seam truss's end)
        P (ndf 1, at (L0, 0))                   equalDOF_Mixed(M, P, 1, 3, 1): u_P = theta_M

    so u_Gx = u_Jx + u_P, u_Gy = u_Jy with u_P = dL (the rigid link's small-rotation
    matrix is exact here: the relation is linear). P carries no load, so its equation is
    sum f n_x s = 0 over the seam bonds, ncdtruss's L row: the two problems are the same
    problem, and the script checks that the two answers agree. Every seam bond is drawn
    from its particle near x = L to the ghost of its particle near x = 0, so there is one
    ghost (with its M, Q) per left-edge particle with a seam bond (~1 per row): 16 extra
    OpenSees unknowns each (8 DOFs, 8 multipliers). With the multipliers of the fixed
    DOFs, OpenSees's system is 21 818 equations at 100^2 against ncdtruss's 19 800
    unknowns (+10 %), 83 618 against 79 600 at 200^2 (+5 %); the table prints both. The
    handler is Lagrange (``--os-handler``; in openseespy 3.7 the Transformation handler
    loses the x displacement of an equalDOF ghost of a node fixed only in y after the first
    step, and its analyze fails on this chain, as does Penalty's: measured); under Lagrange the fixed DOFs
    are multipliers too and the matrix is indefinite, so the symmetric positive definite
    systems (ProfileSPD, SparseSYM) cannot be used.

    Loading is ncdtruss's strain control (``load.control = "strain"``, targets [0, eps],
    one increment, scheme ``staggered``): the top row moves rigidly in y by
    H0 (exp(eps) - 1) (H0 = mean top y - mean bottom y), free in x; the bottom row has
    u_y = 0, the bottom-left particle u_x = 0 too, L free. OpenSees gets the same
    displacement as an ``sp`` in a load pattern (LoadControl 1.0) and the same fixes.
    Strain control is chosen because both codes then solve a problem stated
    independently of the other's answer: under stress control (ncdtruss's default) the
    load F = sigma L depends on the unknown L, which OpenSees cannot express; the
    ``--control stress`` variant gives OpenSees the dead load F = sigma L* with L* the
    period ncdtruss converged to (the same equilibrium, but OpenSees is handed part of the
    answer; ncdtruss's Jacobian is then non-symmetric).

    Bonds are ``corotTruss`` elements. The force law f = c0 (d - d0)/d0 is reproduced
    exactly with an ``InitStrainMaterial`` around an Elastic(c0) material, area Lo/d0
    and initial strain 1 - d0/Lo (Lo = OpenSees's own node distance, d0 = ncdtruss's);
    ``--os-material elastic`` uses area 1 and one Elastic material for all bonds (then
    d0 = Lo, equal to ncdtruss's d0 up to the last bit). Particles ncdtruss takes out
    of the solve (rattlers, floating clusters: none at the default seeds) and their
    bonds are left out of the OpenSees model too (from ``ncdtruss.dofs.build_dofmap``
    when it is importable; otherwise the run checks that there are none).

    The script checks that both codes converge to the same state: max |x_ncd - x_os|
    and |L_ncd - L_os|, relative to L0, must be <= ``--agree-tol`` (1e-10) for every
    pair of runs, else it exits 1. Measured: max |dx| <= 1.4e-13 ax and |dL| <= 4e-15 ax
    at 30^2, 100^2 and 200^2 (<= 6e-16 of L0; both Newton solves end at the rounding floor).

Timing (one thread each: OMP_NUM_THREADS = OPENBLAS_NUM_THREADS = MKL_NUM_THREADS = 1
for both, forced; OpenSees reports ``getNumThreads()``, printed)
    ncdtruss: PETSc's log event SNESSolve (time of the solves, Python callbacks,
    assembly and linear solves included) read by a run observer at state 0 (the t = 0
    equilibrium at zero load) and at state 1 (the loaded increment); the difference is
    the loaded increment's Newton solve only (one SNESSolve call, checked). Under strain
    control that solve is the first on its topology: for lu/mumps it includes the
    symbolic factorization, for gamg the AMG set-up. Each configuration runs in its own
    subprocess (PETSc options set by one do not leak into another), after an untimed
    warm-up run on a 10 x 10 specimen.
    OpenSees: ``analyze(1)`` with ``algorithm Newton``, ``test NormUnbalance`` at the
    same absolute tolerance as ncdtruss's SNES (c0 max(1e-12, 2 eps sqrt(ndof)
    extent/mean d0)), ``integrator LoadControl 1``, ``analysis Static``, ``numberer
    RCM``, timed with perf_counter around the call, after the model is built, two ways:
      cold  the first analyze(1) of a freshly built model, straight to the load: it
            includes OpenSees's analysis set-up (DOF numbering, graph, allocation,
            symbolic factorization) as well as the Newton iterations;
      warm  the loaded analyze(1) after an analyze(1) at zero load (a Path series 0, 0,
            1): set-up and symbolic factorization done, like ncdtruss's topology set-up
            that the SNESSolve event leaves out. The warm time is the conservative one
            for the goal (ncdtruss's lu/mumps increment still pays its symbolic
            factorization).
    Each cell is the median of ``--repeats`` (>= 3) runs; the ratio is OpenSees median /
    ncdtruss median. Both Newton solves start from the stress-free state, but not from the
    same iterate under strain control: ncdtruss moves the top row to its prescribed y
    and iterates from there (the top row's bonds then start at ~eps H0 / ay strain), while
    OpenSees's Lagrange sp enters the first linearized solve; measured 4 (100^2) and 5
    (200^2) ncdtruss iterations against OpenSees's 3 (3 and 3 under ``--control
    stress``). The s/it column (time per Newton iteration) shows the cost per linear
    solve apart from that.

The OpenSees side runs in a virtual environment the script makes (``--venv``, default
output/bench/opensees-venv: ``python -m venv`` + ``pip install "openseespy==3.7.*"
numpy``), through a subprocess of this same file (which needs only numpy there). If
openseespy cannot be installed or imported, the script says so, prints the ncdtruss
side alone and exits 0.

    .venv/bin/python benchmarks/opensees_compare.py                   # 100^2 and 200^2
    .venv/bin/python benchmarks/opensees_compare.py --quick           # 30^2
    .venv/bin/python benchmarks/opensees_compare.py --sizes 100 --configs lu,gamg \\
        --os-systems Mumps --repeats 5 --csv output/bench/opensees.csv

Run time: the default (100^2 and 200^2, 4 + 3 configurations, 3 repeats) 5-9 min on the
shared 2-core machine, ``--quick`` ~10 s (the first call also makes the venv, ~1 min).
The machine is shared: numbers are noisy unless it is otherwise idle; the "other"
column (cores kept busy by other processes during the timed part) tells.
"""
from __future__ import annotations

import os

# one thread for both codes, whatever the caller's environment says (set before numpy)
_FORCED = {}
for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_THREAD_LIMIT"):
    if os.environ.get(_k) != "1":
        _FORCED[_k] = os.environ.get(_k)
    os.environ[_k] = "1"

import argparse  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
OPENSEES_REQ = "openseespy==3.7.*"
DISORDER = 0.5
CONNECTIVITY = 1.1
SIZES = (100, 200)
QUICK_SIZES = (30,)
CONFIGS = ("lu", "mumps", "gamg", "auto")
OS_SYSTEMS = ("Mumps", "UmfPack", "SparseGeneral")
LOADS = {"strain": -1e-3, "stress": -1.5e-3}
CLK_TCK = os.sysconf("SC_CLK_TCK")
perf = time.perf_counter


# ----------------------------------------------------------------------------------------
# helpers shared by every process (numpy only)
# ----------------------------------------------------------------------------------------
def newton_atol(positions, d0, ndof, c0=1.0):
    """ncdtruss's absolute SNES tolerance (solver.py): c0 max(1e-12, rounding floor)."""
    extent = float(np.abs(positions).max())
    rounding = 2.0 * np.finfo(float).eps * math.sqrt(max(ndof, 1)) * extent / float(np.mean(d0))
    return c0 * max(1e-12, rounding)


def busy_cpu_s():
    """CPU seconds the whole machine has been busy since boot (all processes)."""
    with open("/proc/stat") as fh:
        f = [int(x) for x in fh.readline().split()[1:]]
    return (sum(f[:8]) - f[3] - f[4]) / CLK_TCK


def median(xs):
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


# ----------------------------------------------------------------------------------------
# the network (project venv: needs ncdtruss)
# ----------------------------------------------------------------------------------------
def build_network(n, seed, control, load, path):
    import ncdtruss

    sp = ncdtruss.generate(n, n, DISORDER, seed)
    radius = ncdtruss.interaction_radius(CONNECTIVITY, sp.ax, sp.ay)
    b = ncdtruss.initial_bonds(sp.positions, sp.period0, radius)
    x = sp.positions
    h0 = float(x[sp.top, 1].mean() - x[sp.bottom, 1].mean())
    active = np.ones(sp.n, bool)
    active_bonds = np.ones(len(b), bool)
    fix_x = np.array([sp.bottom_left])
    source = "assumed (ncdtruss.dofs not importable): all particles active, bottom-left fixed in x"
    ndof = 2 * sp.n + 1 - len(sp.bottom) - 1 - (len(sp.top) if control == "strain" else 0)
    try:  # which particles ncdtruss keeps in the solve (internal; the redesign may move it)
        from ncdtruss.dofs import build_dofmap

        dm = build_dofmap(sp, x, sp.period0, b, c0=1.0, control=control)
        active, active_bonds = dm.active.copy(), dm.active_bonds.copy()
        fix_x = np.flatnonzero(active & (dm.gdof[:, 0] < 0))
        ndof = int(dm.ndof)
        source = "ncdtruss.dofs.build_dofmap"
    except Exception:  # pragma: no cover
        pass
    np.savez(path, positions=x, cell=sp.cell, nx=sp.nx, ny=sp.ny, ax=sp.ax, ay=sp.ay,
             i=b.i, j=b.j, shift=b.shift, d0=b.d0, period0=sp.period0,
             bottom=sp.bottom, top=sp.top, fix_x=fix_x, active=active, active_bonds=active_bonds,
             h0=h0, control=control, load=load, dy_top=h0 * math.expm1(load) if control == "strain" else 0.0,
             c0=1.0, seed=seed, ndof=ndof)
    return {"particles": sp.n, "bonds": len(b), "seam_bonds": int((b.shift != 0).sum()),
            "rattlers": int((~active).sum()), "active_source": source}


# ----------------------------------------------------------------------------------------
# ncdtruss child (project venv)
# ----------------------------------------------------------------------------------------
def ncd_config(nx, ny, control, load, linear, increments=1):
    import ncdtruss

    cfg = ncdtruss.Config()
    cfg.specimen.nx, cfg.specimen.ny = int(nx), int(ny)
    cfg.specimen.disorder = DISORDER
    cfg.specimen.connectivity = CONNECTIVITY
    cfg.load.control = control
    cfg.load.targets = [0.0, float(load)]
    cfg.load.increments = int(increments)
    cfg.scheme.name = "staggered"  # one solve per increment, whatever the update finds
    cfg.solver.linear = linear
    return cfg


def child_ncd(args):
    import ncdtruss
    from ncdtruss import init_petsc

    PETSc = init_petsc([])
    PETSc.Log.begin()
    events = {name: PETSc.Log.Event(name) for name in ("SNESSolve", "KSPSolve", "PCSetUp", "SNESFunctionEval",
                                                         "SNESJacobianEval", "MatLUFactorSym", "MatCholFctrSym")}
    net = dict(np.load(args.net))
    control, load = str(net["control"]), float(net["load"])

    def perf_info():
        return {k: dict(e.getPerfInfo()) for k, e in events.items()}

    class Snap:
        """Observer: PETSc's event totals right after each recorded state (only the public
        observer protocol, ``on_state(run, row)``, and the row's columns are used)."""

        def __init__(self):
            self.states = []

        def on_state(self, run, row):
            info = perf_info()  # first: nothing else between the solve and the snapshot
            self.states.append({"perf": info, "its": int(row["newton_its"]), "rattlers": int(row["rattlers"]),
                                "bonds": int(row["bonds"]), "L": float(row["L"]),
                                "sigma22": float(row["sigma22"]), "F": float(row["F"])})

    # untimed warm-up (imports, PETSc and solver libraries, numpy's first calls)
    wcfg = ncd_config(10, 10, control, load, args.linear, args.increments)
    ncdtruss.run(wcfg, specimen=ncdtruss.generate(10, 10, DISORDER, 1))

    # the network's own bonds, frozen (as OpenSees's elements are): R tiny, so that no pair
    # attaches as the specimen deforms, and S = 1, so that no bond detaches
    from ncdtruss.bonds import Bonds

    bonds = Bonds(net["i"], net["j"], net["shift"], net["d0"])
    sp = ncdtruss.Specimen(net["positions"], net["cell"], int(net["nx"]), int(net["ny"]),
                           float(net["ax"]), float(net["ay"]), bonds=bonds)
    cfg = ncd_config(sp.nx, sp.ny, control, load, args.linear, args.increments)
    cfg.specimen.connectivity = 1e-3
    cfg.material.detach_strain = 1.0
    out = {"snes": [], "linear": [], "callbacks": [], "symbolic": [], "calls": [], "its": [], "run": [], "other": []}
    x = period = None
    for rep in range(args.repeats):
        snap = Snap()
        b0, t0 = busy_cpu_s(), perf()
        c0 = time.process_time()
        res = ncdtruss.run(cfg, specimen=sp, observers=[snap])
        wall = perf() - t0
        own = time.process_time() - c0
        out["other"].append(max(0.0, (busy_cpu_s() - b0 - own) / wall))
        if res.outcome != "completed" or len(snap.states) != args.increments + 1:
            raise SystemExit(f"ncdtruss run ended {res.outcome}: {res.summary.get('reason')} after "
                             f"{len(snap.states)} states ({args.increments + 1} expected: no events)")
        s0, s1 = snap.states[0], snap.states[-1]
        if s0["bonds"] != len(net["i"]):
            raise SystemExit(f"ncdtruss built {s0['bonds']} bonds from the network's positions, the network "
                             f"file has {len(net['i'])}")
        if s1["rattlers"] != int((~net["active"]).sum()):
            raise SystemExit(f"ncdtruss has {s1['rattlers']} particles out of the solve, the network file "
                             f"{int((~net['active']).sum())}: the OpenSees model would differ")
        # the run's final state is the loaded equilibrium: scheme staggered, one increment, and
        # the update after it holds the positions
        if float(res.period) != s1["L"]:
            raise SystemExit("the run's final period is not the loaded equilibrium's")
        d = {k: s1["perf"][k]["time"] - s0["perf"][k]["time"] for k in events}
        calls = s1["perf"]["SNESSolve"]["count"] - s0["perf"]["SNESSolve"]["count"]
        out["snes"].append(d["SNESSolve"])
        out["linear"].append(d["PCSetUp"] + d["KSPSolve"])  # factorization / AMG set-up + solves
        out["callbacks"].append(d["SNESFunctionEval"] + d["SNESJacobianEval"])  # residual, Jacobian
        out["symbolic"].append(d["MatLUFactorSym"] + d["MatCholFctrSym"])       # (0 under gamg)
        out["calls"].append(calls)
        out["its"].append(sum(s["its"] for s in snap.states[1:]))
        out["run"].append(wall)
        x, period, sigma, force = np.array(res.positions), float(res.period), s1["sigma22"], s1["F"]
    np.savez(args.out, x=x, period=period, sigma22=sigma, F=force,
             **{k: np.array(v, float) for k, v in out.items()})
    return 0


# ----------------------------------------------------------------------------------------
# OpenSees child (OpenSees venv: numpy + openseespy only)
# ----------------------------------------------------------------------------------------
def os_seam_layout(net):
    """Every seam bond as (right particle, left particle) with the left one's image at
    x + L, the left particles needing a ghost, and the inner bonds."""
    i, j, s = net["i"], net["j"], net["shift"]
    ab = net["active_bonds"].astype(bool)
    inner = ab & (s == 0)
    plus = ab & (s == 1)    # i -- image of j at x_j + L: right = i, left = j
    minus = ab & (s == -1)  # i -- image of j at x_j - L == j -- image of i at x_i + L
    right = np.concatenate([i[plus], j[minus]])
    left = np.concatenate([j[plus], i[minus]])
    d0 = np.concatenate([net["d0"][plus], net["d0"][minus]])
    ghosts = np.unique(left)
    return inner, right, left, d0, ghosts


def os_build(ops, net, system, material, test, zero_step, fixed_load=None, handler="Lagrange", increments=1):
    """Build the model (see the module docstring) and the analysis; returns tags."""
    x = net["positions"]
    n = len(x)
    L0 = float(net["period0"])
    c0 = float(net["c0"])
    active = net["active"].astype(bool)
    inner, right, left, sd0, ghosts = os_seam_layout(net)
    ops.wipe()
    ops.model("basic", "-ndm", 2, "-ndf", 2)
    tag = lambda k: int(k) + 1  # noqa: E731  particle k -> node k + 1
    for k in np.flatnonzero(active):
        ops.node(tag(k), float(x[k, 0]), float(x[k, 1]))
    P = n + 1
    ops.node(P, L0, 0.0, "-ndf", 1)  # its one DOF is the period change dL
    gtag = {}
    for m, k in enumerate(ghosts):
        G, Q, M = n + 2 + 3 * m, n + 3 + 3 * m, n + 4 + 3 * m
        gx, gy = float(x[k, 0]) + L0, float(x[k, 1])
        ops.node(M, gx, gy + 1.0, "-ndf", 3)
        ops.node(Q, gx, gy, "-ndf", 3)
        ops.node(G, gx, gy)
        ops.equalDOF(M, tag(k), 1, 2)          # the particle moves with M
        ops.rigidLink("beam", M, Q)             # u_Qx = u_Mx - theta_M (y_Q - y_M) = u_Mx + theta_M
        ops.equalDOF(Q, G, 1, 2)                # the ghost, the seam truss's end
        ops.equalDOF_Mixed(M, P, 1, 3, 1)       # theta_M = dL
        gtag[int(k)] = G
    # boundary conditions
    fixx = set(int(k) for k in net["fix_x"])
    for k in net["bottom"]:
        if active[k]:
            ops.fix(tag(k), 1 if int(k) in fixx else 0, 1)
    for k in fixx - set(int(v) for v in net["bottom"]):
        ops.fix(tag(k), 1, 0)
    # bonds
    ends = [(tag(a), tag(b), d) for a, b, d in zip(net["i"][inner], net["j"][inner], net["d0"][inner])]
    ends += [(tag(a), gtag[int(b)], d) for a, b, d in zip(right, left, sd0)]
    ops.uniaxialMaterial("Elastic", 1, c0)
    coords = {}
    for e, (a, b, d0) in enumerate(ends, start=1):
        if material == "elastic":
            ops.element("corotTruss", e, a, b, 1.0, 1)
            continue
        ca = coords.get(a) or coords.setdefault(a, ops.nodeCoord(a))
        cb = coords.get(b) or coords.setdefault(b, ops.nodeCoord(b))
        lo = math.sqrt((cb[0] - ca[0]) ** 2 + (cb[1] - ca[1]) ** 2)  # as CorotTruss computes Lo
        ops.uniaxialMaterial("InitStrainMaterial", 1 + e, 1, 1.0 - float(d0) / lo)
        ops.element("corotTruss", e, a, b, lo / float(d0), 1 + e)
    # load
    if zero_step:
        ops.timeSeries("Path", 1, "-time", 0.0, 1.0, 2.0, "-values", 0.0, 0.0, 1.0)
    else:
        ops.timeSeries("Linear", 1)
    ops.pattern("Plain", 1, 1)
    top = [int(k) for k in net["top"] if active[k]]
    if str(net["control"]) == "strain":
        dy = float(net["dy_top"])
        for k in top:
            ops.sp(tag(k), 2, dy)
    else:
        fy = float(fixed_load) / len(top)
        for k in top:
            ops.load(tag(k), 0.0, fy)
    # analysis
    ops.constraints(handler)
    ops.numberer("RCM")
    ops.system(system)
    ndof_ncd = 2 * int(active.sum()) + 1
    tol = newton_atol(x, net["d0"], ndof_ncd, c0)
    if test == "unbalance":
        ops.test("NormUnbalance", tol, 50)
    else:
        ops.test("NormDispIncr", 1e-12, 50)
    ops.algorithm("Newton")
    ops.integrator("LoadControl", 1.0 / increments)
    ops.analysis("Static")
    return {"P": P, "tag": tag, "nelem": len(ends), "nghost": len(ghosts), "tol": tol}


def os_state(ops, net, tags):
    x = net["positions"].copy()
    tag = tags["tag"]
    for k in np.flatnonzero(net["active"].astype(bool)):
        u = ops.nodeDisp(tag(k))
        x[k, 0] += u[0]
        x[k, 1] += u[1]
    return x, float(net["period0"]) + ops.nodeDisp(tags["P"], 1)


def child_os(args):
    import openseespy.opensees as ops

    net = dict(np.load(args.net))
    fixed_load = args.fixed_load
    # untimed warm-up on a small model of the same kind
    small = dict(np.load(args.warmup)) if args.warmup else None
    if small is not None:
        os_build(ops, small, args.system, args.material, args.test, False, fixed_load_for(small, fixed_load, net),
                 args.handler)
        ops.analyze(1)
    out = {"cold": [], "warm": [], "zero": [], "build": [], "its_cold": [], "its_warm": [], "other": []}
    res = {}
    for rep in range(args.repeats):
        for mode in ("cold", "warm"):
            if mode not in args.modes:
                continue
            t0 = perf()
            tags = os_build(ops, net, args.system, args.material, args.test, mode == "warm", fixed_load,
                            args.handler, args.increments)
            out["build"].append(perf() - t0)
            if mode == "warm":
                t0 = perf()
                ok = ops.analyze(args.increments)
                out["zero"].append(perf() - t0)
                if ok != 0:
                    raise SystemExit(f"OpenSees {args.system}: analyze at zero load failed ({ok})")
            b0, c0 = busy_cpu_s(), time.process_time()
            its = 0
            t0 = perf()
            for _ in range(args.increments):   # one step at a time, to count every step's iterations
                ok = ops.analyze(1)
                its += ops.testIter()
                if ok != 0:
                    break
            dt = perf() - t0
            out["other"].append(max(0.0, (busy_cpu_s() - b0 - (time.process_time() - c0)) / dt))
            if ok != 0:
                raise SystemExit(f"OpenSees {args.system}: analyze failed ({ok})")
            out[mode].append(dt)
            out["its_" + mode].append(its)
            res[mode] = os_state(ops, net, tags)
            res["size"] = ops.systemSize()
            res["load_factor"] = ops.getLoadFactor(1)
    info = {"threads": ops.getNumThreads() if hasattr(ops, "getNumThreads") else None,
            "version": ops.version() if hasattr(ops, "version") else None,
            "system_size": res["size"], "elements": tags["nelem"], "ghosts": tags["nghost"], "tol": tags["tol"]}
    arrays = {k: np.array(v, float) for k, v in out.items()}
    for mode in ("cold", "warm"):
        if mode in res:
            arrays["x_" + mode], arrays["L_" + mode] = res[mode]
    np.savez(args.out, info=json.dumps(info), **arrays)
    ops.wipe()
    return 0


def fixed_load_for(small, fixed_load, net):
    """The warm-up model's dead load (stress control): the same stress on its period."""
    if fixed_load is None:
        return None
    return fixed_load * float(small["period0"]) / float(net["period0"])


# ----------------------------------------------------------------------------------------
# the parent
# ----------------------------------------------------------------------------------------
def ensure_venv(venv, log):
    """The OpenSees venv's python, or None (with the reason) when openseespy cannot be had."""
    py = os.path.join(venv, "bin", "python")
    probe = "import openseespy.opensees as o, numpy; print(o.version())"

    def works():
        if not os.path.exists(py):
            return None
        try:
            r = subprocess.run([py, "-c", probe], capture_output=True, text=True, timeout=120)
        except (OSError, subprocess.TimeoutExpired):
            return None
        v = r.stdout.strip().splitlines()
        return v[0] if r.returncode == 0 and v and v[0].startswith("3.7") else None

    v = works()
    if v:
        return py, v
    log(f"making the OpenSees venv {venv} (python -m venv; pip install '{OPENSEES_REQ}' numpy) ...")
    base = getattr(sys, "_base_executable", None) or sys.executable
    try:
        subprocess.run([base, "-m", "venv", "--clear", venv], check=True, capture_output=True, text=True,
                       timeout=300)
        r = subprocess.run([py, "-m", "pip", "install", "-q", "--disable-pip-version-check", "--timeout", "60", "--retries", "2", OPENSEES_REQ,
                            "numpy"], capture_output=True, text=True, timeout=900)
        if r.returncode != 0:
            return None, "pip install failed: " + " | ".join((r.stderr or r.stdout).strip().splitlines()[-3:])
    except subprocess.CalledProcessError as e:
        return None, f"python -m venv failed: {(e.stderr or '').strip()[-300:]}"
    except (OSError, subprocess.TimeoutExpired) as e:
        return None, f"{type(e).__name__}: {e}"
    v = works()
    return (py, v) if v else (None, "openseespy installed but does not import (or is not 3.7)")


def run_child(cmd, timeout):
    t0 = perf()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return False, f"timeout after {timeout} s"
    if r.returncode != 0:
        tail = (r.stderr.strip() or r.stdout.strip()).splitlines()[-4:]
        return False, f"exit {r.returncode}: " + " | ".join(tail)[-400:]
    return True, perf() - t0


def per_it(row):
    """Median time per Newton iteration (linear solve) of a table row."""
    t, its = row.get("median_s"), row.get("its")
    return t / its if t is not None and its else None


def fmt(v, spec=".3f", na="-"):
    return na if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default=None, help="comma list of n (n x n particles); default 100,200")
    ap.add_argument("--quick", action="store_true", help="30 x 30 only")
    ap.add_argument("--repeats", type=int, default=3, help="runs per cell (median); >= 3")
    ap.add_argument("--configs", default=",".join(CONFIGS), help="ncdtruss solver.linear values")
    ap.add_argument("--os-systems", default=",".join(OS_SYSTEMS), help="OpenSees systems (Lagrange: not SPD)")
    ap.add_argument("--os-material", choices=("initstrain", "elastic"), default="initstrain")
    ap.add_argument("--os-handler", default="Lagrange", help="OpenSees constraint handler (Lagrange: see above)")
    ap.add_argument("--os-test", choices=("unbalance", "dispincr"), default="unbalance",
                    help="OpenSees convergence test: NormUnbalance at ncdtruss's atol, or NormDispIncr 1e-12")
    ap.add_argument("--os-modes", default="cold,warm", help="cold, warm or both (see the docstring)")
    ap.add_argument("--control", choices=("strain", "stress"), default="strain")
    ap.add_argument("--load", type=float, default=None, help="eps22 (strain) or sigma22 (stress) target; "
                    "default -1e-3 / -1.5e-3")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--increments", type=int, default=1,
                    help="load increments to the target (both codes; > 1: ncdtruss keeps its factorization "
                         "across them, OpenSees's Newton refactors at every iteration)")
    ap.add_argument("--agree-tol", type=float, default=1e-10, help="max position / L difference, relative to L0")
    ap.add_argument("--venv", default=os.path.join(ROOT, "output", "bench", "opensees-venv"))
    ap.add_argument("--workdir", default=os.path.join(ROOT, "output", "bench", "opensees-compare"))
    ap.add_argument("--csv", default=None, help="write the timings here (and the ratios to <stem>.ratios.csv)")
    ap.add_argument("--timeout", type=float, default=1800.0, help="per child process, s")
    # children
    ap.add_argument("--child", choices=("ncd", "os"), help=argparse.SUPPRESS)
    ap.add_argument("--net", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--linear", help=argparse.SUPPRESS)
    ap.add_argument("--system", help=argparse.SUPPRESS)
    ap.add_argument("--material", help=argparse.SUPPRESS)
    ap.add_argument("--handler", default="Lagrange", help=argparse.SUPPRESS)
    ap.add_argument("--test", help=argparse.SUPPRESS)
    ap.add_argument("--modes", help=argparse.SUPPRESS)
    ap.add_argument("--warmup", help=argparse.SUPPRESS)
    ap.add_argument("--fixed-load", type=float, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child == "ncd":
        return child_ncd(args)
    if args.child == "os":
        args.modes = args.modes.split(",")
        return child_os(args)

    if args.repeats < 3:
        ap.error("--repeats must be >= 3 (medians)")
    sizes = QUICK_SIZES if args.quick else tuple(int(s) for s in (args.sizes or ",".join(map(str, SIZES))).split(","))
    configs = [c for c in args.configs.split(",") if c]
    systems = [s for s in args.os_systems.split(",") if s]
    modes = [m for m in args.os_modes.split(",") if m in ("cold", "warm")]
    load = LOADS[args.control] if args.load is None else args.load
    os.makedirs(args.workdir, exist_ok=True)
    log = lambda s: print(s, flush=True)  # noqa: E731
    if args.increments > 1 and "warm" in modes:
        # openseespy 3.7: after the N zero-load steps of the warm variant, the N loaded ones end
        # 0.099 ax away from ncdtruss's and from the cold variant's equilibrium at 100^2 (the cold
        # one agrees to 1e-15): not investigated, so not timed; the cold variant's set-up is
        # spread over the N increments anyway
        log("  (several increments: OpenSees timed cold only)")
        modes = [m for m in modes if m != "warm"]
    t_all = perf()
    was = [f"{k} (was {v})" for k, v in _FORCED.items() if v is not None]
    if was:
        log("thread variables forced to 1 for both codes: " + ", ".join(was))
    py_os, why = ensure_venv(args.venv, log)
    if py_os is None:
        log(f"OpenSees side SKIPPED: openseespy ({OPENSEES_REQ}) cannot be installed or imported in {args.venv}: "
            f"{why}. Only ncdtruss is timed; no ratio.")
        systems = []
    else:
        log(f"OpenSees: openseespy {why} in {args.venv}")
    me = os.path.abspath(__file__)

    warm_net = os.path.join(args.workdir, "net_warmup.npz")
    build_network(10, 1, args.control, load, warm_net)
    rows, ratios, problems = [], [], []
    symbolic = {}       # (n, config): ncdtruss's symbolic factorization in the increment, median s
    for n in sizes:
        net_path = os.path.join(args.workdir, f"net_{n}.npz")
        meta = build_network(n, args.seed, args.control, load, net_path)
        net = dict(np.load(net_path))
        L0 = float(net["period0"])
        act = net["active"].astype(bool)
        log(f"\n{n} x {n}: {meta['particles']} particles, {meta['bonds']} bonds ({meta['seam_bonds']} across the "
            f"seam), {meta['rattlers']} out of the solve [{meta['active_source']}]; {args.control} control to "
            f"{load:g}, {args.increments} increment(s)")
        if args.os_handler != "Lagrange":
            log(f"  OpenSees constraint handler {args.os_handler} (not Lagrange: the agreement check decides)")
        ncd = {}
        for c in configs:
            out = os.path.join(args.workdir, f"ncd_{n}_{c}.npz")
            ok, info = run_child([sys.executable, me, "--child", "ncd", "--net", net_path, "--out", out,
                                  "--linear", c, "--repeats", str(args.repeats),
                                  "--increments", str(args.increments)], args.timeout)
            if not ok:
                log(f"  ncdtruss {c}: FAILED {info}")
                problems.append(f"{n}: ncdtruss {c} failed")
                rows.append(dict(n=n, code="ncdtruss", config=c, status="failed: " + info))
                continue
            r = dict(np.load(out))
            ncd[c] = r
            symbolic[(n, c)] = median(r["symbolic"].tolist())
            t = median(r["snes"].tolist())
            log(f"  ncdtruss {c:14s} SNESSolve {fmt(t)} s (runs {', '.join(fmt(v) for v in r['snes'])}), "
                f"its {int(np.median(r['its']))}, calls {int(np.median(r['calls']))}, of which linear "
                f"{fmt(median(r['linear'].tolist()))} s, callbacks {fmt(median(r['callbacks'].tolist()))} s")
            rows.append(dict(n=n, code="ncdtruss", config=c, mode="increment", increments=args.increments, median_s=t,
                             min_s=float(r["snes"].min()), max_s=float(r["snes"].max()),
                             times=";".join(f"{v:.4f}" for v in r["snes"]), its=int(np.median(r["its"])),
                             linear_s=median(r["linear"].tolist()), callbacks_s=median(r["callbacks"].tolist()),
                             run_s=median(r["run"].tolist()),
                             other=median(r["other"].tolist()), unknowns=int(net["ndof"]),
                             repeats=len(r["snes"]), status="ok" if int(np.max(r["calls"])) == args.increments else
                             f"{int(np.max(r['calls']))} SNESSolve calls in {args.increments} increments"))
        ref_name = next(iter(ncd), None)
        fixed_load = None
        if args.control == "stress" and ref_name is not None:
            fixed_load = float(ncd[ref_name]["F"])  # F = sigma L* (L* ncdtruss's period)
        osr = {}
        for s in systems:
            if args.control == "stress" and fixed_load is None:
                break
            out = os.path.join(args.workdir, f"os_{n}_{s}.npz")
            cmd = [py_os, me, "--child", "os", "--net", net_path, "--out", out, "--system", s, "--material",
                   args.os_material, "--handler", args.os_handler, "--test", args.os_test, "--modes", ",".join(modes), "--repeats",
                   str(args.repeats), "--warmup", warm_net, "--increments", str(args.increments)]
            if fixed_load is not None:
                cmd += ["--fixed-load", repr(fixed_load)]
            ok, info = run_child(cmd, args.timeout)
            if not ok:
                log(f"  OpenSees {s}: FAILED {info}")
                problems.append(f"{n}: OpenSees {s} failed")
                rows.append(dict(n=n, code="OpenSees", config=s, status="failed: " + info))
                continue
            r = dict(np.load(out))
            oi = json.loads(str(r["info"]))
            osr[s] = (r, oi)
            for m in modes:
                t = median(r[m].tolist())
                extra = f", zero-load step {fmt(median(r['zero'].tolist()))} s" if m == "warm" else ""
                log(f"  OpenSees {s:8s} {m:4s} analyze(1) {fmt(t)} s (runs {', '.join(fmt(v) for v in r[m])}), "
                    f"its {int(np.median(r['its_' + m]))}{extra}; system size {oi['system_size']}, "
                    f"threads {oi['threads']}")
                rows.append(dict(n=n, code="OpenSees", config=s, mode=m, median_s=t, min_s=float(r[m].min()),
                                 max_s=float(r[m].max()), times=";".join(f"{v:.4f}" for v in r[m]),
                                 its=int(np.median(r["its_" + m])), build_s=median(r["build"].tolist()),
                                 zero_s=median(r["zero"].tolist()) if m == "warm" else None,
                                 other=median(r["other"].tolist()), unknowns=oi["system_size"],
                                 repeats=len(r[m]), status="ok"))
        # agreement: every OpenSees state and every ncdtruss configuration against the first ncdtruss one
        states = [(f"ncdtruss {c}", r["x"], float(r["period"])) for c, r in ncd.items()]
        for s, (r, _) in osr.items():
            states += [(f"OpenSees {s} {m}", r["x_" + m], float(r["L_" + m])) for m in modes]
        agree = {}
        if len(states) > 1:
            _, xr, lr = states[0]
            u = float(np.abs(xr[act] - net["positions"][act]).max())
            for name, xs, ls in states:
                dx = float(np.abs(xs[act] - xr[act]).max())
                dl = abs(ls - lr)
                agree[name] = (dx, dl)
                bad = max(dx, dl) / L0 > args.agree_tol
                if bad:
                    problems.append(f"{n}: {name} differs from {states[0][0]} by {dx:.3g} ax in x, {dl:.3g} in L")
            log(f"  agreement with {states[0][0]} (L = {lr:.15g}, dL = {lr - L0:.6g}, max |u| = {u:.4g}): "
                + "; ".join(f"{k}: {v[0]:.1e} / {v[1]:.1e}" for k, v in agree.items() if k != states[0][0])
                + "  (max |dx| / |dL|, ax)")
        for row in rows:
            if row["n"] == n and row.get("status") == "ok":
                key = f"{row['code']} {row['config']}" + (f" {row['mode']}" if row["code"] == "OpenSees" else "")
                if key in agree:
                    row["max_dx"], row["dL"] = agree[key]
                    row["agree_rel"] = max(agree[key]) / L0
        # ratios OpenSees / ncdtruss
        for c, r in ncd.items():
            tn = median(r["snes"].tolist())
            for s, (ro, _) in osr.items():
                for m in modes:
                    to = median(ro[m].tolist())
                    ratios.append(dict(n=n, ncdtruss=c, opensees=s, mode=m, ncd_s=tn, os_s=to,
                                       ratio=to / tn if tn else None))

    # ------------------------------------------------------------------ tables
    w = 132
    print("\n" + "=" * w)
    what = "ONE ELASTIC INCREMENT" if args.increments == 1 else f"{args.increments} ELASTIC INCREMENTS"
    print(f"{what}, SAME NETWORK: ncdtruss vs OpenSees ({args.control} control to {load:g}, "
          f"lambda = {DISORDER}, C = {CONNECTIVITY}, seed {args.seed}; one thread each)")
    print(f"ncdtruss: SNESSolve of the loaded increment(s) (PETSc log); OpenSees: {args.increments} x analyze(1), Newton, "
          f"{args.os_handler}, corotTruss + {args.os_material}, {args.os_test}")
    print("cold = first analyze(1) of the built model (incl. its set-up); warm = after an analyze(1) at zero load")
    print("-" * w)
    print(f"{'size':>9} {'code':9} {'config':14} {'mode':9} {'median s':>9} {'min-max s':>15} {'its':>4} "
          f"{'s/it':>7} {'lin s':>7} {'cb s':>6} {'unknowns':>9} {'other':>6} {'agree rel':>10}  status")
    print("-" * w)
    for row in rows:
        mm = (f"{fmt(row.get('min_s'))}-{fmt(row.get('max_s'))}" if row.get("min_s") is not None else "-")
        print(f"{row['n']:>4} x{row['n']:<4} {row['code']:9} {row['config']:14} {row.get('mode', '-'):9} "
              f"{fmt(row.get('median_s')):>9} {mm:>15} {fmt(row.get('its'), 'd'):>4} "
              f"{fmt(per_it(row)):>7} {fmt(row.get('linear_s')):>7} {fmt(row.get('callbacks_s')):>6} "
              f"{fmt(row.get('unknowns'), 'd'):>9} {fmt(row.get('other'), '.2f'):>6} "
              f"{fmt(row.get('agree_rel'), '.1e'):>10}  {row.get('status', '')}")
    if ratios:
        print("-" * w)
        print("ratio = OpenSees median / ncdtruss median (goal of the issue: >= 3 against OpenSees's Newton solve)")
        syss = list(dict.fromkeys(r["opensees"] for r in ratios))
        head = "".join(f"{s + ' ' + m:>20}" for s in syss for m in modes)
        print(f"{'size':>9} {'ncdtruss':10}{head}")
        for n in sizes:
            for c in configs:
                cells = []
                for s in syss:
                    for m in modes:
                        v = [r["ratio"] for r in ratios if r["n"] == n and r["ncdtruss"] == c and r["opensees"] == s
                             and r["mode"] == m]
                        cells.append(f"{fmt(v[0] if v else None, '.2f'):>20}")
                if any(r["n"] == n and r["ncdtruss"] == c for r in ratios):
                    print(f"{n:>4} x{n:<4} {c:10}{''.join(cells)}")
        print("best against best (fastest ncdtruss configuration vs fastest OpenSees system):")
        for n in sizes:
            rs = [r for r in ratios if r["n"] == n]
            if not rs:
                continue
            bn = min({r["ncdtruss"]: r["ncd_s"] for r in rs}.items(), key=lambda kv: kv[1])
            for m in modes:
                bo = min(((r["opensees"], r["os_s"]) for r in rs if r["mode"] == m), key=lambda kv: kv[1])
                q = bo[1] / bn[1]
                print(f"  {n} x {n}: ncdtruss {bn[0]} {bn[1]:.3f} s vs OpenSees {bo[0]} {m} {bo[1]:.3f} s: "
                      f"ratio {q:.2f} ({'meets' if q >= 3 else 'misses'} the goal 3)")
                sym = symbolic.get((n, bn[0]))
                if m == "warm" and sym:
                    # like for like: OpenSees's warm solve has its symbolic factorization done
                    q2 = bo[1] / (bn[1] - sym)
                    print(f"  {n} x {n}: ncdtruss {bn[0]} without its symbolic factorization ({sym:.3f} s, done "
                          f"before OpenSees's warm solve too) {bn[1] - sym:.3f} s vs OpenSees {bo[0]} warm: "
                          f"ratio {q2:.2f}")
    print("-" * w)
    print("its: Newton iterations (= linear solves) of the increment; s/it: median s / its; ncdtruss's lin s: "
          "PCSetUp + KSPSolve (factorization or AMG set-up, and the solves;")
    print("under gamg's field split nested events are counted twice, so it can exceed SNESSolve); "
          "cb s: SNESFunctionEval + SNESJacobianEval (the Python residual and Jacobian);")
    print("agree rel: max(|dx|, |dL|) / L0 against the first state listed above")
    print("'other': cores kept busy by other processes (median over the repeats; ncdtruss: during run(), OpenSees: "
          "during analyze(1)); > 0.2: the machine was not quiet, re-measure")
    print(f"wall time of the benchmark: {perf() - t_all:.0f} s")
    if args.csv:
        os.makedirs(os.path.dirname(os.path.abspath(args.csv)) or ".", exist_ok=True)
        keys = ["n", "code", "config", "mode", "median_s", "min_s", "max_s", "times", "repeats", "its", "unknowns",
                "linear_s", "callbacks_s", "run_s", "build_s", "zero_s", "other", "max_dx", "dL", "agree_rel", "status"]
        with open(args.csv, "w", newline="") as fh:
            wr = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
            wr.writeheader()
            for row in rows:
                wr.writerow(row)
        rpath = os.path.splitext(args.csv)[0] + ".ratios.csv"
        with open(rpath, "w", newline="") as fh:
            wr = csv.DictWriter(fh, fieldnames=["n", "ncdtruss", "opensees", "mode", "ncd_s", "os_s", "ratio"])
            wr.writeheader()
            for r in ratios:
                wr.writerow(r)
        print(f"wrote {args.csv} and {rpath}")
    if problems:
        print("PROBLEMS:\n  " + "\n  ".join(problems))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
