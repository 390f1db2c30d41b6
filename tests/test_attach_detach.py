"""The detachment and attachment rules (eq 14-18) on hand-built cases."""
import numpy as np

from ncdtruss.attach_detach import update
from ncdtruss.bonds import Bonds

L = 100.0      # no periodic images in these small cases
R = 1.5
S = 0.01


def bonds_of(pairs, d0):
    i, j = zip(*pairs)
    return Bonds(i, j, [0] * len(i), d0)


def test_detach_only_in_tension_beyond_S():
    # 0-1 stretched 2% (> S), 1-2 compressed 5% (never detaches), 0-2 stretched 0.5%
    x = np.array([[0.0, 0.0], [1.02, 0.0], [0.5, 0.95]])
    d12 = np.hypot(0.52, 0.95)
    d02 = np.hypot(0.5, 0.95)
    b = bonds_of([(0, 1), (1, 2), (0, 2)], [1.0, d12 / 0.95, d02 / 1.005])
    up = update(x, L, b, np.ones(3, bool), R, S)
    assert [(int(i), int(j)) for i, j in zip(up.detached.i, up.detached.j)] == [(0, 1)]
    assert len(up.attached) == 0
    assert len(up.bonds) == 2
    assert np.isclose(up.detached_energy, 0.5 * 0.02 ** 2 / 1.0)


def test_attach_at_zero_strain():
    x = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.4, 1.4]])
    b = bonds_of([(0, 1), (0, 2), (1, 2)], [1.0, 1.0, np.sqrt(2)])
    up = update(x, L, b, np.ones(3, bool), R, S, state_index=7)
    # 1-3 (d = 1.456) and 2-3 (d = 1.456) come within R = 1.5; 0-3 (1.98) does not
    pairs = {(int(i), int(j)) for i, j in zip(up.attached.i, up.attached.j)}
    assert pairs == {(1, 3), (2, 3)}
    assert np.allclose(up.attached.d0, np.hypot(0.4, 1.4))
    assert (up.attached.born == 7).all()
    assert len(up.detached) == 0


def test_detached_pair_does_not_reattach_in_the_same_update():
    x = np.array([[0.0, 0.0], [1.05, 0.0], [0.5, 0.9]])
    b = bonds_of([(0, 1), (0, 2), (1, 2)], [1.0, np.hypot(0.5, 0.9), np.hypot(0.55, 0.9)])
    up = update(x, L, b, np.ones(3, bool), R, S)
    assert len(up.detached) == 1 and len(up.attached) == 0      # within R but it was bonded before
    # literal reading: at the next update, still within R, it re-attaches with d0 = 1.05
    up2 = update(x, L, up.bonds, np.ones(len(up.bonds), bool), R, S, blocked=up.blocked)
    assert len(up2.attached) == 1 and np.isclose(up2.attached.d0[0], 1.05)


def test_after_leaving_variant_waits_until_the_pair_left_R():
    x = np.array([[0.0, 0.0], [1.05, 0.0], [0.5, 0.9]])
    b = bonds_of([(0, 1), (0, 2), (1, 2)], [1.0, np.hypot(0.5, 0.9), np.hypot(0.55, 0.9)])
    kw = dict(reattach="after_leaving")
    up = update(x, L, b, np.ones(3, bool), R, S, **kw)
    up2 = update(x, L, up.bonds, np.ones(2, bool), R, S, blocked=up.blocked, **kw)
    assert len(up2.attached) == 0                     # still within R: stays detached
    far = x.copy()
    far[1, 0] = 1.6                                   # leaves R
    b3 = up2.bonds.copy()
    b3.d0[:] = [np.hypot(0.5, 0.9), np.hypot(1.1, 0.9)]   # keep the others unstrained
    up3 = update(far, L, b3, np.ones(2, bool), R, S, blocked=up2.blocked, **kw)
    assert len(up3.blocked) == 0 and len(up3.attached) == 0
    up4 = update(x, L, up3.bonds, np.ones(2, bool), R, S, blocked=up3.blocked, **kw)
    assert len(up4.attached) == 1                     # back within R: attaches again


def test_periodic_image_attachment():
    # particles near the two ends of a period L = 4 attach through the seam (shift -1)
    x = np.array([[0.2, 0.0], [3.5, 0.1]])
    b = Bonds([], [], [], [])
    up = update(x, 4.0, b, np.zeros(0, bool), R, S)
    assert len(up.attached) == 1
    assert up.attached.shift[0] == -1
    assert np.isclose(up.attached.d0[0], np.hypot(3.5 - 4.0 - 0.2, 0.1))


def test_an_update_that_changes_nothing_keeps_the_bonds_and_finds_the_new_pairs_by_search(rng):
    """Nothing detaches, attaches or follows: the update hands back the same bond set (no
    copy). A pair that came within R is found among the bonds' keys by binary search, as
    np.isin finds it."""
    from ncdtruss import generate, initial_bonds, interaction_radius
    from ncdtruss.attach_detach import _sorted_isin

    sp = generate(8, 8, 0.5, seed=2)
    R = interaction_radius(1.1, 1, 1)
    b = initial_bonds(sp.positions, sp.period0, R)
    active = np.ones(len(b), bool)
    up = update(sp.positions, sp.period0, b, active, R, 0.01)
    assert not up.changed and up.bonds is b
    # one bond gone from the set: the update attaches it again (the same pair, d0 = d)
    drop = 17
    less = b.take(np.arange(len(b)) != drop)
    up = update(sp.positions, sp.period0, less, active[1:], R, 0.01)
    assert up.changed and len(up.attached) == 1 and up.bonds is not less
    assert (up.attached.i[0], up.attached.j[0], up.attached.shift[0]) == (b.i[drop], b.j[drop], b.shift[drop])
    keys = rng.integers(0, 50, 200)
    for table in (np.unique(rng.integers(0, 50, 20)), np.zeros(0, np.int64), np.array([49])):
        assert np.array_equal(_sorted_isin(keys, table), np.isin(keys, table))
