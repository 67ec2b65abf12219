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


def test_insert_many_stores_what_one_insert_per_pool_stores() -> None:
    """One conversion for every pool's records (the LLM tick's one record per UAV pool) or, with embeddings of
    several dimensions or one that does not fit float32, pool by pool: the same pools either way, the same
    refusal by name, and the lab's snapshot pools count every record once."""
    from skylane.lab.memory_state import EpisodeMemory

    rng = np.random.default_rng(3)
    batches = [
        {f"uav-{i}": [rec(rng.normal(size=22), f"{t}/{i}/{j}") for j in range(1 + i % 2)] for i in range(6)}
        for t in range(3)
    ]
    batches.append({"haps": [rec(rng.normal(size=10), "h")], "uav-0": [rec(rng.normal(size=22), "u")]})  # 2 dims
    one, many, written = InProcessMemory(), InProcessMemory(), EpisodeMemory()
    for b in batches:
        for pool, recs in b.items():
            one.insert(pool, recs)
        many.insert_many(b)
        written.insert_many(b)
    assert one._n == many._n == written._n and one._recs == many._recs == written._recs
    for pool, n in one._n.items():
        assert one._vecs[pool][:n].tobytes() == many._vecs[pool][:n].tobytes() == written._vecs[pool][:n].tobytes()
    assert written.written == {p: [r for b in batches for r in b.get(p, [])] for p in one._n}
    q = rng.normal(size=22)
    assert many.query_many([(f"uav-{i}", q, 3) for i in range(6)]) == one.query_many(
        [(f"uav-{i}", q, 3) for i in range(6)]
    )
    big = {"uav-1": [rec(rng.normal(size=22), "ok")], "uav-2": [rec([1e39] + [0.0] * 21, "too big")]}
    with pytest.raises(ValueError, match="pool 'uav-2': record 0's embedding does not fit float32"):
        many.insert_many(big)
    assert many._n["uav-1"] == one._n["uav-1"] + 1  # the pools before the refused one are stored, as before
