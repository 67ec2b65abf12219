"""The store's LLM-tick paths (one conversion for an insert batch, a query's cache lookups in one call) answer
exactly as the item-by-item paths do."""

from __future__ import annotations

import numpy as np
import pytest

from skylane.cognition.memory_client import _as_lists
from skylane.memory_store.cache import RecordCache
from skylane.memory_store.store import MemoryStore
from skylane.schemas import MemoryRecord


def rec(v: list[float], tag: str) -> MemoryRecord:
    return MemoryRecord(embedding=v, observation=tag, action="cruise", reward=[0.0, 1.0, 0.0, 0.0])


def _batches(rng: np.random.Generator, n_pools: int, rounds: int) -> list[list[tuple[str, list[MemoryRecord]]]]:
    return [
        [(f"uav-{p}", [rec(rng.normal(size=6).tolist(), f"{p}-{t}")]) for p in range(n_pools)] for t in range(rounds)
    ]


def test_one_batch_for_many_pools_equals_one_insert_per_pool(tmp_path) -> None:
    rng = np.random.default_rng(7)
    batches = _batches(rng, 40, 12)  # past the small-pool re-rank: the gridded scan too
    queries = [(f"uav-{p}", rng.normal(size=6).astype(np.float32), 5, False, with_emb) for p in range(40)
               for with_emb in (False, True)]  # fmt: skip
    a, b = MemoryStore(tmp_path / "a.sqlite"), MemoryStore(tmp_path / "b.sqlite")
    try:
        for batch in batches:
            assert a.insert_many(batch) == [b.insert(p, r) for p, r in batch]
        got, want = a.query_many(queries), [b.query(p, q, k, m, e) for p, q, k, m, e in queries]
        assert got == want
        assert [a.export(f"uav-{p}") for p in range(40)] == [b.export(f"uav-{p}") for p in range(40)]
    finally:
        a.close()
        b.close()


def test_a_batch_of_several_dimensions_or_a_bad_item_goes_item_by_item(tmp_path) -> None:
    store = MemoryStore(tmp_path / "m.sqlite")
    try:
        # pools of different dimensions in one batch are fine (each pool has one)
        assert store.insert_many([("p2", [rec([0.0, 1.0], "a")]), ("p3", [rec([0.0, 1.0, 2.0], "b")])]) == [1, 1]
        # a value that does not fit float32 is still refused by name, and nothing of the batch is written
        with pytest.raises(ValueError, match=r"item 1 \(pool 'p3'\): record 0's embedding does not fit float32"):
            store.insert_many([("p2", [rec([1.0, 1.0], "c")]), ("p3", [rec([1e39, 0.0, 0.0], "d")])])
        with pytest.raises(ValueError, match="pool name 'bad pool'"):
            store.insert_many([("p2", [rec([1.0, 1.0], "e")]), ("bad pool", [rec([1.0, 1.0], "f")])])
        assert store.count("p2") == 1 and store.count("p3") == 1
    finally:
        store.close()


def test_get_many_counts_and_orders_like_get() -> None:
    one, many = RecordCache(3), RecordCache(3)
    for c in (one, many):
        for s in range(4):
            c.put(("p", s), rec([float(s)], f"r{s}"))  # seq 0 is evicted
    want = {s: one.get(("p", s)) for s in (3, 0, 1)}
    assert many.get_many("p", [3, 0, 1]) == want
    assert (one.hits, one.misses) == (many.hits, many.misses) == (2, 1)
    many.put(("p", 9), rec([9.0], "r9"))  # evicts the least recently used: seq 2 (1 and 3 were read)
    assert many.get_many("p", [2, 1, 3])[2] is None


def test_embeddings_as_lists_one_conversion_or_one_by_one() -> None:
    rows = np.arange(6, dtype=np.float32).reshape(2, 3)
    assert _as_lists(list(rows)) == [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]]
    assert _as_lists([[1.0, 2.0], np.array([[3.0]])]) == [[1.0, 2.0], [3.0]]
    assert _as_lists([]) == []
