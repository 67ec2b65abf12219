"""MemoryStore: exact top-K against a numpy reference, durability, bad input, the approximate index."""

from __future__ import annotations

import numpy as np
import pytest
from memstore_helpers import recall_at_k

from skylane.cognition.memory import InProcessMemory
from skylane.memory_store.store import IndexKind, IndexParams, MemoryStore, UnknownPool
from skylane.schemas import MemoryRecord


def recs(vecs: np.ndarray, tag: str = "r") -> list[MemoryRecord]:
    return [
        MemoryRecord(embedding=v.tolist(), observation=f"{tag}{i}", action="hold", reward=[float(i)])
        for i, v in enumerate(vecs)
    ]


def test_topk_matches_exact_reference(tmp_path):
    rng = np.random.default_rng(0)
    data = rng.normal(size=(2000, 16)).astype(np.float32)
    store, ref = MemoryStore(tmp_path / "m.db"), InProcessMemory()
    store.insert("uav-0", recs(data[:1500]))
    store.insert("uav-0", recs(data[1500:], tag="s"))
    ref.insert("uav-0", recs(data[:1500]))
    ref.insert("uav-0", recs(data[1500:], tag="s"))
    for q in rng.normal(size=(20, 16)):
        got, want = store.query("uav-0", q, 5), ref.query("uav-0", q, 5)
        assert [h.record.observation for h in got] == [h.record.observation for h in want]
        np.testing.assert_allclose([h.distance for h in got], [h.distance for h in want], rtol=1e-5)
        assert got[0].distance <= got[-1].distance
    store.close()


def test_fewer_records_than_k_and_pools_are_separate(tmp_path):
    store = MemoryStore(tmp_path / "m.db")
    store.insert("haps", recs(np.eye(3, dtype=np.float32)))
    store.insert("uav-1", recs(np.ones((2, 5), dtype=np.float32)))
    assert len(store.query("haps", [1, 0, 0], 10)) == 3
    assert store.query("haps", [1, 0, 0], 1)[0].record.observation == "r0"
    assert store.query("haps", [1, 0, 0], 1)[0].distance == pytest.approx(0.0)
    assert store.pools() == {"haps": 3, "uav-1": 2}
    store.close()


def test_reopen_rebuilds_index_from_sqlite(tmp_path):
    rng = np.random.default_rng(1)
    data = rng.normal(size=(300, 8)).astype(np.float32)
    s1 = MemoryStore(tmp_path / "m.db")
    s1.insert("haps", recs(data))
    before = s1.query("haps", data[7], 3)
    s1.close()
    s2 = MemoryStore(tmp_path / "m.db")
    assert s2.count("haps") == 300
    assert s2.query("haps", data[7], 3) == before
    n, page = s2.export("haps", offset=295, limit=100)
    assert n == 300 and [r.observation for r in page] == [f"r{i}" for i in range(295, 300)]
    np.testing.assert_allclose(page[0].embedding, data[295], rtol=1e-6)
    s2.close()


def test_bad_input_is_refused_with_a_clear_message(tmp_path):
    store = MemoryStore(tmp_path / "m.db")
    store.insert("uav-0", recs(np.zeros((2, 4), dtype=np.float32)))
    with pytest.raises(ValueError, match="dimension 4, got 3"):
        store.query("uav-0", [0, 0, 0], 5)
    with pytest.raises(ValueError, match="dimension 4, got 6"):
        store.insert("uav-0", recs(np.zeros((1, 6), dtype=np.float32)))
    with pytest.raises(UnknownPool, match="unknown pool 'nope'"):
        store.query("nope", [0, 0, 0, 0], 5)
    assert store.query("nope", [0, 0, 0, 0], 5, missing_ok=True) == []
    for k in (0, -1, 10_000):
        with pytest.raises(ValueError, match="k must be in"):
            store.query("uav-0", [0, 0, 0, 0], k)
    with pytest.raises(ValueError, match="pool name"):
        store.count("a/b")
    with pytest.raises(ValueError, match="non-finite"):
        store.query("uav-0", [0, 0, float("nan"), 0], 1)
    # A refused insert leaves the pool as it was.
    assert store.count("uav-0") == 2
    store.close()


def test_clear_drops_records_and_dimension(tmp_path):
    store = MemoryStore(tmp_path / "m.db")
    store.insert("uav-0", recs(np.zeros((3, 4), dtype=np.float32)))
    assert store.clear("uav-0") == 3
    assert store.count("uav-0") == 0 and store.clear("uav-0") == 0
    store.insert("uav-0", recs(np.zeros((1, 7), dtype=np.float32)))  # a fresh pool may take a new dimension
    store.close()
    assert MemoryStore(tmp_path / "m.db").count("uav-0") == 1


def test_hnsw_only_by_config_and_recall_is_high(tmp_path):
    rng = np.random.default_rng(2)
    data = rng.normal(size=(5000, 16)).astype(np.float32)
    exact = MemoryStore(":memory:")
    approx = MemoryStore(":memory:", IndexParams(kind=IndexKind.hnsw, hnsw_ef_search=128))
    for s in (exact, approx):
        s.insert("p", recs(data))
    qs = rng.normal(size=(50, 16))
    assert recall_at_k(exact, approx, "p", qs, 5) >= 0.9
