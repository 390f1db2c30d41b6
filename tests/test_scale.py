"""Speed-and-scale machinery, checked against the plain methods it replaces (issue 7):
the pattern from the particle graph = the sort of every element entry, the Verlet list =
a fresh tree search, GAMG = LU, and the MUMPS fallback when the Krylov solve fails."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ncdtruss import run
from ncdtruss.assembly import Pattern
from ncdtruss.bonds import VerletList, initial_bonds, interaction_radius, pairs_within
from ncdtruss.config import load
from ncdtruss.topology import build
from ncdtruss.specimen import generate


def _equilibrium(n, control, drop=0.1, seed=1, **kw):
    sp = generate(n, n + 2, 0.6, seed, min_distance=1e-3)
    b = initial_bonds(sp.positions, sp.period0, interaction_radius(1.1, 1, 1))
    b = b.take(np.random.default_rng(seed).random(len(b)) > drop)  # rattlers, floppy spots
    return sp, build(sp, b, sp.positions, sp.period0, control=control, **kw)


@pytest.mark.parametrize("control", ["stress", "strain"])
def test_graph_pattern_gives_the_matrix_of_the_entry_sort(control):
    sp, (problem, solver) = _equilibrium(12, control, linear="lu")
    p = problem.pattern
    extra = None
    rows = problem.load_rows
    if len(rows):
        extra = np.column_stack([rows, np.full(len(rows), problem.dm.ldof)])
    ref = Pattern(problem.edof, p.ndof, extra)
    rng = np.random.default_rng(3)
    q = problem.pack(sp.positions, sp.period0) * (1 + 1e-3 * rng.standard_normal(problem.ndof))
    ke_data = problem.jacobian_values(q, -0.01)
    d = ref.to_scipy(ref.values(*problem.tangents(q, -0.01))).toarray()
    a = p.to_scipy(ke_data).toarray()
    assert np.array_equal(a, d)  # same sums in the same order: bit-equal
    # every structural entry of the reference is in the graph pattern, which adds only
    # the period column/row entries of the loaded top particles (symmetric structure)
    rows = np.repeat(np.arange(p.ndof), np.diff(p.indptr))
    keys = rows * p.ndof + p.cols
    assert np.isin(ref.rows * ref.ndof + ref.cols, keys).all()
    assert p.nnz - ref.nnz <= 4 * len(rows)
    assert np.all(np.diff(p.cols)[np.diff(rows) == 0] > 0)  # sorted, unique columns per row
    assert np.array_equal(p.to_scipy(np.ones(p.nnz)).diagonal(), np.ones(p.ndof))  # diagonal present


def _entry_and_node_maps(problem, rows=None):
    """The Jacobian's CSR values (and kept map bytes) by the element-entry map and by the
    node map, of the same pattern (restricted to ``rows``)."""
    from ncdtruss.element import stiffness_components

    dm = problem.dm
    extra = None
    if len(problem.load_rows):
        extra = np.column_stack([problem.load_rows, np.full(len(problem.load_rows), dm.ldof)])
    rng = np.random.default_rng(5)
    x = problem.base_x + 1e-3 * rng.standard_normal(problem.base_x.shape)
    d, n, f = problem._local_bond_state(x, problem.base_period * (1 - 2e-3))
    k = np.column_stack(stiffness_components(n[:, 0], n[:, 1], d, problem.lbd0, f, problem.c0))
    out = []
    for nodes, lean in ((False, False), (True, False), (True, True)):
        p = Pattern.from_bonds(problem.bi, problem.bj, problem.edof, dm.gdof, dm.ldof, dm.ndof, extra, nodes=lean)
        if rows is not None:
            p = p.restrict(*rows)
        entries = len(p.valid)
        take, coef = p.component_map(problem.bs, nodes=nodes)
        p.entries_mapped = entries
        p.drop_element_map()
        kept = take.nbytes + coef.nbytes + p.slot.nbytes + sum(a.nbytes for a in (p._nodes or {}).values()
                                                             if isinstance(a, np.ndarray))
        ex = np.full(len(p.extra_slot), 0.37) if len(p.extra_slot) else None
        out.append((p.assemble_components(k, take, coef, ex, 0.25), kept, p))
    return out


@pytest.mark.parametrize("control", ["stress", "strain"])
@pytest.mark.parametrize("rows", [None, "split"])
def test_the_node_map_gives_the_entry_maps_jacobian_bit_for_bit(control, rows, monkeypatch):
    """A large problem sums the particle blocks per node entry (Pattern.node_map) and fills
    their 2 x 2 slots; the values are the element-entry map's bit for bit, with fixed DOFs
    on the boundary rows, rattlers, the period's row and column, the load coupling and a
    diagonal shift, and on rows cut through a particle (a partition's [7, ndof - 5)); and
    the map it keeps is a third of the entry map's. (A small one keeps the entry map.)"""
    import ncdtruss.assembly as assembly

    _, (small, solver) = _equilibrium(12, control, drop=0.2, linear="lu")
    assert small.pattern._nodes is None and len(small.pattern.slot) < assembly.NODE_MAP_MIN_ENTRIES
    solver.destroy()
    monkeypatch.setattr(assembly, "NODE_MAP_MIN_ENTRIES", 0)
    sp, (problem, solver) = _equilibrium(12, control, drop=0.2, linear="lu")
    try:
        assert problem.pattern._nodes is not None          # what a large problem uses
        cut = None if rows is None else (7, problem.ndof - 5)
        (entry, entry_bytes, pe), (node, node_bytes, pn), (lean, lean_bytes, pl) = _entry_and_node_maps(problem, cut)
        assert np.array_equal(entry.view(np.int64), node.view(np.int64))
        # a pattern built for the node map (from_bonds(nodes=True)) maps only the period's
        # entries from the start: the same maps and values, a fraction of the entries mapped
        assert np.array_equal(lean.view(np.int64), node.view(np.int64))
        assert lean_bytes == node_bytes and np.array_equal(pl.slot, pn.slot)
        assert np.array_equal(pl._lslots, pn._lslots)
        assert pl.entries_mapped == len(pl.slot) < 0.25 * pn.entries_mapped
        nd = pn._nodes
        assert len(nd["full_slot"]) > 0.8 * (len(nd["full_slot"]) + len(nd["rest"][0][0]))  # mostly 2 x 2 blocks
        assert node_bytes < 0.35 * entry_bytes
        # and they are the element tangents' scatter (a plain loop over every (5, 5) entry)
        if rows is None:
            q = problem.pack(sp.positions, sp.period0) * (1 + 1e-3 * np.random.default_rng(7).standard_normal(problem.ndof))
            ke, extra = problem.tangents(q, -0.01)
            p = problem.pattern
            ref = np.zeros(p.nnz)
            where = {(int(r), int(c)): i for i, (r, c) in enumerate(zip(p.rows, p.cols))}
            ed = problem.edof
            for b in range(len(ed)):
                for a in range(5):
                    for c in range(5):
                        if ed[b, a] >= 0 and ed[b, c] >= 0:
                            ref[where[(int(ed[b, a]), int(ed[b, c]))]] += ke[b, a, c]
            got = problem.jacobian_values(q, -0.01) - p._finish(np.zeros(p.nnz), extra, 0.0)
            assert np.allclose(got, ref, rtol=1e-12, atol=1e-12)
    finally:
        solver.destroy()


@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000), steps=st.integers(1, 12), amp=st.floats(0.005, 0.2),
       dl=st.floats(-0.05, 0.05))
def test_verlet_list_returns_exactly_the_tree_search(seed, steps, amp, dl):
    rng = np.random.default_rng(seed)
    sp = generate(9, 7, 0.8, seed)
    radius = interaction_radius(1.1, 1, 1)
    vl = VerletList(radius)
    x, period = sp.positions.copy(), sp.period0
    for _ in range(steps):
        got = vl.pairs_within(x, period)
        want = pairs_within(x, period, radius)
        for g, w in zip(got, want):
            assert np.array_equal(g, w)
        x = x + amp * radius * rng.uniform(-1, 1, x.shape) * rng.random((len(x), 1)) ** 4
        period = period * (1 + dl * rng.random())
    assert vl.builds <= vl.calls


def test_verlet_list_skips_the_search_for_small_moves():
    sp = generate(10, 10, 0.5, 0)
    radius = interaction_radius(1.1, 1, 1)
    vl = VerletList(radius)
    x = sp.positions.copy()
    for k in range(20):  # each step moves every particle 0.1 % of R: 2 x 20 x 0.001 R < skin
        vl.pairs_within(x + 0.001 * radius * k, sp.period0)
    assert vl.builds == 1 and vl.calls == 20
    vl.pairs_within(x + 0.2 * radius, sp.period0)  # moved by more than half the skin
    assert vl.builds == 2


def test_gamg_run_equals_the_lu_run():
    base = ["specimen.nx=12", "specimen.ny=12", "load.increments=20", "scheme.name=relaxed"]
    a = run(load(None, base + ["solver.linear=lu"]))
    b = run(load(None, base + ["solver.linear=gamg"]))
    assert a.summary["detachments"] == b.summary["detachments"] > 0
    assert b.summary["linear_fallbacks"] == 0
    for k in ("eps11", "eps22", "U", "W"):
        scale = np.abs(a[k]).max()
        assert np.abs(a[k] - b[k]).max() <= 1e-9 * scale, k


def test_failed_krylov_solve_falls_back_to_mumps():
    from ncdtruss import init_petsc as get_petsc

    opts = get_petsc().Options()
    opts["ncd_ksp_max_it"] = 1  # GAMG cannot converge in one iteration: every Newton solve fails
    try:
        sp, (problem, solver) = _equilibrium(10, "stress", drop=0.0, linear="gamg")
        q0 = problem.pack(sp.positions, sp.period0)
        q, ok, reason, its = solver.solve(q0, -0.005)
        assert solver.fell_back and ok and reason > 0
        assert np.abs(problem.residual(q, -0.005)).max() < 1e-10
        _, (_, lu) = _equilibrium(10, "stress", drop=0.0, linear="lu")
        q_lu, ok_lu, _, _ = lu.solve(q0, -0.005)
        assert ok_lu and np.abs(q - q_lu).max() < 1e-10
        solver.destroy()
        lu.destroy()
    finally:
        opts.delValue("ncd_ksp_max_it")


def test_a_fallback_after_a_converged_solve_solves_again():
    """GAMG failing on a later solve of a topology (where Newton may keep its Jacobian):
    the nest made an AIJ has no Jacobian yet, so the retry assembles one instead of
    taking a chord step on it (it would "converge" without moving), and each later solve
    on the topology reaches equilibrium and follows the load."""
    sp, (problem, solver) = _equilibrium(10, "stress", drop=0.0, linear="gamg")
    try:
        q, ok, _, _ = solver.solve(problem.pack(sp.positions, sp.period0), -0.002)
        assert ok and not solver.fell_back
        solver._snes.getKSP().setTolerances(max_it=1)      # GAMG cannot converge from here on
        for sigma in (-0.004, -0.006):
            q2, ok, _, _ = solver.solve(q, sigma)
            assert ok and solver.fell_back and solver.A.mat.getType() == "seqaij"
            assert np.abs(problem.residual(q2, sigma)).max() < 1e-10
            assert np.abs(q2 - q).max() > 1e-3                  # it moved with the load
            q = q2
    finally:
        solver.destroy()


@pytest.mark.parametrize("option", ["ncd_pc_type", "ncd_descent_pc_type"])
def test_a_pc_chosen_on_the_command_line_gets_an_aij_matrix(option):
    """-ncd_pc_type (or the descent path's) of another kind than the field split: the
    Jacobian stays an AIJ (a nest takes only a field split) and the solve converges."""
    from ncdtruss import init_petsc as get_petsc
    from ncdtruss.assembly import PetscMatrix

    opts = get_petsc().Options()
    opts[option] = "lu"
    try:
        sp, (problem, solver) = _equilibrium(10, "stress", drop=0.0, linear="gamg")
        q, ok, _, _ = solver.solve(problem.pack(sp.positions, sp.period0), -0.002)
        assert isinstance(solver.A, PetscMatrix) and ok
        assert np.abs(problem.residual(q, -0.002)).max() < 1e-10
        solver.destroy()
    finally:
        opts.delValue(option)


@pytest.mark.parametrize("chunk", [1, 3, 64, 1 << 18])
def test_compress_into_is_numpys_compress_by_chunks(chunk, monkeypatch):
    """Under MPI a process's matrix blocks take their values from its rows' CSR values by
    chunks (no temporaries of the whole's size): the same entries as np.compress of the
    whole, at every chunk size (chunk edges inside and between the runs kept)."""
    import ncdtruss.assembly as assembly

    monkeypatch.setattr(assembly, "COMPRESS_CHUNK", chunk)
    rng = np.random.default_rng(chunk)
    src = rng.standard_normal(1000)
    mask = rng.random(1000) < 0.9
    mask[:5] = mask[-5:] = False
    out = np.full(int(mask.sum()), np.nan)
    assembly.compress_into(out, src, lambda a, b: mask[a:b])
    assert np.array_equal(out, src[mask])
    with pytest.raises(ValueError, match="entries kept"):
        assembly.compress_into(np.zeros(len(out) + 1), src, lambda a, b: mask[a:b])


def test_the_field_split_gets_the_particle_block_itself():
    """Under GAMG with the period free the Jacobian is a nest [[A, b], [c, d]]
    (assembly.BorderedMatrix): the field split's GAMG gets the block A itself, not a copy,
    and the nest's values are the AIJ Jacobian's (its product with a vector the same to
    rounding); after a fallback (to_aij) it is an AIJ of the same pattern again."""
    from ncdtruss.assembly import BorderedMatrix

    sp, (problem, solver) = _equilibrium(10, "stress", drop=0.1, linear="gamg")
    _, (_, lu) = _equilibrium(10, "stress", drop=0.1, linear="lu")
    try:
        assert isinstance(solver.A, BorderedMatrix) and solver.A.mat.getType() == "nest"
        q0 = problem.pack(sp.positions, sp.period0)
        q, ok, _, _ = solver.solve(q0, -0.005)
        assert ok
        ku, kl = solver._snes.getKSP().getPC().getFieldSplitSubKSP()
        A, _ = ku.getOperators()
        assert A.handle == solver.A._blocks[0].handle and A.getSize() == (problem.nfree, problem.nfree)
        data = problem.jacobian_values(q, -0.005)         # (in the nest's layout: A's values first)
        lu.A.set_values(solver.A.standard_values(data))
        solver.A.set_values(data)
        x = np.random.default_rng(2).standard_normal(problem.ndof)
        X, Y, Z = lu.A.mat.createVecRight(), lu.A.mat.createVecLeft(), lu.A.mat.createVecLeft()
        X.setArray(x)
        lu.A.mat.mult(X, Y)
        solver.A.mat.mult(X, Z)
        assert np.allclose(Z.getArray(), Y.getArray(), rtol=1e-13, atol=1e-13 * np.abs(Y.getArray()).max())
        # the block A's values: the Jacobian's rows but their period column; assembled in
        # place into the nest's own array, the same, and that array is PETSc's
        keep = np.ones(solver.A.end, bool)
        keep[solver.A._bpos] = False
        a_values = solver.A._blocks[0].getValuesCSR()[2].copy()
        assert np.array_equal(a_values, lu.A.mat.getValuesCSR()[2][: solver.A.end][keep])
        buf = solver.A.value_buffer()
        buf[:] = np.nan
        solver.A.set_values(problem.jacobian_values(q, -0.005, out=buf))
        assert np.array_equal(solver.A._blocks[0].getValuesCSR()[2], a_values)
        assert np.array_equal(buf, data)
        buf[0] += 1.0
        assert solver.A._blocks[0].getValuesCSR()[2][0] == a_values[0] + 1.0
        solver.A.set_values(data)
        solver.A.to_aij()
        solver.A.set_values(data)
        assert solver.A.mat.getType() == "seqaij"
        assert np.array_equal(solver.A.mat.getValuesCSR()[2], lu.A.mat.getValuesCSR()[2])
        assert np.array_equal(solver.A.mat.getValuesCSR()[1], lu.A.mat.getValuesCSR()[1])
    finally:
        solver.destroy()
        lu.destroy()


def test_near_null_space_is_orthonormal_rigid_motion():
    sp, (problem, solver) = _equilibrium(8, "stress", drop=0.0, linear="gamg")
    assert problem.dm.ldof >= 0  # the period gets its own field: the modes live on the particles
    vecs = solver.near_null_space_vectors()
    assert vecs.shape == (3, problem.nfree)
    assert np.allclose(vecs @ vecs.T, np.eye(3), atol=1e-12)
    # they span the rigid motions of the free coordinates: translations and the rotation
    x = sp.positions - sp.positions.mean(axis=0)
    rigid = np.zeros((3, 2 * sp.n))
    rigid[0, 0::2], rigid[1, 1::2] = 1.0, 1.0
    rigid[2, 0::2], rigid[2, 1::2] = -x[:, 1], x[:, 0]
    rigid = rigid[:, problem.dm.free_flat]
    residual = rigid - (rigid @ vecs.T) @ vecs
    assert np.abs(residual).max() < 1e-10 * np.abs(rigid).max()
    solver.destroy()


def test_auto_picks_direct_small_and_gamg_large():
    sp, (problem, solver) = _equilibrium(8, "stress", linear="auto")
    assert solver.kind == "lu"
    solver.destroy()
    sp, (problem, solver) = _equilibrium(8, "stress", linear="auto", direct_max_dofs=10)
    assert solver.kind == "gamg"
    solver.destroy()


def _log_counts(tmp_path, sets, petsc=()):
    """Run the CLI with -log_view; event name -> count, and the run's summary."""
    import subprocess
    import sys

    from ncdtruss.io.files import read_summary

    cmd = [sys.executable, "-m", "ncdtruss", "run", "-q", "-o", str(tmp_path)]
    for s in sets:
        cmd += ["--set", s]
    p = subprocess.run(cmd + ["-log_view", *petsc], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    counts = {}
    for line in p.stdout.splitlines():
        parts = line.split()
        if len(parts) > 2 and parts[1].isdigit():
            counts[parts[0]] = int(parts[1])
    return counts, read_summary(str(tmp_path))


@pytest.mark.parametrize("linear", ["lu", "gamg"])
def test_factorization_and_amg_hierarchy_are_reused_while_the_topology_lives(tmp_path, linear):
    # the lambda = 0 lattice with S = 1: no pair comes within R, no bond detaches, so the
    # whole history is one topology
    sets = ["specimen.disorder=0", "material.detach_strain=1", "load.increments=6", f"solver.linear={linear}",
            "scheme.name=relaxed"]
    counts, s = _log_counts(tmp_path, sets)
    assert s["attachments"] == 0 and s["detachments"] == 0
    its = s["newton_iterations"]
    assert its >= 12
    if linear == "lu":
        # one symbolic factorization for Newton's KSP and one for the moduli's solve;
        # Newton keeps its one numeric factorization over all 12 increments of the elastic
        # lattice (its chord cuts |R| tenfold per step) ...
        assert counts["MatLUFactorSym"] == 2
        assert counts["MatLUFactorNum"] == 2
        # ... and plain Newton (-ncd_chord_rate 0) factors once per iteration (+ the moduli's)
        counts, s = _log_counts(tmp_path / "newton", sets, ["-ncd_chord_rate", "0"])
        assert counts["MatLUFactorSym"] == 2
        assert counts["MatLUFactorNum"] == s["newton_iterations"] + 1 < its
    else:
        # the interpolation: built once, the moduli's solve shares Newton's KSP
        assert counts["PCGAMGProl"] == 1
        assert counts["PCSetUp_GAMG+"] == its + 1  # Galerkin products per new matrix


@pytest.mark.parametrize("linear", ["lu", "gamg", "mumps"])
def test_a_run_leaves_the_petsc_options_database_as_it_found_it(linear):
    """Defaults go on the PETSc objects (or into the database only while setFromOptions
    reads them): a library user's options database is the same after a run."""
    from ncdtruss import init_petsc
    from ncdtruss.driver import Run

    opts = init_petsc([]).Options()
    opts["ncd_snes_max_it"] = 40            # a user's own option survives untouched
    before = opts.getAll()
    cfg = load(None, [f"solver.linear={linear}", "specimen.nx=6", "specimen.ny=6", "load.increments=4",
                      "load.control=strain", "material.detach_strain=0.002"])
    res = Run(cfg).run()
    assert res.outcome == "completed" and res.summary["detachments"] > 0   # several topologies were built
    assert opts.getAll() == before
    opts.delValue("ncd_snes_max_it")


def test_config_names_are_the_implemented_ones():
    """The configuration's names of schemes and controls are the implementations' keys."""
    from ncdtruss import config
    from ncdtruss.control import CONTROLS
    from ncdtruss.schemes import SCHEMES

    assert set(config.SCHEMES) == set(SCHEMES)
    assert set(config.CONTROLS) == set(CONTROLS)


@pytest.mark.parametrize("seed", range(4))
def test_rigidity_at_some_particles_is_rigidity_over_all(seed):
    """dofs.rigid_at (the batch engine's test after a detachment) gives rigid's answer at
    the particles asked for, from bonds that also touch others, bit for bit; the cases
    include particles held and not held (fixed in y or not)."""
    from ncdtruss.dofs import rigid, rigid_at

    rng = np.random.default_rng(seed)
    n, b = 40, 70
    i = rng.integers(0, n - 1, b)
    j = np.minimum(i + rng.integers(1, 6, b), n - 1)
    ang = rng.uniform(0, np.pi, b)
    ang[: b // 3] = 0.0                       # collinear bonds: some particles not held
    w = rng.uniform(0.5, 2.0, b)
    kxx, kxy, kyy = w * np.cos(ang) ** 2, w * np.cos(ang) * np.sin(ang), w * np.sin(ang) ** 2
    fix_y = rng.random(n) < 0.3
    ok, _ = rigid(n, i, j, kxx, kxy, kyy, fix_y)
    some = np.unique(rng.integers(0, n, 12))
    assert np.array_equal(rigid_at(some, i, j, kxx, kxy, kyy, fix_y), ok[some])
    assert ok.any() and not ok.all()
