"""One grid specimen over MPI processes with nothing replicated: a run on strips.

Each process holds its strip of :mod:`ncdtruss.strips` (owned rows and ghost rows), the
bonds with an owned end, its part of the Verlet list and of every sum; nothing of the
size of the specimen is held twice. The run is :class:`~ncdtruss.driver.Run` with local
arrays: the schemes, the failure ladder and the records are the serial code, and the
places where a run decides something ask the :class:`StripView` for the global answer
(a maximum, a sum, "did any process change its bonds"), so every process takes the same
branch. A bond across two strips is held, tested and updated by both processes on the
same numbers (the ghosts' positions are the owner's, copied), so both make the same
decision without exchanging it; counts, energies and the event log take each bond once,
from the owner of its first particle.

What is still replicated, and small: the load, L, the counters and the records (a few
numbers per state). The event log is gathered to rank 0 when results are written.
"""
from __future__ import annotations

import math

import numpy as np

from .bonds import Bonds, VerletList, check_radius, initial_bonds_and_near, pairs_within
from .control import StrainControl, StressControl
from .driver import Run, specimen_seed
from .element import energy
from .records import build_result, horizontal, initial_bond_stats
from .outcomes import SOLVER_FAILURE
from .state import RunEnded, RunState
from .strip_dofs import build_local_dofmap
from .strip_network import (FileIds, check_network_reach, read_network_strip, serial_places_any,
                            write_positions_by_file_id)
from .strip_problem import StripProblem
from .strip_specimen import generate_local
from .strips import Halo, Layout, halo_rows
from .topology import PATTERN_MARGIN, LiveTopology


# the largest radius any search of a run uses, over R: the Verlet list's R + 0.2 R skin and
# the pattern's 1.02 R margin (the halo holds it with slack: strips.halo_rows)
REACH = 1.0 + PATTERN_MARGIN + 0.2


class StripView:
    """This process's strip: the local particles (owned and ghosts), which are owned, the
    boundary rows among them, and the reductions over the processes.

    Plays the specimen for the serial code: ``n`` (local), ``positions``, ``top`` and
    ``bottom`` (the owned particles of the top and bottom rows, in x order), ``period0``.

    A grid's strip (``cell`` given) or a network's (``network``: its
    :class:`~ncdtruss.strip_network.NetworkStrip`; ``cell`` None, the rows from the file,
    ``ids`` its file ids and ``network`` kept for the run's set-up, which takes its bonds).
    """

    def __init__(self, layout: Layout, mpi, positions, cell, ax, ay, period0, network=None):
        self.layout, self.mpi = layout, mpi
        self.halo = Halo(layout, mpi)
        self.n = layout.n
        self.n_global = layout.n_global
        self.positions = positions
        self.cell = cell
        self.nx, self.ny, self.ax, self.ay = layout.nx, layout.ny, ax, ay
        self.period0 = float(period0)
        self.bonds = None
        self.owned_mask = layout.owned_mask()
        self.network = network
        if network is None:
            self.is_bottom = cell[:, 1] == 0
            self.is_top = cell[:, 1] == layout.ny - 1
            self.ntop = self.nbottom = layout.nx
            self.bottom_order = self.top_order = None
        else:
            self.is_bottom, self.is_top = network.is_bottom, network.is_top
            self.ntop, self.nbottom = network.ntop, network.nbottom
            self.bottom_order, self.top_order = network.bottom_order, network.top_order
        self.ids = FileIds(layout, None if network is None else network.file_ids)
        self.top_all = np.flatnonzero(self.is_top)               # (prescribed under strain control)
        self.top = np.flatnonzero(self.is_top & self.owned_mask)
        self.bottom = np.flatnonzero(self.is_bottom & self.owned_mask)
        self.rank, self.size = mpi.Get_rank(), mpi.Get_size()
        self.last = self.rank == self.size - 1

    # -- reductions ------------------------------------------------------------------------
    def allsum(self, v):
        from mpi4py import MPI
        return self.mpi.allreduce(v, op=MPI.SUM)

    def allmax(self, v):
        """The largest value over the processes; NaN if any process has NaN (mpi4py's MAX
        of Python numbers would drop it, depending on the order)."""
        from mpi4py import MPI
        # one reduction of (is NaN, value): tuples compare the flag first
        nan, top = self.mpi.allreduce((bool(v != v), -math.inf if v != v else v), op=MPI.MAX)
        return math.nan if nan else top

    def allmin(self, v):
        from mpi4py import MPI
        return self.mpi.allreduce(v, op=MPI.MIN)

    def allall(self, flag) -> bool:
        from mpi4py import MPI
        return bool(self.mpi.allreduce(bool(flag), op=MPI.LAND))

    def anyall(self, flag) -> bool:
        from mpi4py import MPI
        return bool(self.mpi.allreduce(bool(flag), op=MPI.LOR))

    def sum_to_last(self, v: float) -> float:
        from mpi4py import MPI
        out = self.mpi.reduce(v, op=MPI.SUM, root=self.size - 1)
        return out if self.last else 0.0

    def gather_to_last(self, a):
        out = self.mpi.gather(np.asarray(a), root=self.size - 1)
        return [np.asarray(p, np.int64) for p in out] if self.last else None

    def gatherv_to_last(self, values, counts=None):
        """Concatenated values of every process on the last one; ``counts``: how many
        each process sends, known there (the pattern's; None elsewhere)."""
        from mpi4py import MPI
        values = np.ascontiguousarray(values, float)
        if self.last:
            out = np.empty(int(sum(counts)))
            self.mpi.Gatherv(values, [out, counts, MPI.DOUBLE], root=self.size - 1)
            return out
        self.mpi.Gatherv(values, None, root=self.size - 1)
        return None

    def global_ids(self, local):
        return np.asarray(local, np.int64) + self.layout.g0

    def owned_bonds(self, bonds) -> np.ndarray:
        """Which of the local ``bonds`` this process owns (its first particle is owned)."""
        return self.owned_mask[bonds.i]

    def with_owned_end(self, i, j) -> np.ndarray:
        return self.owned_mask[i] | self.owned_mask[j]


class StripVerlet(VerletList):
    """The Verlet list of a strip: the pairs with an owned end (pairs of two ghosts are
    another process's)."""

    def __init__(self, view, radius, skin=0.2):
        super().__init__(radius, skin)
        self.view = view

    def _build(self, x, period):
        super()._build(x, period)
        keep = self.view.with_owned_end(self.i, self.j)
        self.i, self.j, self.s = self.i[keep], self.j[keep], self.s[keep]


def local_pairs(view, x, period, radius):
    """pairs_within on the strip, the pairs with an owned end."""
    i, j, s, d = pairs_within(x, period, radius)
    keep = view.with_owned_end(i, j)
    return i[keep], j[keep], s[keep], d[keep]


class StripTopology(LiveTopology):
    """The live topology of a strip run: :class:`StripProblem` with the strip's DOF map."""

    def __init__(self, view, control, c0, solver_cfg, comm, radius):
        super().__init__(view, control, c0, solver_cfg, comm, radius)
        self.view = view

    def _dofmap(self, st):
        v = self.view
        return build_local_dofmap(v.layout, v.halo, v.mpi, st.x, st.period, st.bonds, v.is_bottom, v.is_top,
                                  c0=self.c0, control=self.control, bottom_order=v.bottom_order)

    def _pairs_within(self, x, period, radius):
        return local_pairs(self.view, x, period, radius)

    def _build(self, bonds, x, period, dm=None, pattern_keys=None, spare=None, prefix=None):
        from .newton import PREFIX, NewtonSolver

        if dm is None:
            st = RunState(x=x, period=period, bonds=bonds)
            dm = self._dofmap(st)
        if spare is not None:
            self.problem = StripProblem(self.view, bonds, x, period, self.control, self.c0, dm,
                                        pattern_of=spare[0])
            self.solver = spare[1]
            self.solver.adopt(self.problem)
            return
        self.problem = StripProblem(self.view, bonds, x, period, self.control, self.c0, dm,
                                    pattern_keys=pattern_keys)
        self.solver = NewtonSolver(self.problem, prefix or PREFIX, linear=self.linear,
                                   direct_max_dofs=self.direct_max_dofs, comm=self.comm)


class StripStrainControl(StrainControl):
    """Strain control on a strip: the top row's ghosts are prescribed too; the reaction
    sums the owned top row over the processes."""

    def __init__(self, view, scale, runaway_strain):
        StressControl.__init__(self, view, scale, runaway_strain)
        self.view = view
        self.top = view.top_all
        self.top_flat = 2 * view.top_all + 1
        self.top_y0 = view.positions[view.top_all, 1].copy()
        yb = view.allsum(float(view.positions[view.bottom, 1].sum())) / view.nbottom
        self.y_bottom = yb
        self.h0 = view.allsum(float(view.positions[view.top, 1].sum())) / view.ntop - yb

    def force_and_sigma(self, st, problem):
        forces, _ = problem.particle_forces(st.x, st.period)
        force = self.view.allsum(float(forces[self.view.top, 1].sum()))
        return force, force / st.period

    def predict(self, problem, q, old_load, load):
        if load == old_load:
            return
        ys = np.flatnonzero(problem.need_flat % 2 == 1)
        q[ys] = self.y_bottom + (q[ys] - self.y_bottom) * math.exp(load - old_load)


def strip_specimen(cfg, mpi, radius) -> StripView:
    """This process's strip of the specimen of ``cfg``: generated, read from
    ``specimen.positions`` (:func:`read_strip`), or the network of ``specimen.network``
    (:func:`~ncdtruss.strip_network.read_network_strip`)."""
    s = cfg.specimen
    if s.network:
        net = read_network_strip(cfg, mpi, radius * REACH)
        return StripView(net.layout, mpi, net.positions, None, s.ax, s.ay, net.period, network=net)
    if s.positions:
        return read_strip(cfg, mpi, radius)
    halo = halo_rows(radius * REACH, s.ay, s.disorder)
    layout = Layout(s.nx, s.ny, mpi.Get_size(), mpi.Get_rank(), halo)
    dmin = s.min_distance * min(s.ax, s.ay)
    seed = specimen_seed(s.seed, s.index)
    pos, cell = generate_local(layout, s.disorder, seed, s.ax, s.ay, dmin, comm=mpi)
    return StripView(layout, mpi, pos, cell, s.ax, s.ay, s.nx * s.ax)


def read_strip(cfg, mpi, radius) -> StripView:
    """This process's strip of the specimen in the positions file ``specimen.positions``:
    rank 0 reads and checks the file (:func:`~ncdtruss.specimen.read_positions`, every
    error named there is raised on every process) and sends each process its rows, owned
    and ghosts, then drops the whole. The particles of a file may lie anywhere in their
    cells: the ghost rows are those of disorder 1."""
    from .errors import InputError
    from .specimen import read_positions

    s = cfg.specimen
    rank, size = mpi.Get_rank(), mpi.Get_size()
    whole, said = None, None
    if rank == 0:
        try:
            whole = read_positions(s.positions, None, None, s.ax, s.ay, s.min_distance * min(s.ax, s.ay))
            said = (whole.nx, whole.ny)
        except (InputError, OSError, ValueError) as e:     # (every process raises it)
            said = str(e) if isinstance(e, InputError) else f"positions file {s.positions!r}: {e}"
    said = mpi.bcast(said, root=0)
    if isinstance(said, str):
        raise InputError(said)
    nx, ny = said
    halo = halo_rows(radius * REACH, s.ay, 1.0)
    layout = Layout(nx, ny, size, rank, halo)
    if rank == 0:
        for r in range(1, size):
            lay = Layout(nx, ny, size, r, halo)
            mpi.Send(np.ascontiguousarray(whole.positions[lay.g0:lay.g1]), dest=r, tag=93)
            mpi.Send(np.ascontiguousarray(whole.cell[lay.g0:lay.g1], np.int64), dest=r, tag=94)
        pos, cell = whole.positions[layout.g0:layout.g1].copy(), whole.cell[layout.g0:layout.g1].astype(np.int64)
        del whole
    else:
        pos, cell = np.empty((layout.n, 2)), np.empty((layout.n, 2), np.int64)
        mpi.Recv(pos, source=0, tag=93)
        mpi.Recv(cell, source=0, tag=94)
    return StripView(layout, mpi, pos, cell, s.ax, s.ay, nx * s.ax)


class StripRun(Run):
    """:class:`~ncdtruss.driver.Run` of one grid specimen on strips (see the module
    docstring); ``comm``: the PETSc communicator of the processes."""

    def __init__(self, cfg, observers=(), comm=None, state=None, strip=None):
        """``state`` and ``strip``: this process's state and :meth:`strip_arrays` of a
        checkpoint to continue from (:func:`ncdtruss.io.checkpoint.restore`)."""
        from .budget import Budget

        self.cfg, self.comm, self.observers = cfg, comm, list(observers)
        self.outdir = None          # (where write_positions writes; the command line sets it)
        s = cfg.specimen
        scale = self._model(cfg, s.ax, s.ay)
        self.specimen = sp = self.view = strip_specimen(cfg, comm.tompi4py(), self.radius)
        # a network's: each local bond's key in the serial order of the bonds of its update: the
        # file's bond index for the initial bonds (update 0), the pair key in file ids for the
        # attached ones (the two never meet in one sort: _order, the update, comes first)
        self._skey = None
        if sp.network is not None:  # its own bonds; the first pattern from the topology's search
            check_radius(self.radius, sp.period0)
            self.initial_bonds, self._skey, near = sp.network.bonds, sp.network.bond_index, None
            sp.network = None
        else:
            self.initial_bonds, near = initial_bonds_and_near(sp.positions, sp.period0, self.radius,
                                                              1.0 + PATTERN_MARGIN, search=self.search)
        self.verlet = StripVerlet(sp, self.radius)
        self.h0 = self.height(sp.positions)
        ctl = StripStrainControl if cfg.load.control == "strain" else StressControl
        self.control = ctl(sp, scale, cfg.solver.runaway_strain)
        self.topology = StripTopology(sp, cfg.load.control, self.c0, cfg.solver, comm, self.radius)
        if near is not None:
            self.topology.first_pattern = (self.initial_bonds, near)
        b = self.initial_bonds
        self.initial_stats = initial_bond_stats(sp, b, owned=sp.owned_bonds(b))
        self.max_move = 0.05 * sp.allmin(float(b.d0.min()) if len(b) else math.inf)
        if not math.isfinite(self.max_move):
            self.max_move = 0.05 * min(sp.ax, sp.ay)
        self.state = RunState.initial(sp, self.initial_bonds)
        self.budget = Budget(cfg.scheme, agree=sp.allmax)
        self._order = np.zeros(len(self.initial_bonds), np.int64)   # (bonds_updated)
        self._bond_count = self.count_bonds(self.initial_bonds)
        self._updates = 1
        if state is not None:
            self._continue(state, strip)

    def strip_arrays(self) -> dict:
        """What a checkpoint of this process holds besides its :class:`RunState`: the
        update that attached each local bond, the number of updates, the specimen's bond
        count, and where the strip lies (checked at the restart)."""
        lay = self.view.layout
        out = {"order": self._order, "updates": self._updates, "bond_count": self._bond_count,
               "local": np.array([lay.g0, lay.g1, lay.size])}
        if self._skey is not None:
            out["skey"] = self._skey
        return out

    def _continue(self, state, strip):
        lay = self.view.layout
        if list(np.asarray(strip["local"])) != [lay.g0, lay.g1, lay.size] or len(strip["order"]) != len(state.bonds):
            from .errors import InputError
            raise InputError(f"the checkpoint's piece of process {lay.rank} holds particles "
                             f"{list(np.asarray(strip['local']))[:2]}, not this strip's [{lay.g0}, {lay.g1}): "
                             "not a checkpoint of this configuration")
        self.state = state
        state.events = [_with_keys(self.view, e) for e in state.events]
        self._order = np.asarray(strip["order"], np.int64).copy()
        if self._skey is not None:
            self._skey = np.asarray(strip["skey"], np.int64).copy()
        self._updates, self._bond_count = int(strip["updates"]), int(strip["bond_count"])
        self.topology.restore(state, self.control)

    # -- what the serial code asks of a run ----------------------------------------------
    def height(self, x) -> float:
        v = self.view
        top = v.allsum(float(np.asarray(x)[v.top, 1].sum()))
        bottom = v.allsum(float(np.asarray(x)[v.bottom, 1].sum()))
        return top / v.ntop - bottom / v.nbottom

    def allmax(self, value):
        return self.view.allmax(value)

    def anyall(self, flag) -> bool:
        return self.view.anyall(flag)

    def search(self, x, period, radius):
        return local_pairs(self.view, x, period, radius)

    def check_reach(self, x):
        """The outermost ghost rows must stay farther than the largest search radius
        (1.22 R) from every owned particle: else a pair could join an owned particle to one
        no process sees as its ghost. Collective; ends the run on every process."""
        v, lay = self.view, self.view.layout
        y = np.asarray(x)[:, 1]
        own = y[v.owned_mask]
        reach, ok = REACH * self.radius, True
        if lay.nx is None:                              # a network's ghost band
            ok = check_network_reach(v, x, reach, v.ay)
        elif len(own) and lay.local_rows[1] < lay.ny:   # rows beyond the ghosts above
            ok &= float(y[lay.n - lay.nx:].min()) - float(own.max()) > reach
        if lay.nx is not None and len(own) and lay.local_rows[0] > 0:         # and below
            ok &= float(own.min()) - float(y[:lay.nx].max()) > reach
        if not v.allall(ok):
            ghosts = f"{lay.halo} ghost rows" if lay.nx is not None else f"ghost band ({lay.halo:.4g} high)"
            raise RunEnded(SOLVER_FAILURE, f"at load {self.state.load:.6g} particles came within {REACH} R of "
                                           f"the last of the {ghosts} a process holds (the "
                                           "specimen is compacted far beyond the strips' reach); run it "
                                           "on fewer processes, or serially")

    @property
    def bond_count(self) -> int:
        return self._bond_count

    @property
    def particle_count(self) -> int:
        return self.view.n_global

    def first_particle(self, particles) -> int:
        """The first of ``particles`` (top-row particles, local) over the processes, as the
        serial run names it: by global id on a grid; on a network by the place in the top
        row (the serial row is sorted by x), as its file id."""
        v, n = self.view, self.view.n_global
        p = np.asarray(particles, np.int64)
        key = v.ids.of(p) if v.top_order is None else v.top_order[p] * n + v.ids.of(p)
        first = v.allmin(int(key.min()) if len(p) else n * (n + 1))
        return int(first % n) if first < n * (n + 1) else -1

    def first_nonfinite(self, st):
        """:func:`~ncdtruss.stages.nonfinite_where`'s answer over every process
        (collective): the first owned particle with a non-finite position by global id,
        else the first owned bond of a bad length by global pair."""
        from .stages import first_nonfinite_of

        v = self.view
        bad, bond = first_nonfinite_of(st, v.owned_mask, v.owned_bonds(st.bonds))
        g = v.allmin(int(v.ids.of([bad])[0]) if bad is not None else v.n_global)
        if g < v.n_global:
            return g, None
        if bond is not None:        # (in the user's ids: a network's bond as the file's)
            i, j, s = v.ids.oriented(*(np.array([k], np.int64) for k in bond[:3]))
            bond = (int(v.ids.of(i)[0]), int(v.ids.of(j)[0]), int(s[0])) + bond[3:]
        key = (bond[0], bond[1], bond[2]) if bond is not None else (v.n_global, v.n_global, 2)
        first = v.allmin(key)
        if first[0] >= v.n_global:
            return None, None
        # the owner of the first one sends it to all
        mine = bond if bond is not None and key == first else None
        found = [x for x in v.mpi.allgather(mine) if x is not None]
        return None, found[0]

    def count_bonds(self, bonds) -> int:
        return int(self.view.allsum(int(self.view.owned_bonds(bonds).sum())))

    def detached_energy(self, up) -> float:
        own = self.view.owned_bonds(up.detached)
        e = energy(up.detached_length[own], up.detached.d0[own], self.c0)
        return float(self.view.allsum(float(e.sum())))

    def bonds_updated(self, up):
        """Keep, for every local bond, the update that attached it (0: an initial bond):
        the serial bond order is (that update, pair key), so the log of each update can be
        put back in the serial order when the processes' logs are merged. And check, on
        every process at once, that the strips still hold every pair within reach."""
        self.check_reach(self.state.x)
        self._det_order = self._order[~up.kept]
        if self._skey is not None:
            att = up.attached
            self._det_skey = self._skey[~up.kept]
            self._skey = np.concatenate([self._skey[up.kept], self.view.ids.keys(att.i, att.j, att.shift)])
        self._order = np.concatenate([self._order[up.kept], np.full(len(up.attached), self._updates, np.int64)])
        self._updates += 1

    def loggable(self, kind, bonds, values):
        """The bonds of an update this process logs (its own, in the user's ids: global on a
        grid, the file's on a network), their ``values`` and the columns that order the
        merged log: the update, each bond's place in the serial bond order (the update that
        attached it, then its key there: the pair key in the user's ids, or a network's
        initial bond's index in the file), and whether it is horizontal (the summary's)."""
        v = self.view
        own = v.owned_bonds(bonds)
        b = bonds.take(own)
        order = self._det_order[own] if kind == 0 else np.full(len(b), self._updates - 1, np.int64)
        skey = self._det_skey[own] if kind == 0 and self._skey is not None else v.ids.keys(b.i, b.j, b.shift)
        hz = horizontal(v, b.i, b.j, b.shift).astype(np.int64)
        return v.ids.bonds(b), values[own], (np.full(len(b), self._updates - 1, np.int64), order, skey, hz)

    def bond_updates(self):
        """(the update that attached each local bond (0: an initial bond), a network's bond
        keys in that update (:meth:`loggable`; None on a grid, whose key is the pair)),
        copies: with them a bond's place in the serial bond order is known when a state
        taken now is written later (:meth:`piece_frame`), whatever the bonds do meanwhile."""
        return self._order.copy(), (None if self._skey is None else self._skey.copy())

    def piece_frame(self, x, period, bonds, updates, fields, attached_keys, row):
        """This process's piece of a written state (collective): :func:`piece_frame`."""
        return piece_frame(self, x, period, bonds, updates, fields, attached_keys, row)

    def _moduli(self, st):
        st.moduli = strip_moduli(self, self.topology.get(st) if self.control.name == "stress" else None)

    def run(self, first=None, started=False):
        """:meth:`Run.run`, then the result with every process's events (collective: every
        process calls it; the partial results written on the way hold rank 0's)."""
        self.write_positions()
        res = super().run(first, started)
        self._at_end = True
        try:
            return self.result(res.summary["wall_time_s"])
        finally:
            self._at_end = False

    def write_positions(self):
        """positions.csv of the initial specimen, written by the processes in turn (each its
        owned rows; no process holds the whole specimen)."""
        import os

        outdir = self.outdir
        if outdir is None:
            return
        v = self.view
        path = os.path.join(outdir, "positions.csv")
        if v.ids.fid is not None:          # a network's, in the file's order
            if v.rank == 0:
                os.makedirs(outdir, exist_ok=True)
            return write_positions_by_file_id(v.mpi, v.ids, v.positions, v.owned_mask, path)
        tmp = path + ".strips.tmp"
        if v.rank > 0:
            v.mpi.recv(source=v.rank - 1, tag=91)
        else:
            os.makedirs(outdir, exist_ok=True)
        with open(tmp, "w" if v.rank == 0 else "a") as fh:
            np.savetxt(fh, v.positions[v.owned_mask], delimiter=",", header="x,y" if v.rank == 0 else "",
                       comments="", fmt="%.17g")
        if v.rank < v.size - 1:
            v.mpi.send(True, dest=v.rank + 1, tag=91)
        else:
            os.replace(tmp, path)
        v.mpi.Barrier()

    def direction_stats(self, events, records) -> dict:
        """:func:`~ncdtruss.records.direction_stats` over the processes (collective at the
        end of a run only; None on the way)."""
        from .records import EVENT_KINDS

        if not getattr(self, "_at_end", False):
            return {"horizontal_bond_fraction": None, **{f"{k}ed_horizontal_fraction": None for k in EVENT_KINDS},
                    "first_detachment_sigma22": None}
        v, ib = self.view, self.initial_stats
        nb, nh = v.allsum(ib["owned"]), v.allsum(ib["owned_horizontal"])
        out = {"horizontal_bond_fraction": nh / nb if nb else None}
        # the events' fractions from the initial geometry: each process its own events
        for kind, log in ((0, "detached"), (1, "attached")):
            m, h = 0, 0
            for e in self._own_events:
                if not len(e[2]) or e[2][0] != kind:
                    continue
                m += len(e[2])
                h += int(e[12].sum())        # (loggable's horizontal flags)
            m, h = v.allsum(m), v.allsum(h)
            out[f"{log}_horizontal_fraction"] = h / m if m else None
        det = records["detachments"] if len(records["state"]) else np.zeros(0)
        first = np.flatnonzero(det > 0)
        out["first_detachment_sigma22"] = float(records["sigma22"][first[0] - 1]) if len(first) else None
        return out

    def partial_result(self):
        """The result so far with every process's events on rank 0 (collective)."""
        return self.result(gather=True)

    def result(self, wall: float = 0.0, gather=False):
        """The run's result; at the end of the run (collective) with every process's events
        on rank 0, in each update's (kind, pair) order, and the specimen's sums; with
        ``gather`` (collective) the events too. Its final state is this process's owned
        part in the user's ids (:func:`owned_final_state`)."""
        st = self.state
        at_end = getattr(self, "_at_end", False)
        saved = self._own_events = st.events
        if at_end or gather:
            parts = self.view.mpi.gather(st.events, root=0)
            if self.view.rank == 0:
                st.events = _merge_events(parts)
        try:
            res = build_result(self, st, wall)
        finally:
            st.events = saved
        owned_final_state(self.view, st, res)
        s = res.summary
        s["particles"] = self.view.n_global
        s["distribution"] = "strips"
        s["final_bonds"] = int(st.records[-1]["bonds"]) if st.records else None
        if at_end:
            v, ib = self.view, self.initial_stats
            lo = v.allmin(ib["d0_min"] if ib["count"] else math.inf)
            hi = v.allmax(ib["d0_max"] if ib["count"] else -math.inf)
            s["min_rest_length"] = lo if math.isfinite(lo) else None
            s["stiffness_contrast"] = hi / lo if math.isfinite(lo) else None
            s["final_bonds"] = self.count_bonds(st.bonds)
        return res


def owned_final_state(view, st, res):
    """A strip's final state in ``res`` as the user's: ``res.bonds`` the bonds this process
    owns (first particle owned) in the user's ids (a grid's global ids, a network's file
    ids), ``res.positions`` its owned particles' positions and ``res.particle_ids`` their
    ids (the processes' parts together are the serial result's, particle for particle and
    bond for bond)."""
    own = np.flatnonzero(view.owned_mask)
    res.bonds = view.ids.bonds(st.bonds.take(view.owned_bonds(st.bonds)))
    res.positions, res.particle_ids = st.x[own].copy(), view.ids.of(own)


def serial_places(mpi, updates, keys, mask, count):
    """The place of each local bond of ``mask`` in the serial order of all the processes'
    bonds of their masks (-1 off the mask), and how many those are (collective).

    The serial order is by the update that attached a bond (``updates``, < ``count``),
    then by pair key; the keys order a bond by its first particle first, and the processes
    own increasing ranges of particles, so within one update every bond of process r
    comes before every bond of process r + 1: a bond's place is the bonds of the earlier
    updates, plus the earlier processes' bonds of its update, plus its place among its
    own process's bonds of that update."""
    from mpi4py import MPI

    sel = np.flatnonzero(mask)
    sel = sel[np.lexsort((keys[sel], updates[sel]))]
    u = np.asarray(updates[sel], np.int64)
    here = np.bincount(u, minlength=count).astype(np.int64)
    total, before = np.empty_like(here), np.zeros_like(here)
    mpi.Allreduce(here, total, op=MPI.SUM)
    mpi.Exscan(here, before, op=MPI.SUM)
    if mpi.Get_rank() == 0:
        before[:] = 0                  # (Exscan leaves rank 0's buffer undefined)
    start = np.cumsum(total) - total + before - (np.cumsum(here) - here)
    out = np.full(len(updates), -1, np.int64)
    out[sel] = start[u] + np.arange(len(sel))
    return out, int(total.sum())


def _with_keys(view, e):
    """An event block of a checkpoint written before the log kept its serial keys and
    horizontal flags (11 columns, a grid's: global ids) with them; others as they are."""
    if len(e) != 11:
        return e
    from .bonds import pair_keys

    i, j, s = (np.asarray(c, np.int64) for c in e[3:6])
    hz = horizontal(view, view.layout.local_of(i), view.layout.local_of(j), s).astype(np.int64)
    return tuple(e) + (pair_keys(i, j, s, view.n_global), hz)


def _merge_events(parts):
    """Every process's event log as one, in the serial order: by update, then detachments
    before attachments, each in the serial bond order (the update that attached the bond,
    then its key there: :meth:`StripRun.loggable`)."""
    rows = [e for p in parts for e in p if len(e[0])]
    if not rows:
        return []
    cols = [np.concatenate([e[k] for e in rows]) for k in range(13)]
    kind, update, order, skey = cols[2], cols[9], cols[10], cols[11]
    key = np.lexsort((skey, order, kind, update))
    return [tuple(c[key] for c in cols[:9])]


def strip_moduli(run, topology=None):
    """E22 and ν at t = 0 on a strip (:func:`~ncdtruss.moduli.initial_moduli`'s answer)."""
    v = run.view
    own = topology is None
    if own:
        topo = StripTopology(v, "stress", run.c0, run.cfg.solver, run.comm, None)
        from .newton import PREFIX

        topo._build(run.initial_bonds, v.positions, v.period0, prefix=PREFIX + "moduli_")
        topo.solver.zero_load_only = True     # (MUMPS may factor it as LDL^T)
        topology = (topo.problem, topo.solver)
    problem, newton = topology
    try:
        if problem.ndof == 0 or not problem.top_loaded:
            return math.nan, math.nan
        q = problem.pack(v.positions, v.period0)
        rhs = np.zeros(problem.hi - problem.lo)
        rhs[problem._lty] = v.period0 / problem.ntop
        dq = newton.linear_solve(lambda: problem.jacobian_values(q, 0.0, out=newton.value_buffer()), rhs,
                                 newton_ksp=newton.kind == "gamg")
        ok = v.allall(dq is not None)
        if not ok:
            return math.nan, math.nan
        ty = problem.gl[v.top, 1]
        top_dy = v.allsum(float(dq[ty[ty >= 0]].sum())) / v.ntop
        dL = float(dq[-1]) if problem.dm.ldof >= 0 else 0.0
        h0 = run.h0
        return float(h0 / top_dy), float(-(dL / v.period0) / (top_dy / h0))
    finally:
        if own:
            newton.destroy()


def piece_frame(run, x, period, bonds, updates, fields, attached_keys, row):
    """A process's piece of a written state (collective): the drawing of
    :func:`~ncdtruss.io.series.network_frame` of its owned particles and the bonds whose
    first particle it owns, with the ids of the serial run's drawing (its points and cells
    put back together by those ids are the serial run's state). A network's bonds are drawn
    as the file's (their first particle the one of the smaller file id), so the bonds a
    piece draws are those whose first particle in the file's ids it owns."""
    from .bonds import decode_keys, pair_keys
    from .io.series import network_frame

    v, lay, ids = run.view, run.view.layout, run.view.ids
    updates, skeys = updates               # (StripRun.bond_updates of the state's moment)
    assert len(updates) == len(bonds), (len(updates), len(bonds))
    if ids.fid is None:
        keys, places = bonds.keys(lay.n), serial_places
    else:
        assert len(skeys) == len(bonds), (len(skeys), len(bonds))
        bonds = Bonds(*ids.oriented(bonds.i, bonds.j, bonds.shift), bonds.d0, bonds.born)
        keys, places = skeys, serial_places_any
        if attached_keys is not None and len(attached_keys):
            attached_keys = pair_keys(*ids.oriented(*decode_keys(np.asarray(attached_keys, np.int64), lay.n)), lay.n)
    f = network_frame(x, period, bonds, v.positions, np.flatnonzero(v.is_bottom), np.flatnonzero(v.is_top),
                      run.c0, fields, attached_keys, row, part=(lay.owned.start, lay.owned.stop), halo=v.halo)
    own, seam = v.owned_mask[bonds.i], bonds.shift != 0
    gb, nb = places(v.mpi, updates, keys, own, run._updates)
    gs, ms = places(v.mpi, updates[seam], keys[seam], own[seam], run._updates)
    n_loc, m = lay.n, int(seam.sum())
    pid = f.point_ids.copy()
    real = pid < n_loc
    pid[real] = ids.of(pid[real])
    img = np.flatnonzero(~real)
    t = f.point_ids[img] - n_loc                                 # images: of J (t < m), of I
    pid[img[t < m]] = lay.n_global + gs[t[t < m]]
    pid[img[t >= m]] = lay.n_global + ms + gs[t[t >= m] - m]
    b, cid = len(bonds), f.cell_ids
    f.cell_ids = np.empty_like(cid)
    f.cell_ids[cid < b] = gb[cid[cid < b]]                       # a bond's cell, then a seam bond's second
    f.cell_ids[cid >= b] = nb + gs[cid[cid >= b] - b]
    f.point_ids = pid
    for name, data in (("particle_id", f.point_data), ("bond_i", f.cell_data), ("bond_j", f.cell_data)):
        if name in data:
            data[name] = ids.of(data[name]).astype(np.int32)
    return f


def strip_run_possible(cfg) -> str:
    """Why a run under MPI cannot go on strips (the replicated path is taken then), or ''
    (every specimen goes on strips now: generated, a positions file, a network)."""
    return ""
