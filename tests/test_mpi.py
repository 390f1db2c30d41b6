"""One specimen distributed over two MPI processes (``mpiexec -n 2 ncdtruss run``):
its records must equal the serial run's to 1e-10 (relative to each column's scale; the
event scheme's to 1e-8, its event loads being found to 1e-9 of the branch), its
events must be the same events, and only rank 0 writes, but for the time series' VTU
pieces, one per rank, which put together are the serial run's states."""
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from ncdtruss.io.files import read_records, read_summary, read_table

pytestmark = pytest.mark.skipif(shutil.which("mpiexec") is None, reason="no mpiexec")

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1", OMP_NUM_THREADS="1")


def _run(out, sets, ranks=None, args=()):
    cmd = [sys.executable, "-m", "ncdtruss", "run", "-q", "-o", str(out), *args]
    for s in sets:
        cmd += ["--set", s]
    if ranks:
        cmd = ["mpiexec", "-n", str(ranks)] + cmd
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    return p


CASES = {
    "relaxed-stress": ["scheme.name=relaxed"],  # the default specimen and cycle: MUMPS on 2 ranks, LU serial
    "staggered-strain": ["load.control=strain", "scheme.name=staggered", "specimen.nx=12",
                         "specimen.ny=16", "load.increments=40"],
    "gamg": ["solver.linear=gamg", "specimen.nx=12", "specimen.ny=12", "load.increments=30", "scheme.name=relaxed"],
    # the default scheme as a user runs it: serially through the batch engine, under MPI on
    # the scalar (SNES) path on strips
    "event-stress": ["scheme.name=event"],
    "event-strain": ["scheme.name=event", "load.control=strain", "load.increments=20", "specimen.nx=8",
                     "specimen.ny=12"],
}


# relative to each column's scale: the event scheme's event loads agree to its root
# tolerance (scheme.load_tol = 1e-9 of the branch), not to the solver's
TOLERANCE = {"event-stress": 1e-8, "event-strain": 1e-8}
# the serial run goes through the batch engine, which counts its Newton iterations its own way
BATCH = ("event-stress", "event-strain")


def assert_same_records(a, b, tol=1e-10, its=True):
    """Records (column -> array) equal to ``tol`` of each float column's scale, integers
    exactly, Newton's iteration counts within one (not compared without ``its``)."""
    assert len(a["state"]) == len(b["state"]) > 10
    for k in a:
        x, y = np.asarray(a[k]), np.asarray(b[k])
        if k == "newton_its":
            if not its:
                continue
            # solver work, not a result: the two LUs (MUMPS on two ranks, PETSc's serially)
            # round differently, which can move a convergence test by one iteration
            assert np.abs(x - y).max() <= 1 and abs(int(x.sum()) - int(y.sum())) <= 0.02 * x.sum(), k
        elif x.dtype.kind == "f":
            scale = np.abs(x).max() or 1.0
            assert np.abs(x - y).max() <= tol * scale, (k, np.abs(x - y).max() / scale)
        else:
            assert np.array_equal(x, y), k


def assert_same_events(dir_a, dir_b):
    """The same events in the same order (on strips each process logs its own bonds; the
    logs merged by update and serial bond order)."""
    ea, eb = read_table(str(dir_a / "events.csv")), read_table(str(dir_b / "events.csv"))
    for k in ("state", "kind", "i", "j", "shift"):
        assert np.array_equal(np.asarray(ea[k]), np.asarray(eb[k])), k


@pytest.mark.parametrize("case", sorted(CASES))
def test_two_ranks_give_the_serial_records(tmp_path, case):
    sets = CASES[case]
    _run(tmp_path / "serial", sets)
    p = _run(tmp_path / "mpi", sets, ranks=2)
    assert p.stdout == ""  # -q, and no rank prints anything else
    assert_same_records(read_records(str(tmp_path / "serial")), read_records(str(tmp_path / "mpi")),
                        TOLERANCE.get(case, 1e-10), its=case not in BATCH)
    assert_same_events(tmp_path / "serial", tmp_path / "mpi")
    sa, sb = read_summary(str(tmp_path / "serial")), read_summary(str(tmp_path / "mpi"))
    assert sa["processes"] == 1 and sb["processes"] == 2
    assert sb["distribution"] == "strips"     # (nothing replicated: ncdtruss.strip_run)
    # the processes wrote the initial positions in turn: the serial file
    with open(tmp_path / "serial" / "positions.csv") as fa, open(tmp_path / "mpi" / "positions.csv") as fb:
        assert fa.read() == fb.read()
    assert sa["detachments"] == sb["detachments"] > 0 and sa["outcome"] == sb["outcome"]


def test_two_ranks_write_the_series_in_pieces_that_make_the_serial_states(tmp_path):
    """On strips each rank writes its piece of every state (its own rows' particles, the
    bonds whose first particle it owns), to a VTU piece and to its own HDF5 file of the
    XDMF; no rank holds the whole state. The .pvtu VTK reads is the pieces' union; put
    back together by the global ids it is the XDMF's spatial collection of the same
    pieces, bit for bit, and the serial run's state: the same bonds in the same order, the
    same integer fields, floats to 1e-9."""
    pv = pytest.importorskip("pyvista")
    from ncdtruss.io.mesh import read_state
    from ncdtruss.io.series import Series

    # 13 rows over 2 processes: strips of 6 and 7 rows (not equal particle ranges)
    sets = ["scheme.name=relaxed", "specimen.nx=12", "specimen.ny=13", "load.increments=10"]
    _run(tmp_path / "serial", sets, args=["--write", "vtu,xdmf"])
    _run(tmp_path / "mpi", sets, ranks=2, args=["--write", "vtu,xdmf", "--topology-changes"])
    assert read_summary(str(tmp_path / "mpi"))["distribution"] == "strips"
    assert sorted(f for f in os.listdir(tmp_path / "mpi") if f.endswith(".h5")) == ["network_p0.h5", "network_p1.h5"]
    serial, mpi = Series(str(tmp_path / "serial" / "network.pvd")), Series(str(tmp_path / "mpi" / "network.pvd"))
    assert set(serial.states) <= set(mpi.states) and len(mpi.states) > 10
    assert all(f.endswith(f"vtu/network_{k:06d}.pvtu") for k, f in mpi.files.items())
    assert len(os.listdir(tmp_path / "mpi" / "vtu")) == 3 * len(mpi.states)
    xdmf = Series(str(tmp_path / "mpi" / "network.xdmf"))
    assert xdmf.states == mpi.states
    n = read_summary(str(tmp_path / "serial"))["particles"]
    ranges = {0: (0, 6 * 12), 1: (6 * 12, n)}
    for k in mpi.states:
        for rank in (0, 1):
            piece = pv.read(str(tmp_path / "mpi" / "vtu" / f"network_{k:06d}_p{rank}.vtu"))
            gid, dup = np.asarray(piece.point_data["global_point_id"]), np.asarray(piece.point_data["vtkGhostType"])
            lo, hi = ranges[rank]
            assert np.array_equal(gid[(dup == 0) & (gid < n)], np.arange(lo, hi))
            assert ((dup == 1) == ((gid < lo) | ((gid >= hi) & (gid < n)))).all()
            bi = np.asarray(piece.cell_data["bond_i"])
            assert ((bi >= lo) & (bi < hi)).all() and piece.field_data["state"][0] == k
        union = pv.read(mpi.files[k])
        assert union.n_points > n and union.point_data["vtkGhostType"].sum() > 0
        got, whole = mpi.read(k), xdmf.read(k)
        assert np.array_equal(got.points, whole.points)
        assert np.array_equal(got.cells_dict[pv.CellType.LINE], whole.cells_dict[pv.CellType.LINE])
        if k not in serial.states:         # (a topology change between the serial run's states)
            continue
        ref = serial.read(k)
        assert np.array_equal(got.cells_dict[pv.CellType.LINE], ref.cells_dict[pv.CellType.LINE])
        assert set(got.point_data.keys()) == set(ref.point_data.keys())
        assert set(got.cell_data.keys()) == set(ref.cell_data.keys())
        for data, other, rdata in ((got.point_data, whole.point_data, ref.point_data),
                                   (got.cell_data, whole.cell_data, ref.cell_data)):
            for name in data.keys():
                a = np.asarray(data[name])
                assert np.array_equal(a, np.asarray(other[name])), (k, name)
                if a.dtype.kind == "f":
                    assert np.allclose(a, np.asarray(rdata[name]), rtol=1e-9, atol=1e-12), (k, name)
                else:
                    assert np.array_equal(a, np.asarray(rdata[name])), (k, name)
        assert np.allclose(got.points, ref.points, rtol=1e-10, atol=1e-12)
        for name in ref.field_data.keys():
            assert got.field_data[name][0] == pytest.approx(ref.field_data[name][0], rel=1e-9, abs=1e-14), name
    a, b = read_state(str(tmp_path / "serial"), "last"), read_state(str(tmp_path / "mpi"), "last")
    assert np.array_equal(a.i, b.i) and np.array_equal(a.j, b.j) and np.array_equal(a.shift, b.shift)
    assert np.allclose(a.positions, b.positions, rtol=1e-10, atol=1e-12)


def with_final_state_check(script, rtol, atol):
    """``script`` (a strip run's, with ``res`` its result, ``cfg``, ``n``, ``mpi`` and
    ``world``) with its ``#FINAL_STATE`` line made the check that the processes' owned
    final states together are the serial run's: every particle once, its position (to
    rtol, atol), and the bonds by pair key (printing "OK final")."""
    return script.replace("#FINAL_STATE", f"""
ids = np.concatenate(mpi.allgather(res.particle_ids))
x = np.concatenate(mpi.allgather(res.positions))
fkeys = np.concatenate(mpi.allgather(res.bonds.keys(n)))
if world.getRank() == 0:
    from ncdtruss.driver import Run
    ref = Run(cfg).run()
    assert np.array_equal(np.sort(ids), np.arange(n))
    assert np.allclose(x[np.argsort(ids)], ref.positions, rtol={rtol}, atol={atol})
    assert np.array_equal(np.sort(fkeys), np.sort(ref.bonds.keys(n))) and ref.summary["detachments"] > 0
    print("OK final")
""")


STRIP_SCRIPT = """
import numpy as np
from ncdtruss._petsc import get_petsc
from ncdtruss.config import load
from ncdtruss.execute import make_run
from ncdtruss.bonds import initial_bonds
from ncdtruss.driver import make_specimen

PETSc = get_petsc()
world = PETSc.COMM_WORLD
mpi = world.tompi4py()
cfg = load(None, ["specimen.nx=20", "specimen.ny=30"]).validate()
run = make_run(cfg, comm=world)
v = run.view
whole = make_specimen(cfg)   # (the serial specimen, for the comparison only)
n = whole.n
# each process holds its strip: the owned rows and the ghost rows, the serial positions
assert v.n < 0.75 * n, (v.n, n)
lay = v.layout
assert np.array_equal(v.positions, whole.positions[lay.g0:lay.g1])
owned = mpi.allreduce(int(v.owned_mask.sum()))
assert owned == n
# the bonds with an owned end; counted once (by the owner of I) they are the serial bonds
ref = initial_bonds(whole.positions, whole.period0, run.radius)
b = run.initial_bonds
assert len(b) < 0.75 * len(ref)
own = v.owned_bonds(b)
keys = np.concatenate(mpi.allgather(((b.i[own] + lay.g0) * n + b.j[own] + lay.g0) * 3 + b.shift[own] + 1))
assert np.array_equal(np.sort(keys), np.sort(ref.keys(n)))
res = run.run()
if world.getRank() == 0:
    print("OK", res.summary["outcome"], res.summary["distribution"], res.summary["particles"])
# the final state in global ids: the processes' owned parts together are the serial result's
#FINAL_STATE

# a decision that only one process can see is taken by all: a top-row particle out of the
# solve (the top row is the last process's) ends the run everywhere, named by its global id
from ncdtruss.stages import no_load_path
from ncdtruss.state import RunEnded

problem, _ = run.topology.get(run.state)
lost = -1
if len(v.top):
    problem.dm.active[v.top[3]] = False
    lost = int(v.global_ids(v.top[3:4])[0])
lost = mpi.allreduce(lost, op=__import__("mpi4py").MPI.MAX)
reasons = []
for check in (lambda: no_load_path(run, run.state, problem, 0.001),
              lambda: run.check_reach(np.where(np.arange(v.n)[:, None] >= v.n - v.nx, run.state.x - [0, 3.0],
                                               run.state.x) if lay.local_rows[1] < lay.ny else run.state.x)):
    try:
        check()
        reasons.append("none")
    except RunEnded as e:
        reasons.append(e.reason)
got = mpi.gather(reasons, root=0)
if world.getRank() == 0:
    assert got[0] == got[1], got
    assert f"top-row particle {lost} lost its load path" in got[0][0], got
    assert "ghost rows" in got[0][1], got
    print("OK decisions")

# where a non-finite value is, named the same on every process by its global id: a NaN
# position on the last process only (one of its owned particles), then a bond of zero
# rest length there
from ncdtruss.stages import nonfinite_where

st = run.state
last = world.getRank() == world.getSize() - 1
own = np.flatnonzero(v.owned_mask)
if last:
    st.x[own[5]] = np.nan
said = mpi.allgather(nonfinite_where(st, run))
gid = mpi.allreduce(int(v.global_ids(own[5:6])[0]) if last else -1, op=__import__("mpi4py").MPI.MAX)
assert said[0] == said[1] == f": particle {gid} has a non-finite position", said
if last:
    st.x[own[5]] = v.positions[own[5]]
    k = int(np.flatnonzero(v.owned_bonds(st.bonds))[0])
    st.bonds.d0[k] = 0.0
    bi, bj = v.global_ids(st.bonds.i[k:k + 1])[0], v.global_ids(st.bonds.j[k:k + 1])[0]
said = mpi.allgather(nonfinite_where(st, run))
assert said[0] == said[1] and ", rest length 0" in said[0], said
if last:
    assert said[0].startswith(f": bond ({bi}, {bj}, shift "), said
if world.getRank() == 0:
    print("OK where")
"""


def test_a_run_on_strips_holds_only_its_strip(tmp_path):
    """Under mpiexec each process holds its rows and the ghost rows (the serial positions
    there), and the bonds with an owned end: counted once, they are the serial bonds; its
    result's final state is its owned part, in global ids."""
    script = tmp_path / "strips.py"
    script.write_text(with_final_state_check(STRIP_SCRIPT, 1e-8, 1e-10))   # (event scheme: root tolerance)
    p = subprocess.run(["mpiexec", "-n", "2", sys.executable, str(script)], capture_output=True, text=True,
                       env=ENV, timeout=600, cwd=str(tmp_path))
    assert p.returncode == 0, p.stderr[-2000:]
    for said in ("OK completed strips 600", "OK final", "OK decisions", "OK where"):
        assert said in p.stdout, said


CHECKPOINT_SCRIPT = """
import os, sys
import numpy as np
from ncdtruss._petsc import get_petsc
from ncdtruss.config import load
from ncdtruss.execute import make_run
from ncdtruss.io.checkpoint import CHECKPOINT, restore, save
from ncdtruss.io.files import write_run

out, cut, sets = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
world = get_petsc().COMM_WORLD


class CutAt:
    def on_increment(self, run, done, total):
        if done == cut:
            save(run, os.path.join(out, CHECKPOINT))


cfg = load(None, sets).validate()
os.makedirs(out, exist_ok=True)
full = make_run(cfg, [CutAt()], comm=world).run()
if world.getRank() == 0:
    write_run(full, out, cfg)
    np.savez(os.path.join(out, "full.npz"), **{"r." + k: v for k, v in full.records.items()},
             **{"e." + k: v for k, v in full.events.items()})
world.tompi4py().Barrier()
run = restore(out, comm=world)
again = run.run()
if world.getRank() == 0:
    np.savez(os.path.join(out, "again.npz"), **{"r." + k: v for k, v in again.records.items()},
             **{"e." + k: v for k, v in again.events.items()})
    print(type(run).__name__, again.outcome, sorted(f for f in os.listdir(out) if f.startswith("checkpoint")))
"""


@pytest.mark.parametrize("case,cut", [("relaxed-stress", 23), ("event-strain", 13)])
def test_a_run_on_strips_restarts_from_its_checkpoint(tmp_path, case, cut):
    """Each process checkpoints its strip (nothing of the whole specimen); the restarted
    run continues on strips and gives the uninterrupted run's records and events. Not bit
    for bit as serially: MUMPS on two processes is not bit-reproducible from one run to the
    next (seen here: one of eight uninterrupted runs differed from the others by 3e-17 in F),
    so the check is the serial-vs-MPI one: 1e-10 of each column's scale (the event
    scheme's event loads within its root tolerance), the same events."""
    sets = CASES[case] + (["load.increments=40", "specimen.nx=12", "specimen.ny=14"] if case == "relaxed-stress"
                          else [])
    script = tmp_path / "cp.py"
    script.write_text(CHECKPOINT_SCRIPT)
    p = subprocess.run(["mpiexec", "-n", "2", sys.executable, str(script), str(tmp_path / "run"), str(cut), *sets],
                       capture_output=True, text=True, env=ENV, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    kind, outcome, files = p.stdout.split(" ", 2)
    assert kind == "StripRun" and outcome == "completed"
    # rank 0's manifest and one piece per process, of one generation
    assert eval(files) == ["checkpoint.npz", f"checkpoint_p0_{cut_state(tmp_path / 'run'):09d}.npz",
                           f"checkpoint_p1_{cut_state(tmp_path / 'run'):09d}.npz"]
    full, again = np.load(tmp_path / "run" / "full.npz"), np.load(tmp_path / "run" / "again.npz")
    assert len(full["r.state"]) == len(again["r.state"]) > cut and full["r.detachments"][-1] > 0
    assert_same_records({k[2:]: full[k] for k in full.files if k.startswith("r.")},
                        {k[2:]: again[k] for k in full.files if k.startswith("r.")}, TOLERANCE.get(case, 1e-10))
    for k in full.files:
        if k.startswith("e.") and full[k].dtype.kind != "f":
            assert np.array_equal(full[k], again[k]), k        # the same events; their loads as the records'
        elif k.startswith("e."):
            assert np.abs(full[k] - again[k]).max() <= TOLERANCE.get(case, 1e-10) * (np.abs(full[k]).max() or 1.0), k


def cut_state(run_dir):
    """The number of recorded states the checkpoint of ``run_dir`` was taken at."""
    return int(np.load(run_dir / "checkpoint.npz")["generation"])


def test_a_killed_run_on_strips_restarts_from_the_command_line(tmp_path):
    """``mpiexec -n 2 ncdtruss run --checkpoint-every 10``, killed (SIGKILL of rank 0, right
    after the checkpoint of increment 30), leaves records up to that checkpoint with every
    process's events; ``mpiexec -n 2 ncdtruss run --restart`` finishes it with the
    uninterrupted run's records and events, and removes the checkpoint's pieces. The
    checkpoint names its number of processes: a restart on another number is refused."""
    from test_checkpoint import KILL_CHILD

    sets = ["--set", "scheme.name=relaxed", "--set", "load.increments=40", "--set", "specimen.nx=12",
            "--set", "specimen.ny=14"]
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    run = [sys.executable, "-m", "ncdtruss", "run", "-q"]
    mpi = ["mpiexec", "-n", "2"]
    assert subprocess.run(mpi + run + sets + ["-o", str(ref)], env=ENV, capture_output=True).returncode == 0
    p = subprocess.run(mpi + [sys.executable, "-c", KILL_CHILD, "30", "run", "-q", *sets, "-o", str(cut),
                              "--checkpoint-every", "10"], env=ENV, capture_output=True, text=True, timeout=600)
    assert p.returncode != 0
    assert sorted(f.name for f in cut.glob("checkpoint*")) == ["checkpoint.npz", f"checkpoint_p0_{cut_state(cut):09d}.npz",
                                                              f"checkpoint_p1_{cut_state(cut):09d}.npz"]
    part, full = read_records(str(cut)), read_records(str(ref))
    n = len(part["state"])
    assert 0 < n < len(full["state"]) and n == cut_state(cut)
    ev_part, ev_full = read_table(str(cut / "events.csv")), read_table(str(ref / "events.csv"))
    m = len(ev_part["state"])
    assert m > 0 and np.array_equal(np.asarray(ev_part["i"]), np.asarray(ev_full["i"])[:m])   # both ranks' events
    assert int(np.asarray(ev_full["state"])[m]) >= n                         # ... all of them up to the cut
    bad = subprocess.run(run + ["--restart", str(cut)], env=ENV, capture_output=True, text=True)
    assert bad.returncode != 0 and "mpiexec -n 2" in bad.stderr, bad.stderr[-500:]
    p = subprocess.run(mpi + run + ["--restart", str(cut)], env=ENV, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert_same_records(read_records(str(ref)), read_records(str(cut)))
    assert_same_events(ref, cut)
    assert not list(cut.glob("checkpoint*"))      # the run is over


def test_a_positions_file_runs_on_strips(tmp_path):
    """A specimen read from a positions file goes on strips too: rank 0 reads it and sends
    each process its rows (a shuffled file: the particles are put in row order as
    serially); the records and events are the serial run's from the same file."""
    from ncdtruss.config import load
    from ncdtruss.driver import make_specimen

    xy = make_specimen(load(None, ["specimen.nx=10", "specimen.ny=12", "specimen.disorder=0.5",
                                       "specimen.seed=4"]).validate()).positions
    xy = xy[np.random.default_rng(3).permutation(len(xy))]
    np.savetxt(tmp_path / "shuffled.csv", xy, delimiter=",", header="x,y", comments="", fmt="%.17g")
    sets = [f"specimen.positions={tmp_path / 'shuffled.csv'}", "scheme.name=relaxed", "load.increments=30"]
    _run(tmp_path / "serial", sets)
    _run(tmp_path / "mpi", sets, ranks=2)
    assert read_summary(str(tmp_path / "mpi"))["distribution"] == "strips"
    assert read_summary(str(tmp_path / "serial"))["detachments"] > 0
    assert_same_records(read_records(str(tmp_path / "serial")), read_records(str(tmp_path / "mpi")))
    assert_same_events(tmp_path / "serial", tmp_path / "mpi")
    with open(tmp_path / "serial" / "positions.csv") as fa, open(tmp_path / "mpi" / "positions.csv") as fb:
        assert fa.read() == fb.read()
    # an error in the file is every process's, named once
    (tmp_path / "bad.csv").write_text("x,y\n0.5,0.5\n0.5,nan\n")
    cmd = ["mpiexec", "-n", "2", sys.executable, "-m", "ncdtruss", "run", "-q", "-o", str(tmp_path / "bad"),
           "--set", f"specimen.positions={tmp_path / 'bad.csv'}"]
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=120)
    assert p.returncode != 0 and "line 3" in p.stderr and "not a finite number" in p.stderr, p.stderr[-1000:]


def test_every_collective_decision_at_once_on_strips(tmp_path):
    """The event scheme on strips with a series of every topology change, a checkpoint
    every 5 increments and the records flushed at every increment: every one of these is
    decided over both processes (a deadlock otherwise). Records and events are the serial
    run's, the series has the serial run's states, its last state the serial one, and a
    finished run keeps no checkpoint."""
    pytest.importorskip("pyvista")
    from ncdtruss.io.series import Series

    # (serially on the SNES path: a run that checkpoints takes it anyway)
    sets = ["scheme.name=event", "solver.engine=snes", "specimen.ny=12", "output.flush_seconds=0.01"]
    args = ["--write", "vtu,xdmf", "--topology-changes", "--checkpoint-every", "5"]
    _run(tmp_path / "serial", sets, args=args)
    _run(tmp_path / "mpi", sets, ranks=2, args=args)
    assert_same_records(read_records(str(tmp_path / "serial")), read_records(str(tmp_path / "mpi")),
                        TOLERANCE["event-stress"])
    assert_same_events(tmp_path / "serial", tmp_path / "mpi")
    assert not list((tmp_path / "mpi").glob("checkpoint*"))
    a, b = Series(str(tmp_path / "serial" / "network.pvd")), Series(str(tmp_path / "mpi" / "network.xdmf"))
    assert a.states == b.states and len(a.states) > 100
    x, y = a.read(a.states[-1]), b.read(b.states[-1])
    assert np.allclose(np.asarray(x.points), np.asarray(y.points), rtol=1e-8, atol=1e-10)
    for name in ("bond_i", "bond_j", "bond_shift", "born"):
        assert np.array_equal(np.asarray(x.cell_data[name]), np.asarray(y.cell_data[name])), name


def test_a_failed_krylov_solve_on_strips_falls_back_to_mumps_with_the_serial_answer(tmp_path):
    """GAMG that cannot converge (one Krylov iteration) on 2 ranks: every topology falls
    back to MUMPS, its nest made an AIJ on split arrays (assembly.BorderedMatrix.to_aij,
    _SplitRows), and the run is the serial LU run's."""
    sets = ["specimen.nx=12", "specimen.ny=12", "load.increments=10", "scheme.name=relaxed"]
    _run(tmp_path / "serial", sets + ["solver.linear=lu"])
    _run(tmp_path / "mpi", sets + ["solver.linear=gamg"], ranks=2, args=("-ncd_ksp_max_it", "1"))
    assert read_summary(str(tmp_path / "mpi"))["linear_fallbacks"] > 0
    assert_same_records(read_records(str(tmp_path / "serial")), read_records(str(tmp_path / "mpi")))
    assert_same_events(tmp_path / "serial", tmp_path / "mpi")
