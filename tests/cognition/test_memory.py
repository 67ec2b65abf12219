"""InProcessMemory: exact Euclidean top-K, nearest first, ties by insertion order, across many pools at once."""

from __future__ import annotations

import numpy as np
import pytest

from skylane.cognition.memory import InProcessMemory
from skylane.schemas import MemoryRecord


def rec(v, tag: str) -> MemoryRecord:
    return MemoryRecord(embedding=list(v), observation=tag, action="cruise", reward=[0.0, 1.0, 0.0, 0.0])


def test_query_many_is_the_exact_top_k_of_each_pool() -> None:
    rng = np.random.default_rng(2)
    mem = InProcessMemory()
    pools = {f"uav-{i}": rng.normal(size=(30, 8)) for i in range(4)}
    mem.insert_many({p: [rec(v, f"{p}/{j}") for j, v in enumerate(m)] for p, m in pools.items()})
    queries = [(p, rng.normal(size=8), k) for p, k in zip(pools, (1, 5, 30, 50), strict=True)]
    got = mem.query_many([*queries, ("uav-absent", rng.normal(size=8), 3)])
    assert got[-1] == []
    for (pool, q, k), hits in zip(queries, got[:-1], strict=True):
        d = np.linalg.norm(pools[pool].astype(np.float32) - q.astype(np.float32), axis=1)
        want = np.argsort(d, kind="stable")[: min(k, 30)]
        assert [h.record.observation for h in hits] == [f"{pool}/{j}" for j in want]
        np.testing.assert_allclose([h.distance for h in hits], d[want], rtol=1e-5)
        assert hits == mem.query(pool, q, k)


def test_equal_distances_come_in_insertion_order_and_bad_requests_are_refused() -> None:
    mem = InProcessMemory()
    mem.insert("p", [rec([1.0, 0.0], "a"), rec([0.0, 1.0], "b"), rec([-1.0, 0.0], "c"), rec([5.0, 5.0], "d")])
    assert [h.record.observation for h in mem.query("p", [0.0, 0.0], 3)] == ["a", "b", "c"]
    assert [h.record.observation for h in mem.query("p", [0.0, 0.0], 2)] == ["a", "b"]
    assert mem.query("p", [1.0, 0.0], 1)[0].distance == 0.0
    with pytest.raises(ValueError, match="k must be"):
        mem.query_many([("p", [0.0, 0.0], 1), ("p", [0.0, 0.0], 0)])
    with pytest.raises(ValueError, match="dimension"):
        mem.query("p", [0.0, 0.0, 0.0], 1)
