"""Equilibrium solves against closed forms, the lambda = 0 moduli and Newton's rate."""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from ncdtruss import generate, initial_bonds, interaction_radius
from ncdtruss.bonds import Bonds
from ncdtruss.moduli import initial_moduli
from ncdtruss.topology import build
from ncdtruss.specimen import Specimen


def lattice_moduli(ny):
    """docs/model.md §18: nu = (ny-1)/((sqrt2+1) ny - 1), E22 = 1 + (1-nu)/sqrt2 (c0 = ax = 1)."""
    nu = (ny - 1) / ((math.sqrt(2) + 1) * ny - 1)
    return 1 + (1 - nu) / math.sqrt(2), nu


@pytest.mark.parametrize("nx,ny", [(10, 10), (6, 4), (8, 16)])
def test_ordered_lattice_moduli(nx, ny):
    sp = generate(nx, ny, 0.0, seed=0)
    bonds = initial_bonds(sp.positions, sp.period0, interaction_radius(1.1, 1, 1))
    e22, nu = initial_moduli(sp, bonds)
    e_ref, nu_ref = lattice_moduli(ny)
    assert e22 == pytest.approx(e_ref, rel=1e-6)
    assert nu == pytest.approx(nu_ref, rel=1e-6)
    if (nx, ny) == (10, 10):
        assert (round(nu, 5), round(e22, 5)) == (0.38890, 1.43211)


def test_lattice_moduli_limit():
    e, nu = lattice_moduli(10 ** 9)
    assert nu == pytest.approx(math.sqrt(2) - 1, rel=1e-8)
    assert e == pytest.approx(math.sqrt(2), rel=1e-8)


def test_newton_converges_quadratically():
    sp = generate(10, 10, 0.6, seed=7)
    bonds = initial_bonds(sp.positions, sp.period0, interaction_radius(1.1, 1, 1))
    problem, solver = build(sp, bonds, sp.positions, sp.period0)
    solver.chord_rate = 0.0       # plain Newton: a new Jacobian at every iteration
    try:
        q, ok, reason, its = solver.solve(problem.pack(sp.positions, sp.period0), -0.04, history=True)
        assert ok and solver.chord_steps == 0
        r = solver.history
        r = r[r > 1e-12]          # above the round-off floor
        assert len(r) >= 4
        # log r_{k+1} = p log r_k + c : p = 2 for Newton with an exact tangent
        p = np.polyfit(np.log(r[1:-1]), np.log(r[2:]), 1)[0]
        assert 1.8 <= p <= 2.3, p
    finally:
        solver.destroy()


def test_chord_steps_keep_the_factorization_and_reach_newtons_answer():
    """The default keeps Newton's Jacobian (and its LU) while |R| falls tenfold per step,
    within a solve and into the next one: the same equilibrium as plain Newton, every
    kept-Jacobian step at least tenfold, and fewer factorizations."""
    sp = generate(10, 10, 0.6, seed=7)
    bonds = initial_bonds(sp.positions, sp.period0, interaction_radius(1.1, 1, 1))
    q0 = None
    answers, assembled = {}, {}
    for rate in (0.0, 0.1):
        problem, solver = build(sp, bonds, sp.positions, sp.period0)
        solver.chord_rate = rate
        count = [0]
        keep = solver.keep_jacobian

        def counting(*a, keep=keep, count=count):
            count[0] += 1
            return keep(*a)

        solver.keep_jacobian = counting
        try:
            q0 = problem.pack(sp.positions, sp.period0)
            out, steps = [], []
            for sigma in (-0.02, -0.021, -0.022):
                q, ok, reason, its = solver.solve(q0 if not out else out[-1], sigma, history=True)
                assert ok
                out.append(q)
                steps.append((its, solver.chord_steps, solver.history.copy()))
            answers[rate], assembled[rate] = out, (count[0], steps)
        finally:
            solver.destroy()
    for a, b in zip(answers[0.0], answers[0.1]):
        assert np.abs(a - b).max() <= 1e-9 * np.abs(a).max()
    n_newton, _ = assembled[0.0]
    n_chord, steps = assembled[0.1]
    assert n_chord < n_newton / 2, (n_chord, n_newton)
    its, chord, r = steps[1]               # the next load: its first step is on the kept Jacobian
    assert chord >= 1
    assert r[1] <= 0.1 * r[0]


def _strained_solve(control, linear, sigma=-0.02, eps=-0.01, options=None):
    """One loaded solve of a 12 x 12 specimen: (q, factor type, ICNTL(7) used, INFOG(7))."""
    from ncdtruss import init_petsc
    from ncdtruss.control import make_control

    opts = init_petsc([]).Options()
    for k, v in (options or {}).items():
        opts[k] = v
    sp = generate(12, 12, 0.5, seed=3)
    bonds = initial_bonds(sp.positions, sp.period0, interaction_radius(1.1, 1, 1))
    problem, solver = build(sp, bonds, sp.positions, sp.period0, control=control, linear=linear)
    try:
        q = problem.pack(sp.positions, sp.period0)
        load = 0.0
        if control == "strain":       # the top row moved to eps, the rest from the affine guess
            ctl = make_control("strain", sp, 1.0, 1.0)
            y = ctl.top_y0 + ctl.h0 * (math.exp(eps) - 1.0)
            problem.set_prescribed(ctl.top_flat, y)
            ctl.predict(problem, q, 0.0, eps)
        else:
            load = sigma
        q, ok, reason, its = solver.solve(q, load)
        assert ok, reason
        pc = solver._snes.getKSP().getPC()
        info = (pc.getType(), None, None)
        if linear == "mumps":
            f = pc.getFactorMatrix()
            info = (pc.getType(), f.getMumpsIcntl(7), f.getMumpsInfog(7))
        return q, info
    finally:
        solver.destroy()
        for k in options or {}:
            opts.delValue(k)


@pytest.mark.parametrize("control", ["strain", "stress"])
def test_mumps_factors_a_symmetric_jacobian_as_ldlt_and_agrees_with_lu(control):
    """MUMPS takes LDL^T (PETSc's Cholesky) where the Jacobian is symmetric (strain
    control), LU where the load's dR_y/dL column makes it not (stress control with L
    free), ordered by AMF at this size; both reach PETSc LU's equilibrium."""
    q_lu, _ = _strained_solve(control, "lu")
    q_mu, (pc_type, icntl7, infog7) = _strained_solve(control, "mumps")
    assert pc_type == ("cholesky" if control == "strain" else "lu")
    assert (icntl7, infog7) == (2, 2)                       # AMF asked for and used
    assert np.abs(q_mu - q_lu).max() <= 1e-10 * np.abs(q_lu).max()


def test_moduli_on_their_own_topology_factor_as_ldlt_and_agree_with_lu():
    """The t = 0 moduli of a strain-controlled run solve their own stress-controlled
    topology at zero load only, where its Jacobian is symmetric: MUMPS factors it as
    LDL^T and gives PETSc LU's moduli."""
    from ncdtruss import newton

    sp = generate(12, 12, 0.5, seed=3)
    bonds = initial_bonds(sp.positions, sp.period0, interaction_radius(1.1, 1, 1))
    types = []
    use = newton.KspSetup._use_mumps

    def spy(self, ksp):
        use(self, ksp)
        types.append((ksp.getOptionsPrefix(), ksp.getPC().getType()))

    newton.KspSetup._use_mumps = spy
    try:
        mu = initial_moduli(sp, bonds, linear="mumps")
    finally:
        newton.KspSetup._use_mumps = use
    lu = initial_moduli(sp, bonds, linear="lu")
    assert ("ncd_moduli_descent_", "cholesky") in types
    assert mu == pytest.approx(lu, rel=1e-10)


def test_mumps_reads_its_options_under_the_ncd_prefix():
    """-ncd_mat_mumps_icntl_7 reaches the factor (it has the KSP's prefix; without one it
    read -mat_mumps_* only) and overrides the AMF default."""
    _, (_, icntl7, infog7) = _strained_solve("strain", "mumps", options={"ncd_mat_mumps_icntl_7": 0})
    assert (icntl7, infog7) == (0, 0)                       # AMD, as asked


def three_particle(xs, cells, ny=2):
    return Specimen(np.array(xs, float), np.array(cells), nx=2, ny=ny, ax=1.0, ay=1.0)


def test_single_bar_large_rotation():
    """A bar from a fixed particle to one whose y is prescribed and x free stays at its
    rest length while it rotates: x = sqrt(d0^2 - y^2), zero force, through 100 degrees."""
    sp = Specimen(np.array([[0.0, 0.0], [0.6, 0.8]]), np.array([[0, 0], [0, 1]]), nx=1, ny=2, ax=1.0, ay=1.0)
    bonds = Bonds([0], [1], [0], [1.0])
    x = sp.positions.copy()
    problem, solver = build(sp, bonds, x, 100.0, control="strain")
    try:
        for y in np.linspace(0.8, -0.8, 33):
            problem.set_prescribed(np.array([3]), np.array([y]))
            q, ok, _, _ = solver.solve(problem.pack(x, 100.0))
            assert ok
            x, _ = problem.unpack(q)
            assert x[1, 0] == pytest.approx(math.sqrt(1 - y * y), rel=1e-10)
            forces, _ = problem.particle_forces(x, 100.0)
            assert np.abs(forces).max() < 1e-10
    finally:
        solver.destroy()


def von_mises_closed_form(yc, a=1.0, h=0.5):
    """Two bars A-C, B-C on a tie A-B (all c0 = 1), A fixed, B sliding in x, apex C at
    height yc. Symmetry puts C over the middle of AB: returns (half span w, load P on C)."""
    l0 = math.hypot(a, h)

    def g(w):
        ell = math.hypot(w, yc)
        f1 = (ell - l0) / l0
        f2 = (w - a) / a
        return f2 + f1 * w / ell

    w = brentq(g, 0.2 * a, 2.0 * a, xtol=1e-15)
    ell = math.hypot(w, yc)
    f1 = (ell - l0) / l0
    return w, 2 * f1 * yc / ell


def von_mises():
    sp = three_particle([[0.0, 0.0], [2.0, 0.0], [1.0, 0.5]], [[0, 0], [1, 0], [0, 1]])
    bonds = Bonds([0, 0, 1], [1, 2, 2], [0, 0, 0], [2.0, math.hypot(1, 0.5), math.hypot(1, 0.5)])
    return sp, bonds


def test_von_mises_truss_snap_through_under_strain_control():
    """Displacement control follows the whole snap-through (apex from +h to -h)."""
    sp, bonds = von_mises()
    x = sp.positions.copy()
    problem, solver = build(sp, bonds, x, 100.0, control="strain")
    try:
        loads = []
        for yc in np.linspace(0.5, -0.5, 41)[1:]:
            problem.set_prescribed(np.array([5]), np.array([yc]))
            q, ok, _, _ = solver.solve(problem.pack(x, 100.0))
            assert ok
            x, _ = problem.unpack(q)
            w, P = von_mises_closed_form(yc)
            assert x[1, 0] == pytest.approx(2 * w, rel=1e-9)
            assert x[2, 0] == pytest.approx(w, rel=1e-9)
            forces, _ = problem.particle_forces(x, 100.0)
            assert forces[2, 1] == pytest.approx(P, rel=1e-8, abs=1e-12)
            loads.append(P)
        loads = np.array(loads)
        # the load-deflection curve has a limit point and passes zero at yc = 0
        assert loads.min() < loads[0] and loads[-1] > 0
    finally:
        solver.destroy()


def test_von_mises_truss_under_stress_control():
    """Dead load below the limit point: the apex height matches the closed form."""
    sp, bonds = von_mises()
    x = sp.positions.copy()
    L = 100.0
    problem, solver = build(sp, bonds, x, L, control="stress")
    try:
        for yc in np.linspace(0.48, 0.35, 6):
            w, P = von_mises_closed_form(yc)
            q, ok, _, _ = solver.solve(problem.pack(x, L), sigma=P / L)   # F = sigma L on one top particle
            assert ok
            x, _ = problem.unpack(q)
            assert x[2, 1] == pytest.approx(yc, rel=1e-9)
            assert x[1, 0] == pytest.approx(2 * w, rel=1e-9)
    finally:
        solver.destroy()


def test_auto_solver_is_lu_then_mumps_then_gamg():
    """solver.linear = "auto" by the unknowns (docs/scaling.md): PETSc's LU for small
    systems, MUMPS up to direct_max_dofs, GAMG above; MUMPS or GAMG on several ranks."""
    from ncdtruss.newton import LU_MAX_DOFS, linear_kind

    assert linear_kind("auto", 200, 500000) == "lu"
    assert linear_kind("auto", LU_MAX_DOFS, 500000) == "lu"
    assert linear_kind("auto", LU_MAX_DOFS + 1, 500000) == "mumps"
    assert linear_kind("auto", 500000, 500000) == "mumps"
    assert linear_kind("auto", 500001, 500000) == "gamg"
    assert linear_kind("auto", 2000, 1000) == "gamg"           # a user's lower direct limit
    assert linear_kind("auto", 200, 500000, processes=2) == "mumps"
    assert linear_kind("lu", 10 ** 6, 500000) == "lu"


def test_a_solve_that_fails_on_a_kept_jacobian_is_repeated_as_plain_newton():
    """A chord that cannot converge within the iteration limit (here: never refreshed,
    and a far load) does not fail the solve: it is repeated from q0 as plain Newton, and
    the iterations of both attempts are counted."""
    sp = generate(10, 10, 0.6, seed=7)
    bonds = initial_bonds(sp.positions, sp.period0, interaction_radius(1.1, 1, 1))
    problem, solver = build(sp, bonds, sp.positions, sp.period0)
    try:
        q0 = problem.pack(sp.positions, sp.period0)
        q1, ok, _, _ = solver.solve(q0, -0.001)           # its Jacobian is kept
        assert ok
        solver._snes.setTolerances(max_it=6)
        solver.chord_rate = 1e9                            # never refreshed: a pure chord
        q, ok, reason, its = solver.solve(q1, -0.04)
        assert ok and reason > 0
        assert solver.chord_steps == 0                     # the answer is plain Newton's
        assert its > 6                                     # the failed attempt's 6 counted too
        solver.chord_rate = 0.0
        q_ref, ok_ref, _, _ = solver.solve(q1, -0.04)
        assert ok_ref and np.abs(q - q_ref).max() <= 1e-9 * np.abs(q_ref).max()
    finally:
        solver.destroy()


def test_a_bond_set_within_the_last_ones_pattern_takes_over_its_matrix_and_solver():
    """After detachments (the DOF map unchanged) the new problem keeps the previous
    pattern, PETSc matrix and solver: its residual and Jacobian are the fresh problem's
    exactly (the pattern's other pairs add zeros), Newton reaches the same equilibrium,
    and a restart's pattern (from the keys the state records) is the same pattern."""
    from types import SimpleNamespace

    from ncdtruss.dofs import build_dofmap
    from ncdtruss.problem import TrussProblem
    from ncdtruss.state import RunState
    from ncdtruss.topology import LiveTopology

    sp = generate(12, 12, 0.5, seed=3)
    bonds = initial_bonds(sp.positions, sp.period0, interaction_radius(1.1, 1, 1))
    keep = np.ones(len(bonds), bool)
    keep[[40, 90, 150]] = False                       # three detachments, away from the rows
    fewer = Bonds(bonds.i[keep], bonds.j[keep], bonds.shift[keep], bonds.d0[keep])
    topo = LiveTopology(sp, "stress", 1.0, SimpleNamespace(linear="lu", direct_max_dofs=500000))
    st = RunState.initial(sp, bonds)
    st.position = (0, 1)
    p0, s0 = topo.get(st)
    q0 = p0.pack(sp.positions, sp.period0)
    qa, ok, _, _ = s0.solve(q0, -0.01)
    assert ok
    topo.drop(st)
    st.bonds = fewer
    p1, s1 = topo.get(st)
    try:
        assert s1 is s0 and p1.pattern is p0.pattern and st.pattern_keys is not None
        fresh = TrussProblem(sp, fewer, sp.positions, sp.period0, "stress", 1.0)
        assert fresh.pattern.nnz < p1.pattern.nnz
        x, period = p1.unpack(qa)
        assert np.array_equal(p1.residual_rows(x, period, -0.01), fresh.residual_rows(x, period, -0.01))
        a = p1.pattern.to_scipy(p1.jacobian_rows(x, period, -0.01)).toarray()
        b = fresh.pattern.to_scipy(fresh.jacobian_rows(x, period, -0.01)).toarray()
        assert np.array_equal(a, b)
        q1, ok, _, _ = s1.solve(qa, -0.01)
        assert ok
        pr, sr = build(sp, fewer, sp.positions, sp.period0, "stress", 1.0, linear="lu",
                       dm=build_dofmap(sp, sp.positions, sp.period0, fewer), pattern_keys=st.pattern_keys)
        try:
            assert np.array_equal(pr.pattern.indptr, p1.pattern.indptr)
            assert np.array_equal(pr.pattern.cols, p1.pattern.cols)
            q2, ok, _, _ = sr.solve(qa, -0.01)
            assert ok and np.abs(q2 - q1).max() <= 1e-10 * np.abs(q1).max()
        finally:
            sr.destroy()
    finally:
        topo.close(st)


def test_a_new_pattern_holds_the_pairs_about_to_attach():
    """With R given, a new pattern also holds the pairs within (1 + PATTERN_MARGIN) R, so
    that attaching one of them (a pair that came within R) keeps the matrix and solver;
    a pair beyond the margin needs a new pattern."""
    from types import SimpleNamespace

    from ncdtruss.bonds import decode_keys, pair_keys
    from ncdtruss.element import geometry
    from ncdtruss.state import RunState
    from ncdtruss.topology import PATTERN_MARGIN, LiveTopology

    sp = generate(12, 12, 0.5, seed=3)
    R = interaction_radius(1.1, 1, 1)
    bonds = initial_bonds(sp.positions, sp.period0, R)
    topo = LiveTopology(sp, "stress", 1.0, SimpleNamespace(linear="lu", direct_max_dofs=500000), radius=R)
    st = RunState.initial(sp, bonds)
    st.position = (0, 1)
    p0, s0 = topo.get(st)
    try:
        bkeys = pair_keys(bonds.i, bonds.j, bonds.shift, sp.n)
        extra = np.setdiff1d(st.pattern_keys, bkeys)
        assert len(extra) > 0
        i, j, s = decode_keys(extra, sp.n)
        _, d, _ = geometry(sp.positions, sp.period0, i, j, s)
        assert (d > R).all() and (d <= R * (1 + PATTERN_MARGIN)).all()
        k = int(np.argmin(d))                      # attach the nearest of them
        grown = Bonds(np.append(bonds.i, i[k]), np.append(bonds.j, j[k]), np.append(bonds.shift, s[k]),
                      np.append(bonds.d0, d[k]))
        topo.drop(st)
        st.bonds = grown
        p1, s1 = topo.get(st)
        assert s1 is s0 and p1.pattern is p0.pattern
    finally:
        topo.close(st)
