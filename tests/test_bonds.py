"""Periodic neighbour search against a brute-force search over images."""
import numpy as np
import pytest

from ncdtruss import InputError, generate, initial_bonds, interaction_radius
from ncdtruss.bonds import pairs_within


def brute_force(x, L, R):
    out = set()
    n = len(x)
    for a in range(n):
        for b in range(a + 1, n):
            for s in (-1, 0, 1):
                d = np.hypot(x[b, 0] + s * L - x[a, 0], x[b, 1] - x[a, 1])
                if d <= R:
                    out.add((a, b, s, round(d, 12)))
    return out


@pytest.mark.parametrize("lam,nx,ny,seed", [(0.0, 10, 10, 0), (0.5, 7, 5, 1), (1.0, 6, 9, 2), (0.8, 4, 4, 3)])
def test_periodic_bonds_match_brute_force(lam, nx, ny, seed):
    sp = generate(nx, ny, lam, seed=seed)
    R = interaction_radius(1.1, 1, 1)
    b = initial_bonds(sp.positions, sp.period0, R)
    got = {(i, j, s, round(d, 12)) for i, j, s, d in zip(b.i, b.j, b.shift, b.d0)}
    assert got == brute_force(sp.positions, sp.period0, R)
    assert (b.i < b.j).all()
    assert (b.shift != 0).any()         # the seam is bonded


def test_unwrapped_and_deformed_positions(rng):
    """Particles that drifted across the seam (x < 0 or x > L) still find their images."""
    sp = generate(8, 6, 0.7, seed=5)
    x = sp.positions + 0.1 * rng.standard_normal(sp.positions.shape)
    x[:, 0] -= 0.8                       # shift everything left of the origin
    L, R = sp.period0 * 1.02, interaction_radius(1.1, 1, 1)
    i, j, s, d = pairs_within(x, L, R)
    assert {(a, b_, c, round(e, 12)) for a, b_, c, e in zip(i, j, s, d)} == brute_force(x, L, R)


def test_lambda0_lattice_bond_count():
    sp = generate(10, 10, 0.0, seed=0)
    b = initial_bonds(sp.positions, sp.period0, interaction_radius(1.1, 1, 1))
    # nx*ny horizontal, nx*(ny-1) vertical, 2 nx (ny-1) diagonal; the seam carries
    # ny horizontal and 2 (ny-1) diagonal bonds (docs/model.md §18)
    assert len(b) == 100 + 90 + 180
    assert (b.shift != 0).sum() == 10 + 18


def test_radius_must_be_below_half_period():
    sp = generate(3, 4, 0.0, seed=0)
    with pytest.raises(InputError, match="L/2"):
        initial_bonds(sp.positions, sp.period0, interaction_radius(1.1, 1, 1))


@pytest.mark.parametrize("seed,lam", [(0, 0.5), (3, 0.9), (5, 0.0)])
def test_initial_bonds_and_near_pairs_come_from_one_search(seed, lam):
    """The bonds are initial_bonds' exactly (same pairs, order and rest lengths); the
    near keys are sorted, hold every bond and only pairs within factor R."""
    from ncdtruss.bonds import initial_bonds_and_near, pair_keys, decode_keys, bond_vectors

    sp = generate(9, 11, lam, seed)
    R = interaction_radius(1.1, 1, 1)
    ref = initial_bonds(sp.positions, sp.period0, R)
    b, near = initial_bonds_and_near(sp.positions, sp.period0, R, 1.02)
    for f in ("i", "j", "shift", "d0"):
        assert np.array_equal(getattr(b, f), getattr(ref, f)), f
    assert (np.diff(near) > 0).all()
    assert np.isin(pair_keys(b.i, b.j, b.shift, sp.n), near).all()
    i, j, s = decode_keys(near, sp.n)
    d = np.hypot(*bond_vectors(sp.positions, sp.period0, i, j, s).T)
    assert (d <= 1.02 * R).all() and len(near) >= len(b)


@pytest.mark.parametrize("chunk", [1, 5, 1 << 16])
def test_the_searches_give_the_same_numbers_by_chunks(chunk, monkeypatch, rng):
    """The pair searches and the bonds' lengths work through the pairs by chunks (no
    vectors of every pair at once): the same pairs, in the same order, and the same
    lengths bit for bit as the vectors of all pairs at once (elementwise: geometry)."""
    import ncdtruss.bonds as B
    from ncdtruss.element import geometry

    sp = generate(9, 7, 0.6, seed=3)
    x = sp.positions + 0.05 * rng.standard_normal(sp.positions.shape)
    L, R = sp.period0, interaction_radius(1.1, 1, 1)
    whole = pairs_within(x, L, R)
    verlet = B.VerletList(R)
    monkeypatch.setattr(B, "LENGTH_CHUNK", chunk)
    for got in (pairs_within(x, L, R), verlet.pairs_within(x, L)):
        for a, b in zip(got, whole):
            assert a.dtype == b.dtype and np.array_equal(a, b)
    i, j, s, _ = whole
    assert np.array_equal(B.bond_lengths(x, L, i, j, s), geometry(x, L, i, j, s)[1])
    assert len(B.bond_lengths(x, L, i[:0], j[:0], s[:0])) == 0
