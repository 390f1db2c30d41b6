"""The state of a run: everything its future depends on, as arrays and counters.

A :class:`RunState` is what a checkpoint saves and restores whole
(:mod:`ncdtruss.io.checkpoint` writes every field); the schemes
(:mod:`ncdtruss.schemes`) advance it from one load to the next. It holds no PETSc
object: the live topology's problem and solver are a cache that the run rebuilds from
the state (at ``topology_x``, the positions its DOF map was built at, so that a restart
repeats the arithmetic of an uninterrupted run bit for bit).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import List, Optional, Tuple

import numpy as np

from .bonds import Bonds


@dataclass
class RunState:
    """One specimen on its way through the load history.

    x, period        : current positions (n, 2) and period L (ax)
    load             : current load parameter (σ22 target or ε22 target)
    bonds            : the current bond set
    blocked          : sorted int64 keys of pairs barred from re-attaching (after_leaving)
    position         : (branch, increment) of the last completed increment
    records          : one dict per equilibrium state (the columns of
                       :data:`ncdtruss.records.COLUMNS`)
    events           : the attach/detach log so far, a list of column tuples
                       (:data:`ncdtruss.records.EVENT_COLUMNS`)
    detached_since, attached_since : the bonds detached / attached by the updates since
                       the last recorded state (for observers)
    topology_x, topology_period : where the live topology's DOF map was built (None: no
                       live topology)
    pattern_keys     : the pairs the live topology's matrix pattern is made of, when it
                       took over an earlier bond set's (None: its own bonds')
    jacobian_x, jacobian_period, jacobian_sigma : where Newton's kept Jacobian was
                       assembled (positions, L, σ; None: none kept), set between
                       increments, so that a restart factors the same matrix
    spare_keys, spare_dofs, spare_active, spare_free : when the bond set has changed
                       and no topology is built yet, the last one's pattern (its pair
                       keys) and what decides whether the next takes it over (its DOF
                       map's ndof, ldof, active particles, free unknowns; and whether its
                       solver fell back to MUMPS), set between increments, so that a
                       restart builds the same pattern (:meth:`LiveTopology.restore`)
    moduli           : (E22, ν) at t = 0 once computed (None before)
    outcome, reason  : how the run ended (None while it runs)
    The counters are cumulative over the run.
    """

    x: np.ndarray
    period: float
    bonds: Bonds
    load: float = 0.0
    blocked: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    position: Tuple[int, int] = (0, 0)
    detachments: int = 0
    attachments: int = 0
    e_det: float = 0.0              # energy of the bonds at their detachment (c0 ax)
    work: float = 0.0               # external work W (c0 ax)
    newton_total: int = 0           # Newton iterations of the whole run
    newton_its: int = 0             # of the last solve
    rung: int = 0                   # how the last equilibrium was found (0 Newton, 1 halving, 2 descent)
    avalanche: int = 0              # id of the current avalanche (events at one load)
    new_avalanche: bool = True      # the next event starts a new avalanche
    last_detached: bool = False     # the last update detached a bond
    linear_fallbacks: int = 0       # topologies whose iterative linear solve fell back to MUMPS
    halvings: int = 0
    continuations: int = 0
    descent_steps: int = 0
    moduli: Optional[Tuple[float, float]] = None
    records: List[dict] = field(default_factory=list)
    events: List[tuple] = field(default_factory=list)
    detached_since: List[Bonds] = field(default_factory=list)
    attached_since: List[Bonds] = field(default_factory=list)
    topology_x: Optional[np.ndarray] = None
    topology_period: float = math.nan
    pattern_keys: Optional[np.ndarray] = None
    jacobian_x: Optional[np.ndarray] = None
    jacobian_period: float = math.nan
    jacobian_sigma: float = math.nan
    spare_keys: Optional[np.ndarray] = None
    spare_dofs: Optional[np.ndarray] = None
    spare_active: Optional[np.ndarray] = None
    spare_free: Optional[np.ndarray] = None
    outcome: Optional[str] = None
    reason: str = ""

    @classmethod
    def initial(cls, specimen, bonds) -> "RunState":
        """The stress-free state of ``specimen`` with its initial ``bonds``."""
        return cls(x=specimen.positions.copy(), period=specimen.period0, bonds=bonds)

    @property
    def rungs(self) -> dict:
        return {"halvings": self.halvings, "continuations": self.continuations,
                "descent_steps": self.descent_steps}


class RunEnded(Exception):
    """Raised where a run ends before its history does (runaway, mechanism, solver
    failure): the run loop catches it and records the outcome and its reason."""

    def __init__(self, outcome: str, reason: str):
        super().__init__(f"{outcome}: {reason}")
        self.outcome = outcome
        self.reason = reason
