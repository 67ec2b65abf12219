"""The small compiled helpers of the tick are the numpy expressions they replace, bit for bit."""

from __future__ import annotations

import numpy as np

from skylane.sim.kernels.rewards import progress_normalised
from skylane.sim.kernels.safety import all_within, distances


def test_distances_are_numpys_norm() -> None:
    rng = np.random.default_rng(0)
    for n in (1, 3, 30, 1000):
        for scale in (1e-3, 1.0, 1e3, 1e6):
            a = rng.normal(size=(n, 3)) * scale * rng.uniform(0.01, 100, (n, 3))
            b = rng.normal(size=(n, 3)) * scale
            assert np.array_equal(distances(a, b), np.linalg.norm(a - b, axis=1))


def test_progress_is_numpys_clip() -> None:
    rng = np.random.default_rng(1)
    d = np.concatenate([rng.uniform(0, 3000, 500), [0.0, 1000.0, np.nan, np.inf]])
    length = np.concatenate([rng.uniform(5, 2000, 500), [1000.0, 1000.0, 1000.0, 1000.0]])
    np.testing.assert_array_equal(progress_normalised(d, length), np.clip(1.0 - d / length, 0.0, 1.0))


def test_all_within_is_the_range_check() -> None:
    rng = np.random.default_rng(2)
    for _ in range(200):
        a = rng.uniform(-10, 110, (int(rng.integers(1, 40)), 4))
        if rng.random() < 0.2:
            a[rng.integers(0, a.shape[0]), rng.integers(0, 4)] = np.nan
        assert all_within(a, 0.0, 100.0) == bool(((a >= 0.0) & (a <= 100.0)).all())
    assert all_within(np.full((3, 4), 50.0), 0.0, 100.0)
