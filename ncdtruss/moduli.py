"""The initial moduli E22 and ν of a specimen, and the V_f E normalization (docs/model.md)."""
from __future__ import annotations

import math

import numpy as np

from .newton import PREFIX


def normalization(connectivity: float, ax: float, ay: float, c0: float = 1.0) -> float:
    """V_f E (c0/ax): c0 × (rest lengths of the λ = 0 bonds of one cell) / (ax ay), each
    bond of the infinite λ = 0 lattice counted once (≈ 4.83 c0/ax for square cells at
    C = 1.1)."""
    radius = connectivity * math.hypot(ax, ay)
    k = int(math.ceil(radius / min(ax, ay))) + 1
    total = 0.0
    for di in range(-k, k + 1):
        for dj in range(-k, k + 1):
            if (di, dj) == (0, 0):
                continue
            d = math.hypot(di * ax, dj * ay)
            if d <= radius * (1 + 1e-12):
                total += d
    return c0 * 0.5 * total / (ax * ay)


def initial_moduli(specimen, bonds, c0=1.0, topology=None, **solver):
    """E22 (c0/ax) and ν of the specimen at t = 0 from the tangent.

    A unit macro stress δσ22 under stress control: K δq = ∂f_ext/∂σ (the top row's y
    gets L0 / n_top). E22 = δσ / δε22 and ν = −δε11 / δε22 with δε22 = δH / H0,
    δε11 = δL / L0. NaN when the specimen has no load path.

    ``topology``: the stress-controlled (problem, solver) of exactly this bond set at the
    initial positions, if the caller has one (a run under stress control does): its
    matrix is reused instead of building another (at 10^6 particles that saves ~20 s).
    Otherwise one is built with the options prefix ``ncd_moduli_``. ``solver``: the
    keywords of :func:`ncdtruss.topology.build` (linear, direct_max_dofs, comm).
    """
    from .topology import build

    x = specimen.positions
    period = specimen.period0
    own = topology is None
    if own:
        topology = build(specimen, bonds, x, period, "stress", c0, prefix=PREFIX + "moduli_", **solver)
        topology[1].zero_load_only = True     # (MUMPS may factor it as LDL^T)
    problem, newton = topology
    try:
        if problem.ndof == 0 or not problem.top_loaded:
            return math.nan, math.nan
        q = problem.pack(x, period)
        rhs = np.zeros(problem.ndof)
        rhs[problem.top_ydof] = period / problem.ntop
        # under GAMG Newton's KSP: its hierarchy is then the first Newton solve's
        dq = newton.linear_solve(lambda: problem.jacobian_values(q, 0.0, out=newton.value_buffer()), rhs,
                                 newton_ksp=newton.kind == "gamg")
        if dq is None:
            return math.nan, math.nan
        top_dy = dq[problem.top_ydof].mean()
        h0 = x[specimen.top, 1].mean() - x[specimen.bottom, 1].mean()
        dL = dq[problem.dm.ldof] if problem.dm.ldof >= 0 else 0.0
        return float(h0 / top_dy), float(-(dL / period) / (top_dy / h0))
    finally:
        if own:
            newton.destroy()
