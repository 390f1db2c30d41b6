"""A network read from a file (``specimen.network``) runs on strips under MPI, nothing
replicated: its particles laid out by height (ncdtruss.strip_network), every id the user
sees the file's. The 2-rank run is the serial run of the same file: records to the
tolerance of tests/test_mpi.py, the same events in the same order (in file ids), the same
positions.csv, series pieces that make the serial states, a restart from a checkpoint on
strips equal to the uninterrupted run. And the generalized Layout / Halo, serially."""
import shutil
import subprocess
import sys

import numpy as np
import pytest

from ncdtruss.errors import InputError
from ncdtruss.io.files import read_records, read_summary, read_table
from ncdtruss.strips import Halo, Layout, network_ranges

from test_mpi import ENV, _run, with_final_state_check   # (the same environment, command and checks as the grid's)

mpi_only = pytest.mark.skipif(shutil.which("mpiexec") is None, reason="no mpiexec")


def shuffled_network(path, sets=("specimen.nx=12", "specimen.ny=14"), seed=5, prestress=0.999):
    """A generated specimen written as a network file with its particles in a shuffled
    order (file ids not sorted by height), its rest lengths ``prestress`` x its lengths,
    and one bond longer than R (a pair between R and 1.3 R that is no bond). Returns
    (the long bond's length / R, the number of bonds, the file id of each generated
    particle)."""
    from ncdtruss.bonds import initial_bonds, interaction_radius, pairs_within
    from ncdtruss.config import load
    from ncdtruss.driver import make_specimen
    from ncdtruss.io.mesh import write_network

    cfg = load(None, list(sets)).validate()
    sp = make_specimen(cfg)
    radius = interaction_radius(cfg.specimen.connectivity, cfg.specimen.ax, cfg.specimen.ay)
    b = initial_bonds(sp.positions, sp.period0, radius)
    i, j, s, d = pairs_within(sp.positions, sp.period0, 1.3 * radius)
    far = np.flatnonzero(d > radius)
    k = far[len(far) // 2]
    bi, bj, bs = np.r_[b.i, i[k]], np.r_[b.j, j[k]], np.r_[b.shift, s[k]]
    d0 = np.r_[b.d0, d[k]] * prestress
    perm = np.random.default_rng(seed).permutation(sp.n)      # file point q is particle perm[q]
    fid = np.empty_like(perm)
    fid[perm] = np.arange(sp.n)
    fi, fj, fs = fid[bi], fid[bj], bs.copy()
    swap = fi > fj
    fi[swap], fj[swap], fs[swap] = fj[swap], fi[swap], -fs[swap]
    write_network(str(path), sp.positions[perm], sp.period0, fi, fj, fs, d0, bottom=fid[sp.bottom],
                  top=fid[sp.top])
    return d[k] / radius, len(bi), fid


# -- the layout, serially -------------------------------------------------------------------------

class _Two:
    """A communicator of ``size`` processes for Halo's set-up (no message is sent)."""

    def __init__(self, size):
        self.size = size

    def Get_size(self):
        return self.size


def _halo_pairs_match(layouts):
    """What each process sends up (down) are the global ids its neighbour receives below
    (above), and those are exactly the neighbour's ghosts on that side."""
    for r in range(len(layouts) - 1):
        a, b = layouts[r], layouts[r + 1]
        ha, hb = Halo(a, _Two(len(layouts))), Halo(b, _Two(len(layouts)))
        up = np.arange(a.n)[ha.send_up] + a.g0
        got = np.arange(b.n)[hb.recv_down] + b.g0
        assert np.array_equal(up, got) and np.array_equal(got, np.arange(b.g0, b.own0))
        down = np.arange(b.n)[hb.send_down] + b.g0
        assert np.array_equal(down, np.arange(a.n)[ha.recv_up] + a.g0)
        assert np.array_equal(down, np.arange(a.own1, a.g1))


@pytest.mark.parametrize("nx,ny,size,halo", [(7, 20, 3, 4), (5, 13, 2, 6), (4, 9, 1, 3)])
def test_a_layout_of_ranges_is_the_grid_layout(nx, ny, size, halo):
    grid = [Layout(nx, ny, size, r, halo) for r in range(size)]
    starts = grid[0].starts
    assert np.array_equal(starts, grid[0].row_lo * nx) and starts[-1] == nx * ny
    ranges = [Layout.from_ranges(starts, grid[0].local_lo, grid[0].local_hi, r, halo) for r in range(size)]
    for g, f in zip(grid, ranges):
        assert (g.g0, g.g1, g.own0, g.own1, g.n, g.n_global, g.owned, g.below, g.above) == \
               (f.g0, f.g1, f.own0, f.own1, f.n, f.n_global, f.owned, f.below, f.above)
        assert g.g0 == max(0, g.rows[0] - halo) * nx and g.g1 == min(ny, g.rows[1] + halo) * nx
        assert f.nx is None and np.array_equal(f.owner_of([g.own0, g.own1 - 1]), [g.rank, g.rank])
    if size > 1:
        _halo_pairs_match(grid)
        _halo_pairs_match(ranges)
        h = Halo(grid[1], _Two(size))      # the grid's numbers: halo rows of nx particles each way
        assert h.send_down.stop - h.send_down.start == halo * nx == h.recv_down.stop - h.recv_down.start


def test_network_ranges_hold_the_ghost_band_and_refuse_thin_strips():
    y = np.sort(np.random.default_rng(1).uniform(0.0, 30.0, 600))
    starts, lo, hi = network_ranges(y, 3, 2.5)
    assert np.array_equal(starts, [0, 200, 400, 600])
    for r in range(3):
        ghosts = np.r_[lo[r]:starts[r], starts[r + 1]:hi[r]]
        own = y[starts[r]:starts[r + 1]]
        assert np.all((y[ghosts] >= own.min() - 2.5) & (y[ghosts] <= own.max() + 2.5))
        outside = np.r_[0:lo[r], hi[r]:600]          # everything else is farther than the band
        assert np.all((y[outside] < own.min() - 2.5) | (y[outside] > own.max() + 2.5))
    layouts = [Layout.from_ranges(starts, lo, hi, r, 2.5) for r in range(3)]
    _halo_pairs_match(layouts)
    # strips of about 30/7 = 4.3 are thinner than a band of 5 on the middle ones: at most 6 processes
    with pytest.raises(InputError, match=r"specimen.network = 'net.vtu': 600 particles over 7 processes "
                                         r"give strips .* thinner than the ghost band of 5 .*use at most (\d) "
                                         "processes") as e:
        network_ranges(y, 7, 5.0, "net.vtu")
    most = int(str(e.value).split("use at most ")[1].split()[0])
    network_ranges(y, most, 5.0)                       # (what it allows works)
    with pytest.raises(InputError):
        network_ranges(y, most + 1, 5.0)


# -- on two processes ------------------------------------------------------------------------------

RUNS = {
    "relaxed": ["scheme.name=relaxed", "load.increments=30"],
    "event": ["scheme.name=event"],     # (serially through the batch engine)
    "staggered-strain": ["load.control=strain", "scheme.name=staggered", "load.increments=40"],
}
# (case, processes, the generated specimen written as the network)
EQUALITY = [("relaxed", 2, ()), ("event", 2, ()), ("staggered-strain", 2, ()),
            ("relaxed", 3, ("specimen.nx=12", "specimen.ny=30"))]


@mpi_only
@pytest.mark.parametrize("case,ranks,grid", EQUALITY)
def test_a_shuffled_prestressed_network_on_strips_is_the_serial_run(tmp_path, case, ranks, grid):
    """On two processes, and on three (a middle strip has ghosts of both neighbours)."""
    import test_mpi

    longest, nbonds, _ = shuffled_network(tmp_path / "net.vtu", *([grid] if grid else []))
    assert longest > 1.05                                # a bond longer than R
    sets = [f"specimen.network={tmp_path / 'net.vtu'}"] + RUNS[case]
    _run(tmp_path / "serial", sets)
    p = _run(tmp_path / "mpi", sets, ranks=ranks)
    assert p.stdout == ""
    sa, sb = read_summary(str(tmp_path / "serial")), read_summary(str(tmp_path / "mpi"))
    assert sb["distribution"] == "strips" and sb["processes"] == ranks and sa["processes"] == 1
    assert sa["initial_bonds"] == sb["initial_bonds"] == nbonds
    assert sa["detachments"] == sb["detachments"] > 50 and sa["attachments"] == sb["attachments"] > 50
    assert sa["outcome"] == sb["outcome"] == "completed"
    ra, rb = read_records(str(tmp_path / "serial")), read_records(str(tmp_path / "mpi"))
    assert ra["U"][0] > 1e-6 * abs(ra["U"]).max() and ra["load"][0] == 0.0   # prestressed: energy at zero load
    # (the batch engine counts its Newton iterations its own way)
    test_mpi.assert_same_records(ra, rb, 1e-8 if case == "event" else 1e-10, its=case != "event")
    ea, eb = read_table(str(tmp_path / "serial" / "events.csv")), read_table(str(tmp_path / "mpi" / "events.csv"))
    assert len(ea["i"]) > 100
    for k in ("state", "kind", "i", "j", "shift", "avalanche"):
        assert np.array_equal(np.asarray(ea[k]), np.asarray(eb[k])), k
    for k in ("d", "d0", "load"):
        assert np.allclose(np.asarray(ea[k], float), np.asarray(eb[k], float), rtol=1e-8, atol=1e-12), k
    assert (np.asarray(eb["i"]) < np.asarray(eb["j"])).all()
    for k in ("horizontal_bond_fraction", "detached_horizontal_fraction", "attached_horizontal_fraction",
              "min_rest_length", "stiffness_contrast"):
        assert sa[k] == pytest.approx(sb[k], rel=1e-12), k
    with open(tmp_path / "serial" / "positions.csv") as fa, open(tmp_path / "mpi" / "positions.csv") as fb:
        assert fa.read() == fb.read()                  # the file's order, not the strips' height order


NETWORK_STRIP_SCRIPT = """
import sys
import numpy as np
from ncdtruss._petsc import get_petsc
from ncdtruss.config import load
from ncdtruss.execute import make_run
from ncdtruss.driver import make_specimen

world = get_petsc().COMM_WORLD
mpi = world.tompi4py()
cfg = load(None, ["specimen.network=" + sys.argv[1], "scheme.name=relaxed", "load.increments=4"]).validate()
run = make_run(cfg, comm=world)
v, lay = run.view, run.view.layout
whole = make_specimen(cfg)   # (the serial specimen, for the comparison only)
n = whole.n
# this process holds its particles by height (owned and ghosts): the file's positions of its file ids
assert type(run).__name__ == "StripRun" and lay.nx is None
assert v.n < 0.8 * n, (v.n, n)
fid = v.ids.fid
assert np.array_equal(v.positions, whole.positions[fid])
y = v.positions[:, 1]
assert (np.diff(y) >= 0).all()                            # sorted by height
own = np.flatnonzero(v.owned_mask)
everyone = np.sort(np.concatenate(mpi.allgather(fid[own])))
assert np.array_equal(everyone, np.arange(n))             # each particle owned once
# the ghosts are the particles within the band of the owned ones, all of them
band = lay.halo
near = np.flatnonzero((whole.positions[:, 1] >= y[own].min() - band) & (whole.positions[:, 1] <= y[own].max() + band))
assert np.array_equal(np.sort(fid), near)
# the rows: the file's, counted over the processes
assert mpi.allreduce(len(v.top)) == len(whole.top) == v.ntop and mpi.allreduce(len(v.bottom)) == len(whole.bottom)
assert set(fid[v.top_all]) == set(whole.top) & set(fid)
# the bonds with an owned end, with the file's rest lengths; counted once they are the file's
b = run.initial_bonds
assert (b.i < b.j).all() and (np.diff(b.keys(v.n)) > 0).all()
assert len(b) < 0.8 * len(whole.bonds)
mine = v.owned_bonds(b)
got = v.ids.bonds(b.take(mine))
keys = np.concatenate(mpi.allgather(got.keys(n)))
d0 = np.concatenate(mpi.allgather(got.d0))
ref = whole.bonds
order = np.argsort(keys)
assert np.array_equal(keys[order], np.sort(ref.keys(n)))
assert np.array_equal(d0[order], ref.d0[np.argsort(ref.keys(n))])
assert (v.with_owned_end(b.i, b.j)).all()
res = run.run()
if world.getRank() == 0:
    print("OK", res.summary["outcome"], res.summary["distribution"], res.summary["particles"])
# the final state in the file's ids: the processes' parts together are the serial result's
#FINAL_STATE

# the decisions of one process are every process's, and name the file's ids: two top-row
# particles out of the solve (the top row is the last process's) end the run, named by the
# one the serial run names (the first in the top row, sorted by x), not the smaller id
from mpi4py import MPI
from ncdtruss.stages import no_load_path, nonfinite_where
from ncdtruss.state import RunEnded

problem, _ = run.topology.get(run.state)
named = -1
if len(v.top) >= 2:
    row = v.top[np.argsort(v.top_order[v.top])]            # in x order; a pair whose file ids go down
    k = int(np.flatnonzero(np.diff(v.ids.of(row)) < 0)[0])
    problem.dm.active[row[k:k + 2]] = False
    named = int(v.ids.of(row[k:k + 1])[0])                # (the larger file id of the two)
named = mpi.allreduce(named, op=MPI.MAX)
assert named >= 0
reasons = []
x = run.state.x.copy()
if lay.g1 < lay.n_global:               # the ghosts above come down 3 (R = 1.56): within reach
    x[lay.n - lay.above:, 1] -= 3.0
for check in (lambda: no_load_path(run, run.state, problem, 0.001), lambda: run.check_reach(x),
              lambda: run.check_reach(run.state.x)):
    try:
        check()
        reasons.append("none")
    except RunEnded as e:
        reasons.append(e.reason)
got = mpi.allgather(reasons)
assert got[0] == got[1], got
assert f"top-row particle {named} lost its load path" in got[0][0], got
assert "ghost band" in got[0][1] and got[0][2] == "none", got
# a non-finite position on the last process, named by its file id on every process
st = run.state
last = world.getRank() == world.getSize() - 1
own = np.flatnonzero(v.owned_mask)
if last:
    st.x[own[5]] = np.nan
said = mpi.allgather(nonfinite_where(st, run))
fid5 = mpi.allreduce(int(v.ids.of(own[5:6])[0]) if last else -1, op=MPI.MAX)
assert said[0] == said[1] == f": particle {fid5} has a non-finite position", said
if world.getRank() == 0:
    print("OK decisions")
"""


@mpi_only
def test_a_network_strip_holds_only_its_part(tmp_path):
    """Each process holds its particles by height and their ghosts (the file's positions of
    its file ids), the bonds with an owned end with the file's rest lengths; its result's
    final state, its decisions and its messages are in the file's ids."""
    shuffled_network(tmp_path / "net.vtu", sets=("specimen.nx=16", "specimen.ny=24"))
    script = tmp_path / "strip.py"
    script.write_text(with_final_state_check(NETWORK_STRIP_SCRIPT, 1e-10, 1e-12))
    p = subprocess.run(["mpiexec", "-n", "2", sys.executable, str(script), str(tmp_path / "net.vtu")],
                       capture_output=True, text=True, env=ENV, timeout=600, cwd=str(tmp_path))
    assert p.returncode == 0, p.stderr[-2000:]
    assert "OK completed strips 384" in p.stdout and "OK final" in p.stdout and "OK decisions" in p.stdout, p.stdout


@mpi_only
def test_a_network_on_strips_writes_pieces_that_make_the_serial_states(tmp_path):
    """The pieces of a network's series (each rank: its owned particles, the bonds whose
    first particle in the file's ids it owns) put together are the serial run's drawing
    of the same network: the same points in the file's ids, bonds, fields."""
    pv = pytest.importorskip("pyvista")
    from ncdtruss.io.mesh import read_state
    from ncdtruss.io.series import Series

    shuffled_network(tmp_path / "net.vtu")
    sets = [f"specimen.network={tmp_path / 'net.vtu'}", "scheme.name=relaxed", "load.increments=10"]
    _run(tmp_path / "serial", sets, args=["--write", "vtu,xdmf"])
    _run(tmp_path / "mpi", sets, ranks=2, args=["--write", "vtu,xdmf", "--topology-changes"])
    serial, mpi = Series(str(tmp_path / "serial" / "network.pvd")), Series(str(tmp_path / "mpi" / "network.pvd"))
    xdmf = Series(str(tmp_path / "mpi" / "network.xdmf"))
    assert set(serial.states) <= set(mpi.states) and len(serial.states) > 10 and xdmf.states == mpi.states
    n = read_summary(str(tmp_path / "serial"))["particles"]
    seen = set()
    for rank in (0, 1):
        piece = pv.read(str(tmp_path / "mpi" / "vtu" / f"network_{serial.states[-1]:06d}_p{rank}.vtu"))
        gid, dup = np.asarray(piece.point_data["global_point_id"]), np.asarray(piece.point_data["vtkGhostType"])
        mine = set(gid[(dup == 0) & (gid < n)].tolist())
        assert not mine & seen and len(mine) > 0.3 * n     # (owned by height: not a range of file ids)
        seen |= mine
    assert seen == set(range(n))
    for k in serial.states:
        got, ref, whole = mpi.read(k), serial.read(k), xdmf.read(k)
        assert np.array_equal(got.points, whole.points)
        assert np.array_equal(got.cells_dict[pv.CellType.LINE], ref.cells_dict[pv.CellType.LINE]), k
        assert set(got.point_data.keys()) == set(ref.point_data.keys())
        assert set(got.cell_data.keys()) == set(ref.cell_data.keys())
        for data, rdata in ((got.point_data, ref.point_data), (got.cell_data, ref.cell_data)):
            for name in data.keys():
                a, r = np.asarray(data[name]), np.asarray(rdata[name])
                if a.dtype.kind == "f":
                    assert np.allclose(a, r, rtol=1e-9, atol=1e-12), (k, name)
                else:
                    assert np.array_equal(a, r), (k, name)
        assert np.allclose(got.points, ref.points, rtol=1e-10, atol=1e-12)
    a, b = read_state(str(tmp_path / "serial"), "last"), read_state(str(tmp_path / "mpi"), "last")
    assert np.array_equal(a.i, b.i) and np.array_equal(a.j, b.j) and np.array_equal(a.shift, b.shift)
    assert np.allclose(a.positions, b.positions, rtol=1e-10, atol=1e-12)
    assert np.array_equal(a.d0, b.d0) or np.allclose(a.d0, b.d0, rtol=1e-12)


@mpi_only
@pytest.mark.parametrize("case,cut", [("relaxed", 13), ("event", 9)])
def test_a_network_on_strips_restarts_from_its_checkpoint(tmp_path, case, cut):
    """Each process checkpoints its strip of the network; the restart reads the file and
    lays it out again (the same strips), and continues to the uninterrupted run's records
    and events."""
    import test_mpi

    shuffled_network(tmp_path / "net.vtu")
    sets = [f"specimen.network={tmp_path / 'net.vtu'}"] + RUNS[case]
    script = tmp_path / "cp.py"
    script.write_text(test_mpi.CHECKPOINT_SCRIPT)
    p = subprocess.run(["mpiexec", "-n", "2", sys.executable, str(script), str(tmp_path / "run"), str(cut), *sets],
                       capture_output=True, text=True, env=ENV, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    kind, outcome, _files = p.stdout.split(" ", 2)
    assert kind == "StripRun" and outcome == "completed"
    full, again = np.load(tmp_path / "run" / "full.npz"), np.load(tmp_path / "run" / "again.npz")
    assert len(full["r.state"]) == len(again["r.state"]) > cut and full["r.detachments"][-1] > 20
    tol = 1e-8 if case == "event" else 1e-10
    test_mpi.assert_same_records({k[2:]: full[k] for k in full.files if k.startswith("r.")},
                                 {k[2:]: again[k] for k in full.files if k.startswith("r.")}, tol)
    for k in full.files:
        if k.startswith("e.") and full[k].dtype.kind != "f":
            assert np.array_equal(full[k], again[k]), k
        elif k.startswith("e."):
            assert np.abs(full[k] - again[k]).max() <= tol * (np.abs(full[k]).max() or 1.0), k
    # and the events are those of the serial run of the file, in its ids
    _run(tmp_path / "serial", sets)
    ea = read_table(str(tmp_path / "serial" / "events.csv"))
    for k in ("i", "j", "shift", "state"):
        assert np.array_equal(np.asarray(ea[k]), full["e." + k]), k


@mpi_only
def test_a_network_too_flat_for_its_processes_is_a_clear_error(tmp_path):
    """Strips thinner than the ghost band would need ghosts from beyond the neighbours: an
    InputError on every process, naming the field and how many processes the network takes."""
    shuffled_network(tmp_path / "flat.vtu", sets=("specimen.nx=12", "specimen.ny=6"))
    cmd = ["mpiexec", "-n", "3", sys.executable, "-m", "ncdtruss", "run", "-q", "-o", str(tmp_path / "out"),
           "--set", f"specimen.network={tmp_path / 'flat.vtu'}"]
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=300)
    assert p.returncode != 0
    assert "specimen.network" in p.stderr and "thinner than the ghost band" in p.stderr, p.stderr[-1500:]
    assert "use at most 2 processes" in p.stderr, p.stderr[-1500:]
    _run(tmp_path / "two", [f"specimen.network={tmp_path / 'flat.vtu'}", "load.increments=3"], ranks=2)
    assert read_summary(str(tmp_path / "two"))["distribution"] == "strips"


def test_the_events_of_an_older_strip_checkpoint_get_their_serial_keys():
    """A grid checkpoint on strips written before the log kept its ordering key and
    horizontal flag (11 columns) is given them at the restart: the pair key in global ids
    and the initial geometry's horizontal test; a block that has them is left alone."""
    from ncdtruss.bonds import pair_keys
    from ncdtruss.strip_run import _with_keys

    lay = Layout(4, 6, 2, 1, 2)

    class View:
        layout, n_global, period0 = lay, 24, 4.0
        g = np.arange(lay.g0, lay.g1)
        positions = np.column_stack([g % 4 + 0.5, g // 4 + 0.5])

    i, j, s = np.array([12, 13, 12]), np.array([13, 17, 15]), np.array([0, 0, -1])
    e = (np.zeros(3), np.zeros(3), np.zeros(3, int), i, j, s, np.ones(3), np.ones(3), np.zeros(3), np.ones(3, int),
         np.zeros(3, int))
    out = _with_keys(View, e)
    assert len(out) == 13 and all(a is b for a, b in zip(out[:11], e))
    assert np.array_equal(out[11], pair_keys(i, j, s, 24))
    assert np.array_equal(out[12], [1, 0, 1])         # (12, 15, -1): the image of 15 is left of 12
    assert _with_keys(View, out) is out


@mpi_only
def test_a_network_series_written_every_few_states_on_strips_is_the_serial_one(tmp_path):
    """With output.every > 1 the last state is written at the end from a snapshot taken
    when it was recorded; an attach-only update after it changes the bonds (and their
    keys in the serial order) before it is written. The pieces then still use the
    snapshot's keys (StripRun.bond_updates): the same states as the serial series, and
    the last one the serial last state (a hang on one rank, an IndexError on the other,
    before)."""
    pytest.importorskip("pyvista")
    from ncdtruss.io.mesh import read_state
    from ncdtruss.io.series import Series

    shuffled_network(tmp_path / "net.vtu", sets=("specimen.nx=12", "specimen.ny=14", "specimen.seed=3"), seed=11)
    sets = [f"specimen.network={tmp_path / 'net.vtu'}", "scheme.name=relaxed", "load.increments=30"]
    _run(tmp_path / "serial", sets, args=["--write", "vtu", "--every", "7"])
    _run(tmp_path / "mpi", sets, ranks=2, args=["--write", "vtu", "--every", "7"])
    a, b = Series(str(tmp_path / "serial" / "network.pvd")), Series(str(tmp_path / "mpi" / "network.pvd"))
    assert a.states == b.states and len(a.states) > 5 and a.states[-1] % 7 != 0
    for k in (a.states[1], a.states[-1]):
        x, y = a.read(k), b.read(k)
        assert np.allclose(np.asarray(x.points), np.asarray(y.points), rtol=1e-10, atol=1e-12), k
        for name in ("bond_i", "bond_j", "bond_shift", "born"):
            assert np.array_equal(np.asarray(x.cell_data[name]), np.asarray(y.cell_data[name])), (k, name)
    s, m = read_state(str(tmp_path / "serial"), "last"), read_state(str(tmp_path / "mpi"), "last")
    assert np.array_equal(s.i, m.i) and np.array_equal(s.j, m.j) and np.array_equal(s.shift, m.shift)


@mpi_only
def test_a_network_compacted_to_runaway_on_strips_ends_as_the_serial_run(tmp_path):
    """A network flowing at fixed load until runaway (relaxed, after_leaving): its strips'
    reach check (the ghosts of the band's outer row height must stay 1.22 R from every owned
    particle) must allow the compaction a grid's ghost rows allow, so the run ends as the
    serial one does, with the same records and events (with a band of one row height above
    1.3 times the search radius it ended early, with 'solver_failure')."""
    import test_mpi

    shuffled_network(tmp_path / "net.vtu")
    sets = [f"specimen.network={tmp_path / 'net.vtu'}", "scheme.name=relaxed", "load.increments=30",
            "scheme.reattach=after_leaving"]
    cmd = lambda out: [sys.executable, "-m", "ncdtruss", "run", "-q", "-o", str(out)] + \
        sum((["--set", s] for s in sets), [])
    a = subprocess.run(cmd(tmp_path / "serial"), capture_output=True, text=True, env=ENV, timeout=600)
    b = subprocess.run(["mpiexec", "-n", "2"] + cmd(tmp_path / "mpi"), capture_output=True, text=True, env=ENV,
                       timeout=600)
    sa, sb = read_summary(str(tmp_path / "serial")), read_summary(str(tmp_path / "mpi"))
    assert sa["outcome"] == "runaway" and a.returncode == 3
    assert (sb["outcome"], b.returncode) == (sa["outcome"], a.returncode), sb["reason"]
    assert sa["detachments"] == sb["detachments"] and sa["attachments"] == sb["attachments"]
    test_mpi.assert_same_records(read_records(str(tmp_path / "serial")), read_records(str(tmp_path / "mpi")))
    test_mpi.assert_same_events(tmp_path / "serial", tmp_path / "mpi")


def test_rank_0_splits_the_bonds_among_the_processes_with_one_sort():
    """The bonds each process receives (an end it owns, in pair-key order) from one sort of
    all of them equal the plain definition, process by process, across strips of any size
    (an empty strip included)."""
    from ncdtruss.bonds import pair_keys
    from ncdtruss.strip_network import bonds_by_owner

    rng = np.random.default_rng(11)
    n = 400
    i = rng.integers(0, n, 3000)
    j = np.minimum(i + rng.integers(1, 40, len(i)), n - 1)
    keep = i < j
    i, j = i[keep], j[keep]
    s = rng.integers(-1, 2, len(i))
    keys = pair_keys(i, j, s, n)
    _, first = np.unique(keys, return_index=True)          # (a network's bonds are distinct pairs)
    first = rng.permutation(first)                          # (in any file order)
    i, j, s = i[first], j[first], s[first]
    starts = np.array([0, 90, 90, 250, 251, n])
    got = bonds_by_owner(i, j, s, n, starts)
    assert len(got) == 5 and len(got[1]) == 0
    for q in range(5):
        a, b = starts[q], starts[q + 1]
        mine = np.flatnonzero(((i >= a) & (i < b)) | ((j >= a) & (j < b)))
        want = mine[np.argsort(pair_keys(i[mine], j[mine], s[mine], n), kind="stable")]
        assert np.array_equal(got[q], want), q
    assert sum(len(g) for g in got) > len(i)                # (the bonds across strips in two)
