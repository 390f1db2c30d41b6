"""What a run will cost: an estimate of its number of events up front, and its budget.

A bond that is stretched by S since its (re)attachment slips (detaches, re-attaches at
zero strain): along a history that strains the specimen by Σ|Δε| in all, a bond slips
about a Σ|Δε| / S times, and the event scheme resolves every slip. The estimate is
``events ≈ a M Σ|Δε| / S`` (M bonds; Σ|Δε| the strain targets' path under strain control,
the stress targets' path over the initial modulus E22 under stress control, where plastic
flow adds to it), with a = 0.3 fitted to measured runs: the default specimen (192 events,
a = 0.12 under stress control; 1,203 under strain control, a = 0.31) and a dense-slip
specimen (14 x 17, S = 1.14e-4: 322,000, a = 0.64). It is an order of magnitude, not more.
"""
from __future__ import annotations

import math
import time

from .outcomes import BUDGET
from .state import RunEnded

EVENTS_PER_STRAIN = 0.3
# an estimate above this gets a word before the run (and how to bound it)
MANY_EVENTS = 20000


def estimate_events(cfg, bonds: int, e22: float) -> int:
    """About how many attach/detach events the history of ``cfg`` takes for ``bonds``
    bonds and initial modulus ``e22`` (c0/ax)."""
    t = cfg.load.resolved_targets()
    path = sum(abs(b - a) for a, b in zip(t, t[1:]))
    if cfg.load.control == "stress":
        scale = 1.0
        if cfg.load.stress_units == "normalized":
            from .moduli import normalization

            scale = normalization(cfg.specimen.connectivity, cfg.specimen.ax, cfg.specimen.ay, cfg.material.c0)
        path = path * scale / e22 if e22 and math.isfinite(e22) and e22 > 0 else math.nan
    if not math.isfinite(path):
        return 0
    return int(round(EVENTS_PER_STRAIN * bonds * path / cfg.material.detach_strain))


class Budget:
    """The run's budget of events (``scheme.max_events``) and wall seconds
    (``scheme.max_seconds``); :meth:`check` ends the run with the outcome ``budget``."""

    def __init__(self, scheme_cfg, agree=None):
        self.max_events = int(scheme_cfg.max_events)
        self.max_seconds = float(scheme_cfg.max_seconds)
        self.t0 = time.perf_counter()
        # (on strips: the largest elapsed time over the processes, so that all stop together)
        self.agree = agree if agree is not None else (lambda v: v)

    def check(self, st):
        events = st.detachments + st.attachments
        if self.max_events and events > self.max_events:
            raise RunEnded(BUDGET, f"{events} events passed scheme.max_events = {self.max_events} at load "
                                   f"{st.load:.6g}; the records up to here are kept")
        if self.max_seconds and self.agree(time.perf_counter() - self.t0) > self.max_seconds:
            raise RunEnded(BUDGET, f"{self.max_seconds:g} s passed (scheme.max_seconds) at load {st.load:.6g}, "
                                   f"after {events} events; the records up to here are kept")


# Peak memory per particle of a run (one loading increment of a lambda = 0.5 specimen at
# 10^6 particles, benchmarks/memory.py, docs/scaling.md): GAMG on one process and summed
# over two; MUMPS (strain control, LDL^T) on one process. More processes than two are
# taken at the two-process sum; MUMPS under MPI at one process's times the same 1.45.
PEAK_BYTES_PER_PARTICLE = {("gamg", 1): 2.9e3, ("gamg", 2): 4.4e3, ("mumps", 1): 6.8e3, ("mumps", 2): 9.9e3,
                           ("lu", 1): 6.8e3}
# GAMG under MPI with PETSc's memory-lean Galerkin products (LEAN_PTAP): the same run's
# peak, summed over two processes (3455 against 4420 MB at 10^6)
LEAN_PEAK_BYTES_PER_PARTICLE = {("gamg", 2): 3.5e3}
# the PETSc option and value of those products: MatPtAP "allatonce" keeps no intermediate
# products for the numeric phase (the default MPI algorithm keeps P^T A P's pieces), and
# recomputes more per GAMG set-up (docs/scaling.md, memory: its cost in time)
LEAN_PTAP = ("matptap_via", "allatonce")


def estimate_peak_memory(kind: str, particles: int, processes: int = 1, lean: bool = False) -> float:
    """About how many bytes a run of ``particles`` with linear solver ``kind`` (lu, mumps,
    gamg) peaks at, summed over its ``processes`` (within ~20 %: the measured constants
    of :data:`PEAK_BYTES_PER_PARTICLE`, which grow a little with the bonds per particle);
    ``lean``: with the memory-lean Galerkin products (:data:`LEAN_PTAP`, GAMG under MPI)."""
    key = (kind, min(int(processes), 2))
    table = LEAN_PEAK_BYTES_PER_PARTICLE if lean and key in LEAN_PEAK_BYTES_PER_PARTICLE else PEAK_BYTES_PER_PARTICLE
    per = table.get(key, PEAK_BYTES_PER_PARTICLE[("gamg", 2)])
    return per * int(particles)


def lean_products_possible(kind: str, processes: int) -> bool:
    """Whether the memory-lean Galerkin products change this run's peak (GAMG on several
    processes; on one, PETSc's sequential product keeps nothing to spare)."""
    return kind == "gamg" and int(processes) > 1


def available_memory():
    """Bytes this machine can still give (MemAvailable of /proc/meminfo), or None where
    that cannot be read."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        return None
    return None


def memory_check(kind: str, particles: int, mpi=None, available=None, lean: bool = False) -> str:
    """'' if a run of ``particles`` with linear solver ``kind`` fits in the memory
    available (:func:`estimate_peak_memory` against :func:`available_memory` plus what
    the processes hold already, on each node: the processes of ``mpi`` that share one),
    else what it needs against what there is (worst node). Collective over ``mpi``.
    ``available``: the bytes free on this node (tests); ``lean``: with the memory-lean
    Galerkin products (:data:`LEAN_PTAP`)."""
    import resource

    size = 1 if mpi is None else mpi.Get_size()
    node = None
    if size > 1:
        from mpi4py import MPI

        node = mpi.Split_type(MPI.COMM_TYPE_SHARED)     # the processes on this one's node
    on_node = 1 if node is None else node.Get_size()
    need = estimate_peak_memory(kind, particles, size, lean)
    free = available_memory() if available is None else float(available)
    held = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0 * on_node
    ratio = need / size * on_node / (free + held) if free is not None else 0.0
    if node is not None:
        node.Free()
        ratio = mpi.allreduce(ratio, op=MPI.MAX)
    if ratio < 0.9:
        return ""
    per = estimate_peak_memory(kind, 1, size, lean)
    where = "" if size == 1 else f" on {size} processes"
    return (f"this run needs about {need / 1e9:.1f} GB ({per / 1e3:.1f} kB per particle for {int(particles):,} "
            f"particles with {kind}{where}, measured at 10^6 here), {ratio:.1f} x the memory available"
            + (" on a node" if size > 1 else ""))
