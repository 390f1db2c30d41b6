"""How the top row is loaded (docs/model.md, boundary conditions): a strategy chosen once per run.

* :class:`StressControl` (the paper's): the total vertical force F = σ L is shared
  equally by the top-row particles; the load parameter is the macro true stress σ22
  (in c0/ax, or in V_f E with ``load.stress_units = "normalized"``).
* :class:`StrainControl`: the top row moves rigidly in y (free in x) so that
  ε22 = ln(H/H0) of the top row's prescribed height equals the load parameter; σ22 is
  the reaction divided by L. It follows the response past the peak, where stress
  control has no equilibrium.
"""
from __future__ import annotations

import math

import numpy as np


class StressControl:
    name = "stress"
    # a top-row particle out of the solve cannot carry its share of the load
    needs_load_path = True

    def __init__(self, specimen, scale: float, runaway_strain: float):
        self.scale = float(scale)          # c0/ax per unit of the load parameter
        self.runaway_strain = float(runaway_strain)

    def sigma(self, load: float) -> float:
        """σ22 (c0/ax) at load parameter ``load``."""
        return load * self.scale

    def apply(self, st, problem, load: float) -> None:
        """Set the load parameter of state ``st`` (``problem``: the live topology or None)."""
        st.load = load

    def sync(self, st, problem) -> None:
        """Give a rebuilt ``problem`` the prescribed coordinates of ``st`` (a restart)."""

    def force_and_sigma(self, st, problem):
        """(F on the top row (c0), σ22 (c0/ax)) of the equilibrium ``st``."""
        sigma = self.sigma(st.load)
        return sigma * st.period, sigma

    def predict(self, problem, q, old_load: float, load: float) -> None:
        """Move the unknowns q of the equilibrium at ``old_load`` towards the one at
        ``load`` before Newton starts (in place); under stress control they stay."""

    def descent_force(self, sigma: float, period: float) -> float:
        """The dead load F frozen at the start of a descent step."""
        return sigma * period

    def runs_away(self, eps22: float) -> bool:
        """|ε22| past ``solver.runaway_strain``: the flow at a fixed load does not stop."""
        return abs(eps22) > self.runaway_strain


class StrainControl(StressControl):
    name = "strain"
    needs_load_path = False

    def __init__(self, specimen, scale: float, runaway_strain: float):
        super().__init__(specimen, scale, runaway_strain)
        self.top = specimen.top
        self.top_flat = 2 * specimen.top + 1
        self.top_y0 = specimen.positions[specimen.top, 1].copy()
        self.y_bottom = float(specimen.positions[specimen.bottom, 1].mean())
        self.h0 = float(specimen.positions[specimen.top, 1].mean()) - self.y_bottom

    def apply(self, st, problem, load: float) -> None:
        """Set the load and move the top row to y0 + H0 (exp(ε22) − 1)."""
        st.load = load
        y = self.top_y0 + self.h0 * (math.exp(load) - 1.0)
        st.x[self.top, 1] = y
        if problem is not None:
            problem.set_prescribed(self.top_flat, y)

    def predict(self, problem, q, old_load: float, load: float) -> None:
        """The affine part of the strain increment: every free y moves away from the
        bottom in proportion, y_b + (y − y_b) exp(ε − ε_old), as the top row does.
        Moving the top row alone would start Newton with its bonds strained by about
        Δε H / a_y (0.1 at 100 rows for Δε = 1e-3), far from the equilibrium."""
        if load == old_load:
            return
        ys = np.flatnonzero(problem.dm.free_flat % 2 == 1)
        q[ys] = self.y_bottom + (q[ys] - self.y_bottom) * math.exp(load - old_load)

    def sync(self, st, problem) -> None:
        problem.set_prescribed(self.top_flat, st.x[self.top, 1])

    def force_and_sigma(self, st, problem):
        forces, _ = problem.particle_forces(st.x, st.period)
        force = float(forces[self.top, 1].sum())
        return force, force / st.period

    def descent_force(self, sigma: float, period: float) -> float:
        return 0.0

    def runs_away(self, eps22: float) -> bool:
        return False  # the top row is held: no flow at a fixed load


CONTROLS = {"stress": StressControl, "strain": StrainControl}


def make_control(name: str, specimen, scale: float, runaway_strain: float):
    """The strategy ``load.control = name``."""
    return CONTROLS[name](specimen, scale, runaway_strain)
