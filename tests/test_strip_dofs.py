"""The DOF map of a strip (ncdtruss.strip_dofs) is the serial build_dofmap restricted
to the strip's particles: on one process for the whole specimen, and under
``mpiexec -n 2`` and ``-n 3`` for each rank's strip.

The specimens (:func:`make_case`) have rattlers (40 % of the bonds deleted at random),
a floating band on top (every bond across y = 13 cut), and three built features that
make the rounds matter and cross the strip boundaries (rows 8 for two ranks, 5 and 10
for three):

* a chain in column 1, rows 5-10, each link held only by its two chain bonds: its free
  end is a rattler, which loosens the next link in the next round, and so on down
  across the boundary (one round per link);
* an island, rows 6-10 x columns 3-7, whose bonds to the rest are all cut but one
  path through a bridge particle placed exactly between an island particle and an
  outside one (two collinear bonds: a rattler). In the first round the island is
  grounded through the bridge; once the bridge is out, it floats (rounds 2-3).
"""
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from ncdtruss.bonds import Bonds, initial_bonds
from ncdtruss.dofs import build_dofmap, components, rigid
from ncdtruss.element import geometry
from ncdtruss.errors import InputError
from ncdtruss.specimen import generate
from ncdtruss.strip_dofs import build_local_dofmap
from ncdtruss.strips import Halo, Layout

NX, NY, DISORDER, HALO = 12, 16, 0.8, 3
RADIUS = 1.1 * np.hypot(1.0, 1.0)
BAND_Y = 13.0
ISLAND_ROWS, ISLAND_COLS = (6, 11), (3, 8)
CHAIN = [r * NX + 1 for r in range(5, 11)]            # column 1, rows 5..10 (CHAIN[0] is its root)
BRIDGE = (7 * NX + 7, 7 * NX + 8, 7 * NX + 9)          # island end a, bridge b, outside end m
SEEDS = (0, 1, 2)

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")


def island_mask():
    row, col = np.divmod(np.arange(NX * NY), NX)
    return (row >= ISLAND_ROWS[0]) & (row < ISLAND_ROWS[1]) & (col >= ISLAND_COLS[0]) & (col < ISLAND_COLS[1])


def make_case(seed, band=True, seam=True, features=True):
    """(specimen, positions, period, bonds) of a test specimen (module docstring);
    ``seam``: keep the bonds across the seam (True), none (False), or those of the
    rows below ``seam`` only (an int: then only the lowest strip holds any)."""
    sp = generate(NX, NY, DISORDER, seed)
    x, period = sp.positions.copy(), sp.period0
    b = initial_bonds(x, period, RADIUS)
    keep = np.random.default_rng(seed + 1000).random(len(b)) >= 0.4
    lo, hi = np.minimum(x[b.i, 1], x[b.j, 1]), np.maximum(x[b.i, 1], x[b.j, 1])
    if band:
        keep &= ~((lo < BAND_Y) & (hi > BAND_Y))
    if seam is not True:
        keep &= (b.shift == 0) | (np.maximum(b.i, b.j) < int(seam) * NX)
    if not features:
        return sp, x, period, b.take(keep)
    island = island_mask()
    loose = np.array(CHAIN[1:] + [BRIDGE[1]])
    keep &= (island[b.i] == island[b.j]) & ~np.isin(b.i, loose) & ~np.isin(b.j, loose)
    b = b.take(keep)
    a, m = BRIDGE[0], BRIDGE[2]
    x[BRIDGE[1]] = 0.5 * (x[a] + x[m])
    ends = np.array(list(zip(CHAIN[:-1], CHAIN[1:])) + [(a, BRIDGE[1]), (BRIDGE[1], m)])
    i, j = ends.min(axis=1), ends.max(axis=1)
    extra = Bonds(i, j, np.zeros(len(i), np.int64), np.hypot(*(x[j] - x[i]).T))
    b = b.concat(extra)
    return sp, x, period, b.take(np.argsort(b.keys(sp.n), kind="stable"))


def first_round(sp, x, period, bonds, control):
    """The particles build_dofmap keeps after its first round (all particles active)."""
    n = sp.n
    bottom, top = np.isin(np.arange(n), sp.bottom), np.isin(np.arange(n), sp.top)
    _, _, nv = geometry(x, period, bonds.i, bonds.j, bonds.shift)
    w = 1.0 / bonds.d0
    ok, scale = rigid(n, bonds.i, bonds.j, w * nv[:, 0] ** 2, w * nv[:, 0] * nv[:, 1], w * nv[:, 1] ** 2,
                      bottom | top if control == "strain" else bottom)
    if control == "stress":
        ok |= top & (scale > 0)
    label = components(n, bonds.i, bonds.j)
    grounded = np.zeros(n, bool)
    grounded[label[bottom & ok]] = True
    return ok & grounded[label]


def serial_local(sp, x, period, bonds, control):
    layout = Layout(NX, NY, 1, 0, HALO)
    bottom, top = np.isin(np.arange(sp.n), sp.bottom), np.isin(np.arange(sp.n), sp.top)
    return build_local_dofmap(layout, Halo(layout, None), None, x, period, bonds, bottom, top, control=control)


def assert_same(local, ref):
    assert np.array_equal(local.active, ref.active)
    assert np.array_equal(local.active_bonds, ref.active_bonds)
    assert np.array_equal(local.gdof, ref.gdof)
    assert np.array_equal(local.free_flat, ref.free_flat)
    assert (local.ldof, local.ndof, local.n_rattlers) == (ref.ldof, ref.ndof, ref.n_rattlers)
    assert (local.lo, local.hi) == (0, ref.ndof)


@pytest.mark.parametrize("control", ["stress", "strain"])
@pytest.mark.parametrize("seed", SEEDS)
def test_one_process_is_build_dofmap(seed, control):
    sp, x, period, bonds = make_case(seed)
    ref = build_dofmap(sp, x, period, bonds, control=control)
    assert_same(serial_local(sp, x, period, bonds, control), ref)
    # the case has what it is meant to test: plain rattlers, the floating band, and the
    # chain and the island that survive the first round but not the later ones
    island = island_mask()
    row = np.arange(sp.n) // NX
    assert not ref.active[row >= 13].any() and ref.active[row == 12].any()
    assert not ref.active[island].any() and not ref.active[CHAIN[1:]].any() and not ref.active[BRIDGE[1]]
    plain = ~ref.active & ~island & (row < BAND_Y)
    plain[CHAIN + [BRIDGE[1]]] = False
    assert plain.sum() >= 3
    kept = first_round(sp, x, period, bonds, control)
    assert kept[CHAIN[:-1]].all() and not kept[CHAIN[-1]] and not kept[BRIDGE[1]]
    assert kept[island].sum() > island.sum() // 2
    assert ref.ldof == ref.ndof - 1 >= 0


@pytest.mark.parametrize("control", ["stress", "strain"])
def test_one_process_without_band_seam_or_bonds(control):
    sp, x, period, bonds = make_case(5, band=False, seam=False)
    ref = build_dofmap(sp, x, period, bonds, control=control)
    assert ref.ldof == -1 and ref.active[sp.top].any()
    assert_same(serial_local(sp, x, period, bonds, control), ref)
    none = bonds.take(np.zeros(len(bonds), bool))
    ref = build_dofmap(sp, x, period, none, control=control)
    assert ref.ndof == 0 and not ref.active.any()
    assert_same(serial_local(sp, x, period, none, control), ref)


def test_clear_errors_for_a_wrong_layout_or_local_arrays():
    sp, x, period, bonds = make_case(0)
    mask = np.zeros(sp.n, bool)
    two = Layout(NX, NY, 2, 0, HALO)
    with pytest.raises(InputError, match="rank 0 of 2 processes"):
        build_local_dofmap(two, Halo(two, None), None, x[:two.n], period, bonds, mask[:two.n], mask[:two.n])
    one = Layout(NX, NY, 1, 0, HALO)
    with pytest.raises(InputError, match="x must be"):
        build_local_dofmap(one, Halo(one, None), None, x[:-1], period, bonds, mask, mask)
    with pytest.raises(InputError, match="control"):
        build_local_dofmap(one, Halo(one, None), None, x, period, bonds, mask, mask, control="mixed")


SCRIPT = """
import sys
import numpy as np
from mpi4py import MPI
sys.path.insert(0, {tests!r})
from test_strip_dofs import NX, NY, HALO, SEEDS, make_case
from ncdtruss.dofs import build_dofmap, components
from ncdtruss.strip_dofs import build_local_dofmap, global_labels
from ncdtruss.strips import Halo, Layout

comm = MPI.COMM_WORLD
rank, size = comm.Get_rank(), comm.Get_size()
layout = Layout(NX, NY, size, rank, HALO)
halo = Halo(layout, comm)
g0, g1, o0, o1 = layout.g0, layout.g1, layout.own0, layout.own1
cases = [(s, dict(), c) for s in SEEDS for c in ("stress", "strain")]
cases += [(5, dict(band=False, seam=False), c) for c in ("stress", "strain")]
cases += [(6, dict(band=False, features=False), "strain"), (7, dict(seam=3), "stress")]


def check(seed, kw, control):
    sp, x, period, bonds = make_case(seed, **kw)
    ref = build_dofmap(sp, x, period, bonds, control=control)
    mine = ((bonds.i >= o0) & (bonds.i < o1)) | ((bonds.j >= o0) & (bonds.j < o1))
    lb = bonds.take(mine)
    assert kw.get("seam") != 3 or ref.ldof >= 0
    assert lb.i.min() >= g0 and lb.j.max() < g1, "halo too thin for the bonds"
    lb.i, lb.j = lb.i - g0, lb.j - g0
    ids = np.arange(g0, g1)
    got = build_local_dofmap(layout, halo, comm, x[g0:g1], period, lb, np.isin(ids, sp.bottom),
                             np.isin(ids, sp.top), control=control)
    where = (seed, kw, control, rank)
    assert np.array_equal(got.active, ref.active[g0:g1]), where
    assert np.array_equal(got.active_bonds, ref.active_bonds[mine]), where
    assert np.array_equal(got.gdof, ref.gdof[g0:g1]), where
    assert (got.ldof, got.ndof, got.n_rattlers) == (ref.ldof, ref.ndof, ref.n_rattlers), where
    ff = ref.free_flat
    last = 1 if rank == size - 1 and ref.ldof >= 0 else 0
    assert (got.lo, got.hi) == ((ff < 2 * o0).sum(), (ff < 2 * o1).sum() + last), where
    assert np.array_equal(got.free_flat + 2 * g0, ff[(ff >= 2 * o0) & (ff < 2 * o1)]), where
    assert np.array_equal(got.gdof.ravel()[got.free_flat], np.arange(got.lo, got.lo + len(got.free_flat)))
    # the distributed labels of the final active bonds are the serial components' labels
    ab = ref.active_bonds
    serial = components(sp.n, bonds.i[ab], bonds.j[ab])[g0:g1]
    assert np.array_equal(global_labels(layout, halo, comm, lb.i[got.active_bonds], lb.j[got.active_bonds]),
                          serial), where


try:
    for seed, kw, control in cases:
        check(seed, kw, control)
except BaseException:
    import traceback
    traceback.print_exc()
    sys.stderr.flush()
    comm.Abort(1)  # the other ranks would wait in a collective
print(f"OK rank {{rank}} {{len(cases)}} cases", flush=True)
"""


@pytest.mark.skipif(shutil.which("mpiexec") is None, reason="no mpiexec")
@pytest.mark.parametrize("ranks", [2, 3])
def test_strips_are_the_serial_map_restricted(tmp_path, ranks):
    script = tmp_path / "strips.py"
    script.write_text(textwrap.dedent(SCRIPT.format(tests=os.path.dirname(os.path.abspath(__file__)))))
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    p = subprocess.run(["mpiexec", "-n", str(ranks), sys.executable, str(script)], capture_output=True, text=True,
                       env=ENV, cwd=root, timeout=120)
    assert p.returncode == 0, (p.stdout[-2000:], p.stderr[-3000:])
    for r in range(ranks):
        assert f"OK rank {r} 10 cases" in p.stdout, p.stdout
