"""Element kernels and the assembled tangent against central differences (eq 19-25)."""
import numpy as np
import pytest

from ncdtruss.element import (axial_force, element_forces, element_tangents, energy, geometry,
                              tangent_eq19)
from ncdtruss.topology import build


def test_eq19_matches_paper_form(rng):
    # k = (c0/d0) G + (f/d)(A^T A - G), G = (nA)^T (nA), A = [-I I]
    x = rng.random((2, 2)) * 2
    i, j, s = np.array([0]), np.array([1]), np.array([0])
    _, d, n = geometry(x, 10.0, i, j, s)
    d0 = d * 0.97
    f = axial_force(d, d0, 2.0)
    k = tangent_eq19(n, d, d0, f, 2.0)[0]
    A = np.hstack([-np.eye(2), np.eye(2)])
    nA = n[0] @ A
    G = np.outer(nA, nA)
    ref = (2.0 / d0[0]) * G + (f[0] / d[0]) * (A.T @ A - G)
    assert np.allclose(k, ref, rtol=1e-14, atol=1e-14)


def test_element_force_is_energy_gradient(rng):
    # per-bond: forces on (xI, yI, xJ, yJ, L) = d(energy)/dq by central differences
    x = rng.random((2, 2)) * 3
    for s in (-1, 0, 1):
        L = 4.0
        i, j, sh = np.array([0]), np.array([1]), np.array([s])
        _, d, n = geometry(x, L, i, j, sh)
        d0 = d * 1.03
        fe = element_forces(n, axial_force(d, d0), sh)[0]
        ke = element_tangents(n, d, d0, axial_force(d, d0), sh)[0]
        h = 1e-6
        q = np.array([x[0, 0], x[0, 1], x[1, 0], x[1, 1], L])

        def en(q):
            xx = q[:4].reshape(2, 2)
            _, dd, _ = geometry(xx, q[4], i, j, sh)
            return energy(dd, d0).sum()

        def fo(q):
            xx = q[:4].reshape(2, 2)
            _, dd, nn = geometry(xx, q[4], i, j, sh)
            return element_forces(nn, axial_force(dd, d0), sh)[0]

        g = np.array([(en(q + h * e) - en(q - h * e)) / (2 * h) for e in np.eye(5)])
        kfd = np.column_stack([(fo(q + h * e) - fo(q - h * e)) / (2 * h) for e in np.eye(5)])
        assert np.allclose(fe, g, rtol=1e-7, atol=1e-10)
        assert np.allclose(ke, kfd, rtol=1e-6, atol=1e-9)
        assert np.allclose(ke, ke.T, atol=1e-14)


@pytest.mark.parametrize("control", ["stress", "strain"])
def test_assembled_jacobian_central_differences(disordered, rng, control):
    """Full Jacobian (L row/column and, under stress control, the load's L-dependence)
    against central differences of the residual: relative error <= 1e-6."""
    sp, bonds = disordered
    x = sp.positions + 0.02 * rng.standard_normal(sp.positions.shape)
    problem, solver = build(sp, bonds, x, sp.period0 * 1.01, control=control)
    try:
        assert problem.dm.ldof >= 0, "the specimen has seam bonds, so L is an unknown"
        sigma = -0.02
        q = problem.pack(x, sp.period0 * 1.01)
        J = problem.pattern.to_scipy(problem.jacobian_values(q, sigma)).toarray()
        h = 1e-6
        Jfd = np.empty_like(J)
        for k in range(problem.ndof):
            e = np.zeros(problem.ndof)
            e[k] = h
            Jfd[:, k] = (problem.residual(q + e, sigma) - problem.residual(q - e, sigma)) / (2 * h)
        err = np.abs(J - Jfd).max() / np.abs(J).max()
        assert err <= 1e-6
        # the L column carries the load coupling -sigma/n_top on the top row's y
        if control == "stress":
            col = J[problem.top_ydof, problem.dm.ldof]
            Jnol = problem.pattern.to_scipy(problem.jacobian_values(q, sigma, frozen_load=True)).toarray()
            assert np.allclose(col - Jnol[problem.top_ydof, problem.dm.ldof], -sigma / problem.ntop, rtol=1e-12)
            assert not np.allclose(J, J.T)        # the follower load F = sigma L is not conservative
        else:
            assert np.allclose(J, J.T, atol=1e-12)
    finally:
        solver.destroy()


def test_tangent_entries_from_three_stiffness_components_equal_element_tangents():
    # the batch engine assembles each entry as sign * k[component] * shift**power
    from ncdtruss.element import TANGENT_COMPONENT, TANGENT_POWER, TANGENT_SIGN, stiffness_components

    rng = np.random.default_rng(3)
    b = 64
    ang = rng.uniform(0, 2 * np.pi, b)
    n = np.column_stack([np.cos(ang), np.sin(ang)])
    d, d0 = rng.uniform(0.8, 1.2, b), rng.uniform(0.8, 1.2, b)
    f, s = rng.normal(size=b), rng.integers(-1, 2, b)
    k = np.column_stack(stiffness_components(n[:, 0], n[:, 1], d, d0, f, 1.7))
    sf = s.astype(float)[:, None]
    coef = TANGENT_SIGN * np.where(TANGENT_POWER == 0, 1.0, np.where(TANGENT_POWER == 1, sf, sf * sf))
    ke = element_tangents(n, d, d0, f, s, 1.7)
    assert np.array_equal((k[:, TANGENT_COMPONENT] * coef).reshape(b, 5, 5), ke)   # bit for bit
    # and the (b, 3) array computed in place (the problems' Jacobian) is the same, bit for bit
    from ncdtruss.element import stiffness_component_array

    assert np.array_equal(stiffness_component_array(n[:, 0], n[:, 1], d, d0, f, 1.7).view(np.int64),
                          k.view(np.int64))
