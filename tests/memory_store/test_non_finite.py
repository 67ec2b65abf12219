"""What the index cannot hold is refused at insert, and no stored record can break a query (issue 18, fault 3).

A 1e39 embedding is finite in the request (float64 JSON) but overflows the float32 the index stores: it used
to be accepted and then broke every query of its pool that reached it (a hit at distance inf fails the
reply's validation; in the 'haps' pool haps-meta's decision never arrived).
"""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest

from skylane.bus import RemoteError
from skylane.cognition.memory import InProcessMemory
from skylane.cognition.memory_client import BusMemory
from skylane.memory_store.exact import SMALL_POOL
from skylane.memory_store.store import MemoryStore
from skylane.schemas import MemoryRecord

DIM = 6


def rec(vec, i: int = 0) -> MemoryRecord:
    return MemoryRecord(embedding=list(vec), observation=f"o{i}", action="idle", reward=[1.0])


def good(n: int, seed: int = 0) -> list[MemoryRecord]:
    rng = np.random.default_rng(seed)
    return [rec(rng.random(DIM), i) for i in range(n)]


def overflowing() -> MemoryRecord:
    return rec([1e39] + [0.0] * (DIM - 1), 999)


def test_the_store_refuses_an_embedding_float32_cannot_hold(tmp_path):
    store = MemoryStore(tmp_path / "m.db")
    try:
        store.insert("haps", good(3))
        with pytest.raises(ValueError, match=r"pool 'haps': record 1's embedding does not fit float32"):
            store.insert("haps", [good(1)[0], overflowing()])
        with pytest.raises(ValueError, match=r"item 1 \(pool 'uav-2'\): record 0's"):
            store.insert_many([("uav-1", good(2)), ("uav-2", [overflowing()])])
        assert store.count("haps") == 3 and store.count("uav-1") == 0  # all or nothing
        hits = store.query("haps", good(1)[0].embedding, 10)
        assert len(hits) == 3 and all(np.isfinite(h.distance) for h in hits)
        near_limit = rec([3e38] + [0.0] * (DIM - 1), 7)  # finite as float32: accepted and answered
        store.insert("haps", [near_limit])
        assert len(store.query("haps", [0.0] * DIM, 10)) == 4
    finally:
        store.close()


def test_inprocess_memory_refuses_it_too():
    mem = InProcessMemory()
    mem.insert("haps", good(2))
    with pytest.raises(ValueError, match="does not fit float32"):
        mem.insert("haps", [overflowing()])
    assert mem.count("haps") == 2 and len(mem.query("haps", [0.0] * DIM, 5)) == 2


def _plant(db: str, pool: str, vec: np.ndarray, payload: str) -> None:
    """Write a record straight into SQLite, as a store that did not check its inserts could have."""
    with sqlite3.connect(db) as c:
        (n,) = c.execute("SELECT n FROM pools WHERE name = ?", (pool,)).fetchone()
        c.execute(
            "INSERT INTO records (pool, seq, embedding, payload) VALUES (?, ?, ?, ?)",
            (pool, n, np.asarray(vec, dtype=np.float32).tobytes(), payload),
        )
        c.execute("UPDATE pools SET n = ? WHERE name = ?", (n + 1, pool))


@pytest.mark.parametrize("n_good", [3, 4 * SMALL_POOL])  # a pool answered by one exact pass, and a gridded one
def test_a_stored_non_finite_record_breaks_no_query(tmp_path, n_good):
    db = str(tmp_path / "m.db")
    data = good(n_good, seed=1)
    store = MemoryStore(db)
    store.insert("uav-0", data)
    payload = overflowing().model_dump_json(exclude={"embedding"})
    store.close()
    bad = np.full(DIM, np.inf, dtype=np.float32)
    bad[1] = -np.inf
    _plant(db, "uav-0", bad, payload)
    store = MemoryStore(db)
    try:
        store.insert("uav-0", good(2, seed=2))  # and records after it
        assert store.count("uav-0") == n_good + 3
        idx = store._pools["uav-0"].index
        if n_good > SMALL_POOL:
            assert idx._grid_ok and idx.outliers == 1  # the pool keeps its scan; the bad row is an outlier
        vecs = np.asarray([r.embedding for r in data + good(2, seed=2)], dtype=np.float32)
        for q in vecs[:5]:
            for k in (1, 5, 100):
                hits = store.query("uav-0", q, k)
                assert len(hits) == min(k, len(vecs))  # every finite record can be answered, never the bad one
                assert all(h.record.observation != "o999" and np.isfinite(h.distance) for h in hits)
                exact = np.sort(np.linalg.norm(vecs.astype(np.float64) - q.astype(np.float64), axis=1))[:k]
                assert [h.distance for h in hits] == pytest.approx(exact.tolist(), rel=1e-6, abs=1e-9)
        [res] = store.query_many([("uav-0", vecs[0], 100, False, True)])
        assert all(np.isfinite(h.record.embedding).all() for h in res)
    finally:
        store.close()


def test_over_the_bus_the_insert_is_refused_by_name_and_queries_go_on(inproc, client_bus):
    mem = BusMemory(client_bus)
    mem.insert("haps", good(3))
    with pytest.raises(RemoteError, match="does not fit float32") as err:
        mem.insert_many({"haps": [overflowing()]})
    assert err.value.code == "bad_request"
    with pytest.raises(RemoteError, match="does not fit float32"):
        mem.query_many([("haps", [0.0] * DIM, 5)], inserts={"haps": [overflowing()]})
    assert mem.count("haps") == 3
    assert len(mem.query_many([("haps", [0.0] * DIM, 10)])[0]) == 3
