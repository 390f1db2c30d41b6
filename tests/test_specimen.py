"""Specimen generation and positions files."""
import numpy as np
import pytest

from ncdtruss import Config, InputError, generate, read_positions, run
from ncdtruss.specimen import write_positions


def test_generation_follows_the_cell_formula():
    sp = generate(5, 4, 0.7, seed=11, ax=2.0, ay=0.5)
    rng = np.random.default_rng(11)
    xi, eta = rng.random(20), rng.random(20)
    j, i = np.divmod(np.arange(20), 5)
    assert np.allclose(sp.positions[:, 0], (i + 0.5 + 0.7 * (xi - 0.5)) * 2.0)
    assert np.allclose(sp.positions[:, 1], (j + 0.5 + 0.7 * (eta - 0.5)) * 0.5)
    assert sp.period0 == 10.0
    assert list(sp.bottom) == [0, 1, 2, 3, 4] and list(sp.top) == [15, 16, 17, 18, 19]
    assert np.array_equal(generate(5, 4, 0.0, 1).positions, generate(5, 4, 0.0, 2).positions)


def test_positions_file_reproduces_the_run(tmp_path):
    sp = generate(6, 5, 0.6, seed=4)
    p = tmp_path / "pos.csv"
    write_positions(str(p), sp)
    shuffled = tmp_path / "shuffled.npz"
    perm = np.random.default_rng(0).permutation(sp.n)
    np.savez(shuffled, positions=sp.positions[perm])
    for path in (p, shuffled):
        back = read_positions(str(path))
        assert (back.nx, back.ny) == (6, 5)
        assert np.array_equal(back.positions, sp.positions)
    cfg = Config()
    cfg.specimen.nx, cfg.specimen.ny, cfg.specimen.disorder, cfg.specimen.seed = 6, 5, 0.6, 4
    a = run(cfg)
    cfg.specimen.positions = str(shuffled)
    b = run(cfg)
    assert np.array_equal(a["eps22"], b["eps22"])


def test_positions_file_errors(tmp_path):
    p = tmp_path / "two.csv"
    p.write_text("x,y\n0.5,0.5\n1.5,0.5\n0.6,0.4\n1.5,1.5\n")
    with pytest.raises(InputError, match=r"line 2 and line 4 are both in cell \(0, 0\)"):
        read_positions(str(p))
    p.write_text("x,z\n0.5,0.5\n")
    with pytest.raises(InputError, match="needs columns 'x' and 'y'"):
        read_positions(str(p))
    p.write_text("0.5,0.5\n1.5\n")
    with pytest.raises(InputError, match="line 2: expected columns x and y"):
        read_positions(str(p))
    p.write_text("0.5,0.5\n1.5,0.5\n0.5,1.5\n")
    with pytest.raises(InputError, match=r"cell \(1, 1\) is empty"):
        read_positions(str(p))
    with pytest.raises(InputError, match="no such file"):
        read_positions(str(tmp_path / "nope.csv"))
