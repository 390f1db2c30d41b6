"""Truss element kernels (paper eq 4, 19–25; docs/model.md §4–5), vectorised over all bonds.

For a bond (I, J, s) with rest length d0 and bond vector r = x_J + s L e1 − x_I:

    d = |r|,  n = r / d,  f = c0 (d − d0) / d0            (tension positive)
    energy  = (c0 / 2 d0) (d − d0)²

The element unknowns are q_e = (x_I, y_I, x_J, y_J, L): r = B q_e + const with
B = [−I  I  s e1] (2 × 5), so the period L enters exactly like a displacement of J
scaled by s. With the 2 × 2 bond stiffness

    K2 = (c0 / d0) n nᵀ + (f / d) (I − n nᵀ)

the internal force is Bᵀ (f n) and the tangent is Bᵀ K2 B. Its upper-left 4 × 4 block
is eq 19, k = (c0/d0) G + (f/d)(AᵀA − G) with G = (nA)ᵀ(nA), A = [−I I]; the last row
and column are the bond's coupling to the period (docs/model.md §6).

All functions take arrays of length b and return arrays with a leading bond axis.
"""
from __future__ import annotations

import numpy as np

from .bonds import bond_vectors


def geometry(x, period, i, j, shift):
    """Bond vectors r (b, 2), lengths d (b,), unit vectors n (b, 2)."""
    r = bond_vectors(x, period, i, j, shift)
    d = np.hypot(r[:, 0], r[:, 1])
    n = r / d[:, None]
    return r, d, n


def geometry_components(x, period, i, j, shift):
    """Lengths d (b,) and unit vector components nx, ny (b,) of the bonds: the same
    quantities as :func:`geometry`, in 1D arrays from flat gathers (a few times faster
    than the 2D fancy indexing, which matters in the batch engine's inner loop).
    ``period`` may be an array (one L per bond)."""
    i2, j2 = 2 * np.asarray(i), 2 * np.asarray(j)
    return geometry_gathered(np.asarray(x).reshape(-1), period, (i2, i2 + 1, j2, j2 + 1), shift)


def geometry_gathered(xf, period, flat, shift, seam=None):
    """:func:`geometry_components` of flat positions ``xf`` (2n,) with the bonds' flat
    coordinate indices ``flat`` = (2i, 2i + 1, 2j, 2j + 1) given (kept by a caller that
    evaluates the same bonds many times). With ``seam`` = (indices, shifts) of the bonds
    whose shift is not 0, the period is added to those only (``shift`` unused; ``period``
    then one value or one per seam bond): the same numbers in fewer passes."""
    xi, yi, xj, yj = flat
    rx = xf.take(xj)
    rx -= xf.take(xi)
    if seam is None:
        rx += shift * period
    else:
        rx[seam[0]] += seam[1] * period
    ry = xf.take(yj)
    ry -= xf.take(yi)
    d = np.sqrt(rx * rx + ry * ry)
    inv = 1.0 / d
    return d, rx * inv, ry * inv


def axial_force(d, d0, c0=1.0):
    """f = c0 (d − d0)/d0, tension positive (eq 4 below detachment)."""
    return c0 * (d - d0) / d0


def strain(d, d0):
    return (d - d0) / d0


def energy(d, d0, c0=1.0):
    """Bond energies (c0 / 2 d0) (d − d0)², shape (b,)."""
    return 0.5 * c0 * (d - d0) ** 2 / d0


def element_forces(n, f, shift):
    """Element internal force vectors on (x_I, y_I, x_J, y_J, L), shape (b, 5)."""
    fn = f[:, None] * n
    out = np.empty((len(f), 5))
    out[:, 0:2] = -fn
    out[:, 2:4] = fn
    out[:, 4] = shift * fn[:, 0]
    return out


def bond_stiffness(n, d, d0, f, c0=1.0):
    """K2 = (c0/d0) n nᵀ + (f/d)(I − n nᵀ), shape (b, 2, 2)."""
    nn = n[:, :, None] * n[:, None, :]
    km = (c0 / d0)[:, None, None] * nn if np.ndim(d0) else (c0 / d0) * nn
    kg = (f / d)[:, None, None] * (np.eye(2)[None] - nn)
    return km + kg


def stiffness_components(nx, ny, d, d0, f, c0=1.0):
    """(kxx, kxy, kyy), each (b,): the three distinct entries of :func:`bond_stiffness`,
    computed in the same floating-point order."""
    a, g = c0 / d0, f / d
    xx, xy, yy = nx * nx, nx * ny, ny * ny
    return a * xx + g * (1.0 - xx), a * xy + g * (0.0 - xy), a * yy + g * (1.0 - yy)


def stiffness_component_array(nx, ny, d, d0, f, c0=1.0):
    """:func:`stiffness_components` as one (b, 3) array, bit for bit, with two (b,)
    temporaries instead of eight (the Jacobian's transient memory at 10^6 particles)."""
    k = np.empty((len(d), 3))
    a = np.divide(c0, d0)
    g = np.divide(f, d)
    t = np.empty(len(d))
    for c, (p, q, one) in enumerate(((nx, nx, 1.0), (nx, ny, 0.0), (ny, ny, 1.0))):
        out = k[:, c]
        np.multiply(p, q, out=out)             # the direction product ...
        np.subtract(one, out, out=t)
        t *= g                                 # g (1 - xx) ...
        out *= a                               # + a xx
        out += t
    return k


# Each of the 25 entries of an element tangent (row-major on x_I, y_I, x_J, y_J, L) as
# sign * k[component] * shift**power, k = (kxx, kxy, kyy) (see element_tangents)
_R, _C = np.divmod(np.arange(25), 5)
_A, _B = _R % 2, _C % 2
TANGENT_COMPONENT = np.where((_R < 4) & (_C < 4), _A + _B, np.where(_R == 4, np.where(_C == 4, 0, _B), _A))
TANGENT_POWER = (_R == 4).astype(int) + (_C == 4)
TANGENT_SIGN = np.where((_R == 4) & (_C == 4), 1, np.where((_R < 2) == (_C < 2), 1, -1))
del _R, _C, _A, _B


def element_tangents(n, d, d0, f, shift, c0=1.0):
    """Element tangents on (x_I, y_I, x_J, y_J, L), shape (b, 5, 5), = Bᵀ K2 B."""
    k2 = bond_stiffness(n, d, d0, f, c0)
    s = shift.astype(float)
    ke = np.empty((len(d), 5, 5))
    ke[:, 0:2, 0:2] = k2
    ke[:, 0:2, 2:4] = -k2
    ke[:, 2:4, 0:2] = -k2
    ke[:, 2:4, 2:4] = k2
    col = k2[:, :, 0] * s[:, None]          # K2 · (s e1)
    ke[:, 0:2, 4] = -col
    ke[:, 2:4, 4] = col
    ke[:, 4, 0:2] = -col
    ke[:, 4, 2:4] = col
    ke[:, 4, 4] = k2[:, 0, 0] * s * s
    return ke


def tangent_eq19(n, d, d0, f, c0=1.0):
    """The paper's 4 × 4 local stiffness (eq 19) on (x_I, y_I, x_J, y_J), shape (b, 4, 4)."""
    zero = np.zeros(len(d), dtype=np.int64)
    return element_tangents(n, d, d0, f, zero, c0)[:, :4, :4]
