"""What a run records: one row per equilibrium state, the event log, and the summary.

Every converged equilibrium is one record (docs/model.md, "What a run records"). The
external work W is the trapezoid rule of F dH over the states, except along an
equilibrium path of a frozen bond set (the event scheme between events), where
dU = F dH exactly (the bottom is fixed in y and the seam carries no net force) and W
gets the change of U without quadrature error.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._petsc import event
from .outcomes import RUNAWAY, RUNNING, SOLVER_FAILURE
from .state import RunEnded

# (name, unit, description) of every record column, in order
COLUMNS = [
    ("state", "-", "index of the equilibrium state"),
    ("branch", "-", "branch of the load history (0 = first)"),
    ("increment", "-", "increment within the branch"),
    ("round", "-", "update round at this load (relaxed scheme; 0 = first solve)"),
    ("load", "c0/ax or -", "load parameter: sigma22 target (stress control) or eps22 target (strain control)"),
    ("sigma22", "c0/ax", "macro true stress F/L"),
    ("sigma22_norm", "V_f E", "sigma22 normalized by V_f E (docs/model.md §16)"),
    ("F", "c0", "total vertical force on the top row"),
    ("L", "ax", "period"),
    ("H", "ay", "mean top y - mean bottom y"),
    ("eps11", "-", "ln(L/L0)"),
    ("eps22", "-", "ln(H/H0)"),
    ("eps11_eng", "-", "L/L0 - 1"),
    ("eps22_eng", "-", "H/H0 - 1"),
    ("bonds", "-", "number of bonds M in this equilibrium"),
    ("rattlers", "-", "particles out of the solve"),
    ("detachments", "-", "cumulative detachments before this state"),
    ("attachments", "-", "cumulative attachments before this state"),
    ("U", "c0 ax", "elastic energy"),
    ("W", "c0 ax", "external work, trapezoid of F dH over the states"),
    ("E_det", "c0 ax", "cumulative energy of bonds at their detachment"),
    ("D", "c0 ax", "dissipation W - U"),
    ("newton_its", "-", "Newton iterations of this solve"),
    ("rung", "-", "how this equilibrium was found: 0 Newton, 1 Newton after load-step halving, "
                  "2 energy-descent continuation (docs/stability.md)"),
]
COLUMN_NAMES = [c[0] for c in COLUMNS]
INT_COLUMNS = ("state", "branch", "increment", "round", "bonds", "rattlers", "detachments", "attachments",
               "newton_its", "rung")
EVENT_COLUMNS = ["state", "load", "kind", "i", "j", "shift", "d", "d0", "avalanche"]
EVENT_KINDS = ("detach", "attach")


def record_state(run, st, branch, increment, rnd, elastic=False) -> dict:
    """Record the equilibrium ``st`` (one row, appended to ``st.records``) and tell the
    run's observers. ``elastic``: the states since the previous record are joined by an
    equilibrium path of a frozen bond set (W by the change of U). Ends the run on a
    non-finite value and, under stress control, on |ε22| past the runaway strain."""
    with event("records"):
        row = _row(run, st, branch, increment, rnd, elastic)
    return append_row(run, st, row)


def append_row(run, st, row) -> dict:
    """Append ``row`` to the records (after the checks of :func:`record_state`)."""
    # (the sum of the floats is finite when each is, but for an overflow: then the names)
    bad = [] if math.isfinite(sum(v for v in row.values() if isinstance(v, float))) else \
        [k for k, v in row.items() if isinstance(v, float) and not math.isfinite(v)]
    if bad and not (bad == ["sigma22_norm"] and run.vfe == 0):
        raise RunEnded(SOLVER_FAILURE, f"non-finite value in the state at load {st.load:.6g}")
    st.records.append(row)
    run.notify_state(row)
    st.detached_since, st.attached_since = [], []
    if run.control.runs_away(row["eps22"]):
        raise RunEnded(RUNAWAY, f"runaway at sigma22 = {row['sigma22']:.6g}: |eps22| = {abs(row['eps22']):.4g} "
                                f"passed solver.runaway_strain = {run.cfg.solver.runaway_strain}")
    return row


def _row(run, st, branch, increment, rnd, elastic):
    problem, _ = run.topology.get(st)
    force, sigma = run.control.force_and_sigma(st, problem)
    u = problem.energy(problem.pack(st.x, st.period))
    return make_row(run, st, branch, increment, rnd, elastic, force, sigma, u, problem.dm.n_rattlers,
                    run.count_bonds(st.bonds))


def make_row(run, st, branch, increment, rnd, elastic, force, sigma, u, rattlers, nbonds) -> dict:
    """The record of state ``st`` given its top-row force F (c0), σ22 (c0/ax), energy U
    (c0 ax), rattler and bond counts; adds this step's external work to ``st.work``."""
    h = run.height(st.x)
    if st.records:
        prev = st.records[-1]
        if elastic:
            st.work += u - prev["U"]
        else:
            st.work += 0.5 * (prev["F"] + force) * (h - prev["H"])
    l0 = run.specimen.period0
    # (sigma22_norm is NaN by definition when the lambda = 0 lattice has no bonds: V_f E = 0)
    return dict(state=len(st.records), branch=branch, increment=increment, round=rnd, load=st.load,
                sigma22=sigma, sigma22_norm=sigma / run.vfe if run.vfe > 0 else math.nan, F=force, L=st.period,
                H=h, eps11=math.log(st.period / l0), eps22=math.log(h / run.h0), eps11_eng=st.period / l0 - 1.0,
                eps22_eng=h / run.h0 - 1.0, bonds=nbonds,
                rattlers=rattlers, detachments=st.detachments, attachments=st.attachments, U=u, W=st.work,
                E_det=st.e_det, D=st.work - u, newton_its=st.newton_its, rung=st.rung)


@dataclass
class Result:
    """What a run returns: records and events as arrays (dicts of columns), a summary,
    and the final state (specimen, bonds, positions, period). A run on strips (mpiexec)
    gives each process's owned part of the final state: its bonds and the positions of
    the particles ``particle_ids`` (the user's ids; None: every particle, in order)."""
    records: dict
    events: dict
    summary: dict
    specimen: object = None
    bonds: object = None
    positions: np.ndarray = None
    period: float = None
    particle_ids: np.ndarray = None

    @property
    def outcome(self) -> str:
        return self.summary["outcome"]

    def __getitem__(self, name):
        return self.records[name]


def records_arrays(rows) -> dict:
    """The record rows as a dict of column arrays (integers as int64)."""
    records = {c: np.array([r[c] for r in rows]) for c in COLUMN_NAMES}
    for c in INT_COLUMNS:
        records[c] = records[c].astype(np.int64)
    return records


def events_arrays(events) -> dict:
    """The event log (a list of column tuples) as a dict of column arrays."""
    if events:
        cols = [np.concatenate([e[k] for e in events]) for k in range(len(EVENT_COLUMNS))]
    else:
        cols = [np.zeros(0)] * len(EVENT_COLUMNS)
    out = dict(zip(EVENT_COLUMNS, cols))
    out["kind"] = np.where(np.asarray(out["kind"]) == 0, *EVENT_KINDS) if len(cols[0]) else np.zeros(0, str)
    for c in ("state", "i", "j", "shift", "avalanche"):
        out[c] = np.asarray(out[c], dtype=np.int64)
    return out


def horizontal(specimen, i, j, s) -> np.ndarray:
    """Which pairs are "horizontal" (|cos| > 1/sqrt 2) in the initial geometry."""
    x0 = specimen.positions
    r = x0[j] - x0[i]
    r[:, 0] += s * specimen.period0
    return np.abs(r[:, 0]) > np.abs(r[:, 1])


def initial_bond_stats(specimen, b, owned=None) -> dict:
    """What a run's summary keeps of its initial bonds (the bonds themselves are dropped
    once the run has started: 40 B per bond): their number, the shortest and longest rest
    length, and the share of horizontal ones; with ``owned`` (a strip's mask of the bonds
    it counts) the counts of those and of the horizontal among them instead of the share
    (summed over the processes at the end)."""
    hor = horizontal(specimen, b.i, b.j, b.shift)
    out = {"count": len(b), "d0_min": float(b.d0.min()) if len(b) else None,
           "d0_max": float(b.d0.max()) if len(b) else None}
    if owned is None:
        out["horizontal_fraction"] = float(hor.mean()) if len(b) else None
    else:
        out["owned"], out["owned_horizontal"] = int(owned.sum()), int((hor & owned).sum())
    return out


def direction_stats(specimen, horizontal_fraction, events, records) -> dict:
    """Loading-direction dependence of the events (paper 4.2, item 5): the share of
    "horizontal" bonds (|cos| > 1/sqrt 2 in the initial geometry) among all initial
    bonds (``horizontal_fraction``, :func:`initial_bond_stats`), among detached and among
    attached bonds; and the stress of the first detachment (the onset of plasticity)."""
    out = {"horizontal_bond_fraction": horizontal_fraction}
    for kind in EVENT_KINDS:
        m = events["kind"] == kind if len(events["state"]) else np.zeros(0, bool)
        out[f"{kind}ed_horizontal_fraction"] = (
            float(horizontal(specimen, events["i"][m], events["j"][m], events["shift"][m]).mean())
            if m.any() else None)
    det = records["detachments"] if len(records["state"]) else np.zeros(0)
    first = np.flatnonzero(det > 0)
    # the state before the first one that counts a detachment is where it happened
    out["first_detachment_sigma22"] = float(records["sigma22"][first[0] - 1]) if len(first) else None
    return out


def summary(run, st, records, events, wall) -> dict:
    """The run's summary (summary.json): outcome, moduli, counts, final strains, energies."""
    e22, nu = st.moduli if st.moduli is not None else (math.nan, math.nan)
    last = st.records[-1] if st.records else None
    cfg, ib = run.cfg, run.initial_stats
    s = {
        "outcome": st.outcome or RUNNING, "reason": st.reason, "scheme": cfg.scheme.name,
        "control": cfg.load.control, "particles": run.specimen.n,
        "initial_bonds": int(st.records[0]["bonds"]) if st.records else len(st.bonds),
        "final_bonds": len(st.bonds), "E22": e22, "E22_norm": e22 / run.vfe if run.vfe > 0 else math.nan,
        "nu": nu, "VfE": run.vfe,
        # conditioning: the stiffest bond is c0/d0_min, the softest c0/d0_max
        "min_rest_length": ib["d0_min"],
        "stiffness_contrast": ib["d0_max"] / ib["d0_min"] if ib["count"] else None,
        "detachments": st.detachments, "attachments": st.attachments, "states": len(st.records),
        "newton_iterations": st.newton_total, "rungs": st.rungs,
        # topologies whose iterative linear solve failed and went on with MUMPS
        "linear_fallbacks": st.linear_fallbacks + run.topology.fell_back(),
        "processes": 1 if run.comm is None else run.comm.getSize(), "wall_time_s": wall,
    }
    if last is not None:
        # residual strains, plastic energy and the plastic Poisson ratio are what an unloaded
        # specimen keeps: only a stress-controlled state at zero load has them (a strain-
        # controlled specimen back at eps22 = 0 still carries a stress)
        unloaded = run.control.name == "stress" and len(st.records) > 1 and last["load"] == 0.0
        s.update({"final_load": last["load"], "final_sigma22": last["sigma22"], "final_eps11": last["eps11"],
                  "final_eps22": last["eps22"], "dissipation": last["W"] - last["U"], "E_det": last["E_det"],
                  "residual_eps11": last["eps11"] if unloaded else None,
                  "residual_eps22": last["eps22"] if unloaded else None,
                  "plastic_energy": last["W"] - last["U"] if unloaded else None,
                  "plastic_poisson": -last["eps11"] / last["eps22"] if unloaded and last["eps22"] != 0 else None})
    if st.outcome == RUNAWAY:
        s["runaway_sigma22"] = run.control.sigma(st.load)
    s.update(run.direction_stats(events, records))
    return s


def build_result(run, st, wall=0.0) -> Result:
    """The :class:`Result` of ``run`` in state ``st`` (a finished run, or a partial one)."""
    records = records_arrays(st.records)
    events = events_arrays(st.events)
    return Result(records, events, summary(run, st, records, events, wall), run.specimen, st.bonds,
                  st.x.copy(), st.period)
