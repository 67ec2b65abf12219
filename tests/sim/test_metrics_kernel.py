"""The metrics' compiled reductions are numpy's sums, bit for bit (so the episode metrics did not move)."""

from __future__ import annotations

import numpy as np
import pytest

from skylane.schemas.nodes import HAPS, NO_NODE
from skylane.sim.kernels.metrics import node_changes, np_sum, tick_sums

LENGTHS = [*range(0, 140), 255, 256, 257, 511, 1000, 1025, 3001]


@pytest.mark.parametrize("scale", [1.0, 1e8, 1e-3])
def test_np_sum_is_numpys_sum(scale: float) -> None:
    rng = np.random.default_rng(1)
    for n in LENGTHS:
        x = rng.normal(size=(n, 4)) * scale * rng.uniform(0.1, 10, size=(n, 4))
        col = x[:, 1]  # strided, as the metrics' columns
        assert np_sum(np.ascontiguousarray(col)) == np.sum(col) == float(col.sum())
    assert str(np_sum(np.array([-0.0]))) == str(np.sum(np.array([-0.0])))  # the identity 0.0 first


def test_tick_sums_are_the_masked_numpy_sums() -> None:
    rng = np.random.default_rng(2)
    for n in LENGTHS[1:]:
        rewards = rng.normal(size=(n, 4)) * rng.uniform(0.1, 10, size=(n, 4))
        rate, wr = rng.uniform(0, 1e8, n), rng.uniform(0, 1e8, n)
        active, handover = rng.random(n) < 0.7, rng.random(n) < 0.3
        if n % 5 == 0:
            active[:] = True
        ret, ref = rng.normal(size=(n, 4)), None
        ref = ret + np.where(active[:, None], rewards, 0.0)
        got = tick_sums(rewards, active, rate, wr, handover, ret)
        want = (
            int(active.sum()),
            float(rewards[active, 0].sum()),
            float(rewards[active, 1].sum()),
            float(rate[active].sum()),
            float(wr[active].sum()),
            int((handover & active).sum()),
        )
        assert got == want
        assert np.array_equal(ret, ref)


def test_node_changes_counts_served_active_changes() -> None:
    prev = np.array([0, 1, HAPS, 2, NO_NODE, 0, HAPS], dtype=np.int64)
    now = np.array([0, HAPS, 1, 3, 1, NO_NODE, 2], dtype=np.int64)
    active = np.array([True, True, True, True, True, True, False])
    # UAV 1 BS → HAPS and 2 HAPS → BS (vertical), 3 BS → BS; 4 and 5 had/have no node; 6 is inactive
    assert node_changes(now, prev, active, NO_NODE, HAPS) == (3, 2)
