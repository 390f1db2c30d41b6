import os

import numpy as np
import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")

from ncdtruss import Config, generate, initial_bonds, interaction_radius  # noqa: E402


@pytest.fixture
def disordered():
    """A 6 x 6, lambda = 0.5 specimen with its initial bonds."""
    sp = generate(6, 6, 0.5, seed=3)
    return sp, initial_bonds(sp.positions, sp.period0, interaction_radius(1.1, 1, 1))


def small_config(**kw):
    cfg = Config()
    cfg.specimen.nx = kw.pop("nx", 6)
    cfg.specimen.ny = kw.pop("ny", 6)
    for key, val in kw.items():
        sec, k = key.split("__")
        setattr(getattr(cfg, sec), k, val)
    return cfg


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
