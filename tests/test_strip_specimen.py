"""A strip's specimen made alone (ncdtruss.strip_specimen) is the serial specimen's slice,
bit for bit: the stream offsets (serially, and on 2 and 3 MPI ranks), the hard-core
redraws (several rounds, members among the ghosts), the memory (a strip of a 10^8
particle specimen), the ghost exchange and the positions file sent from rank 0."""
import os
import shutil
import subprocess
import sys
import textwrap
import tracemalloc

import numpy as np
import pytest

from ncdtruss import strip_specimen
from ncdtruss.errors import InputError
from ncdtruss.specimen import generate, write_positions
from ncdtruss.strip_specimen import generate_local, positions_grid, scatter_positions
from ncdtruss.strips import Layout

SEEDS = [0, 12345, np.random.SeedSequence(7, spawn_key=(3,))]   # (the last as driver.specimen_seed(7, 3))


@pytest.mark.parametrize("seed", SEEDS, ids=["0", "12345", "spawned"])
def test_the_stream_is_a_pcg64_of_the_seed_sequence_one_draw_per_float(seed):
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    rng = np.random.default_rng(seed)
    assert isinstance(rng.bit_generator, np.random.PCG64)
    assert rng.bit_generator.state == np.random.PCG64(ss).state
    whole = rng.random(50)
    # 50 floats moved the generator 50 draws on, and any window is reached by advance
    assert rng.bit_generator.state == np.random.PCG64(ss).advance(50).state
    assert np.array_equal(strip_specimen._draws(ss, 17, 20), whole[17:37])


CASES = [  # nx, ny, size, rank, halo, disorder
    (6, 5, 1, 0, 2, 0.5),
    (7, 12, 3, 0, 2, 1.0),
    (7, 12, 3, 1, 2, 0.3),
    (7, 12, 3, 2, 4, 1.0),
    (5, 20, 4, 2, 3, 0.7),
    (9, 10, 2, 1, 0, 1.0),
    (4, 9, 3, 1, 3, 0.0),
]


@pytest.mark.parametrize("nx, ny, size, rank, halo, disorder", CASES)
@pytest.mark.parametrize("seed", SEEDS, ids=["0", "12345", "spawned"])
def test_a_strip_is_the_serial_slice(nx, ny, size, rank, halo, disorder, seed):
    ref = generate(nx, ny, disorder, seed, 1.3, 0.8)
    lay = Layout(nx, ny, size, rank, halo)
    pos, cell = generate_local(lay, disorder, seed, 1.3, 0.8)
    assert pos.shape == (lay.n, 2) and cell.dtype == np.int64
    assert np.array_equal(pos, ref.positions[lay.g0:lay.g1])
    assert np.array_equal(cell, ref.cell[lay.g0:lay.g1])


def _counting_close_pairs(monkeypatch):
    calls = []
    real = strip_specimen.close_pairs

    def counted(*args):
        calls.append(len(args[0]))
        return real(*args)

    monkeypatch.setattr(strip_specimen, "close_pairs", counted)
    return calls


@pytest.mark.parametrize("nx, ny, disorder, ax, ay, dmin, seed", [
    (20, 20, 1.0, 1.0, 1.0, 0.3, 0),
    (20, 20, 1.0, 1.0, 1.0, 0.3, SEEDS[2]),
    (15, 18, 0.8, 1.3, 0.8, 0.35, 3),
    (12, 16, 1.6, 1.0, 1.0, 0.2, 9),   # disorder > 1: particles leave their cells
])
def test_one_strip_redraws_like_the_serial_specimen(monkeypatch, nx, ny, disorder, ax, ay, dmin, seed):
    ref = generate(nx, ny, disorder, seed, ax, ay, dmin)
    plain = generate(nx, ny, disorder, seed, ax, ay, 0.0)
    assert not np.array_equal(ref.positions, plain.positions)     # the serial specimen did redraw
    calls = _counting_close_pairs(monkeypatch)
    pos, cell = generate_local(Layout(nx, ny, 1, 0, 3), disorder, seed, ax, ay, dmin)
    assert np.array_equal(pos, ref.positions) and np.array_equal(cell, ref.cell)
    # several rounds, the later ones searching only around the redrawn particles
    assert len(calls) >= 3 and calls[0] == nx * ny and max(calls[1:]) < nx * ny


@pytest.mark.parametrize("disorder, ax, ay, dmin, size, rank", [
    (1.0, 1.0, 1.0, 0.45, 1, 0), (0.9, 1.3, 0.8, 0.5, 3, 1), (1.6, 1.0, 1.0, 0.3, 3, 2), (1.0, 0.7, 1.2, 0.5, 2, 0)])
def test_after_a_round_the_search_around_the_redrawn_finds_every_close_pair(disorder, ax, ay, dmin, size, rank):
    """A specimen with no close pair, some of its particles moved (as a round does):
    every close pair now has a moved end, and the search in the cells around the moved
    ones finds the same later ends as the search of the whole strip."""
    nx, ny = 40, 40
    lay = Layout(nx, ny, size, rank, 4)
    pos = generate(nx, ny, disorder, 1, ax, ay, dmin).positions[lay.g0:lay.g1].copy()
    rng = np.random.default_rng(2)
    moved = np.flatnonzero(rng.random(lay.n) < 0.15)
    j, i = np.divmod(moved + lay.g0, nx)
    pos[moved, 0] = (i + 0.5 + disorder * (rng.random(len(moved)) - 0.5)) * ax
    pos[moved, 1] = (j + 0.5 + disorder * (rng.random(len(moved)) - 0.5)) * ay
    reach = (strip_specimen._reach(dmin, ax, disorder), strip_specimen._reach(dmin, ay, disorder))
    whole = strip_specimen._owned_close_ends(pos, lay, nx * ax, dmin, None, reach)
    around = strip_specimen._owned_close_ends(pos, lay, nx * ax, dmin, moved, reach)
    assert len(whole) > 8 and np.array_equal(around, whole)


@pytest.mark.parametrize("reach, size, rank", [((1, 1), 1, 0), ((2, 1), 3, 1), ((1, 3), 3, 2), ((4, 2), 2, 0)])
def test_the_cells_around_are_those_within_reach_periodic_in_x(reach, size, rank):
    nx, ny = 7, 18
    lay = Layout(nx, ny, size, rank, 3)
    members = np.union1d(np.flatnonzero(np.random.default_rng(sum(reach)).random(lay.n) < 0.1), [nx])  # (0, j)
    got = strip_specimen._around(members, lay, reach)
    jm, im = np.divmod(members + lay.g0, nx)
    jl, il = np.divmod(np.arange(lay.g0, lay.g1), nx)
    di = np.abs(il[:, None] - im[None, :])
    near = (np.minimum(di, nx - di) <= reach[0]) & (np.abs(jl[:, None] - jm[None, :]) <= reach[1])
    assert np.array_equal(got, np.flatnonzero(near.any(axis=1)))
    assert np.any(il[got] == nx - 1)       # across the seam from (0, j)


def test_the_redraw_limit_is_the_serial_one():
    with pytest.raises(InputError, match="specimen.min_distance = 1.2: no arrangement found") as serial:
        generate(4, 4, 0.1, 0, min_distance=1.2)
    with pytest.raises(InputError) as local:
        generate_local(Layout(4, 4, 1, 0, 3), 0.1, 0, min_distance=1.2)
    assert str(local.value) == str(serial.value)


def test_a_strip_of_a_huge_specimen_takes_memory_of_the_strip_only():
    lay = Layout(10_000, 10_000, 1000, 500, 3)          # 10^8 particles, 1.6 10^5 local
    ref_seed = 5
    tracemalloc.start()
    pos, cell = generate_local(lay, 1.0, ref_seed)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 20 * lay.n * 8                        # (12 n doubles; the whole specimen: 3.2 GB)
    rng = np.random.default_rng(ref_seed)
    for _ in range(lay.g0 // 10**6):                    # the stream up to particle g0, in pieces
        rng.random(10**6)
    xi = rng.random(lay.g0 % 10**6 + 3)[-3:]
    assert np.array_equal(pos[:3, 0], (cell[:3, 0] + 0.5 + (xi - 0.5)) * 1.0)


class _Comm:
    """The rank and size of a communicator (the checks made before any message)."""

    def __init__(self, size, rank):
        self.size, self.rank = size, rank

    def Get_size(self):
        return self.size

    def Get_rank(self):
        return self.rank


def test_bad_seeds_and_values_are_refused():
    lay = Layout(6, 6, 1, 0, 2)
    with pytest.raises(ValueError, match="specimen.seed: a Generator cannot be split"):
        generate_local(lay, 0.5, np.random.default_rng(0))
    with pytest.raises(InputError, match="specimen.seed"):
        generate_local(lay, 0.5, -3)
    with pytest.raises(InputError, match="specimen.min_distance"):
        generate_local(lay, 0.5, 0, min_distance=-0.1)
    with pytest.raises(InputError, match="specimen.disorder"):
        generate_local(lay, float("nan"), 0)
    with pytest.raises(ValueError, match="pass the communicator"):
        generate_local(Layout(6, 12, 2, 1, 2), 1.0, 0, min_distance=0.3)
    with pytest.raises(ValueError, match="is not the layout's"):
        generate_local(lay, 0.5, 0, comm=_Comm(2, 1))
    for rank in (0, 1):     # on every rank (none may go on to the collective rounds alone)
        with pytest.raises(InputError, match="more than the 0 ghost rows"):   # a close pair can span 2 rows
            generate_local(Layout(6, 12, 2, rank, 0), 1.0, 0, min_distance=0.3, comm=_Comm(2, rank))
    pos = generate_local(Layout(6, 12, 1, 0, 1), 1.0, 0, min_distance=0.3)[0]   # one strip: no ghosts needed
    assert np.array_equal(pos, generate(6, 12, 1.0, 0, min_distance=0.3).positions)


def test_a_positions_file_read_without_mpi(tmp_path):
    ref = generate(8, 9, 0.9, 3, 1.0, 1.0, 0.2)
    path = str(tmp_path / "p.csv")
    write_positions(path, ref)
    assert positions_grid(path) == (8, 9)
    lay = Layout(8, 9, 3, 1, 2)
    pos, cell = scatter_positions(path, lay, None, min_distance=0.2)
    assert np.array_equal(pos, ref.positions[lay.g0:lay.g1]) and np.array_equal(cell, ref.cell[lay.g0:lay.g1])
    with pytest.raises(InputError, match="layout of rank 0 is 8 x 10"):
        scatter_positions(path, Layout(8, 10, 1, 0, 2), None)
    with pytest.raises(InputError, match="no such file"):
        positions_grid(str(tmp_path / "missing.csv"))


SCRIPT = """
import sys
import numpy as np
from mpi4py import MPI
from ncdtruss.errors import InputError
from ncdtruss.specimen import generate, write_positions
from ncdtruss.strips import Halo, Layout
from ncdtruss.strip_specimen import generate_local, positions_grid, scatter_positions

comm = MPI.COMM_WORLD
r, size = comm.Get_rank(), comm.Get_size()


def check():
    nx, ny, halo, dmin = 24, 30, 3, 0.3
    lay = Layout(nx, ny, size, r, halo)
    for seed, ax, ay in ((5, 1.0, 1.0), (np.random.SeedSequence(11, spawn_key=(2,)), 1.2, 0.9)):
        ref = generate(nx, ny, 1.0, seed, ax, ay, dmin * min(ax, ay))
        plain = generate(nx, ny, 1.0, seed, ax, ay, 0.0)
        pos, cell = generate_local(lay, 1.0, seed, ax, ay, dmin * min(ax, ay), comm)
        mine = ref.positions[lay.g0:lay.g1]
        assert np.array_equal(pos, mine), (r, np.flatnonzero((pos != mine).any(axis=1)) + lay.g0)
        assert np.array_equal(cell, ref.cell[lay.g0:lay.g1])
        # redraws happened, some of them on ghosts (applied by a process that does not own them)
        moved = np.any(ref.positions != plain.positions, axis=1)[lay.g0:lay.g1]
        ghost = ~lay.owned_mask()
        assert comm.allreduce(int(moved[ghost].sum())) > 0
        # the ghost exchange fills the ghosts with their owners' values
        h = Halo(lay, comm)
        a, c = pos.copy(), cell.copy()
        a[ghost], c[ghost] = np.nan, -1
        h.exchange(a), h.exchange(c)
        assert np.array_equal(a, pos) and np.array_equal(c, cell)

    path = sys.argv[1]
    if r == 0:
        write_positions(path, ref)
    comm.Barrier()
    assert positions_grid(path, ax, ay, comm) == (nx, ny)
    p2, c2 = scatter_positions(path, lay, comm, ax, ay, dmin * min(ax, ay))
    assert np.array_equal(p2, ref.positions[lay.g0:lay.g1]) and np.array_equal(c2, ref.cell[lay.g0:lay.g1])
    try:
        positions_grid(path + ".missing", ax, ay, comm)
        raise AssertionError("no error")
    except InputError as e:
        assert "no such file" in str(e)
    oks = comm.gather(f"OK {r}", root=0)     # one writer: the ranks' lines would interleave
    if r == 0:
        print("\\n".join(oks), flush=True)


try:
    check()
except BaseException:
    import traceback
    traceback.print_exc()
    sys.stderr.flush()
    comm.Abort(1)   # the other ranks may wait in a collective
"""


@pytest.mark.skipif(shutil.which("mpiexec") is None, reason="no mpiexec")
@pytest.mark.parametrize("ranks", [2, 3])
def test_strips_on_mpi_ranks_are_the_serial_specimen(tmp_path, ranks):
    script = tmp_path / "strips.py"
    script.write_text(textwrap.dedent(SCRIPT))
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    p = subprocess.run(["mpiexec", "-n", str(ranks), sys.executable, str(script), str(tmp_path / "p.csv")],
                       capture_output=True, text=True, env=env, timeout=60)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-3000:]
    assert p.stdout.splitlines() == [f"OK {r}" for r in range(ranks)], p.stdout
