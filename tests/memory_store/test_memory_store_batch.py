"""Batched memory ops over real Zenoh sessions: one request per query_many / insert_many, per-item
errors of a query batch, all-or-nothing insert batches, and an IVF service restarted after kill -9."""

from __future__ import annotations

import time

import numpy as np
import pytest
from memstore_helpers import ServiceProcess

from skylane.bus import Bus, RemoteError
from skylane.cognition.memory_client import INSERT_CHUNK, BusMemory
from skylane.schemas import HealthQuery, HealthReport, MemoryRecord, keys
from skylane.schemas.memory import (
    MemoryInsertBatch,
    MemoryInsertBatchReply,
    MemoryQueryBatch,
    MemoryQueryItem,
    MemoryResultBatch,
)


def recs(n: int, dim: int, seed: int = 0, tag: str = "o") -> list[MemoryRecord]:
    rng = np.random.default_rng(seed)
    return [
        MemoryRecord(embedding=rng.random(dim).tolist(), observation=f"{tag}{i}", action="cruise", reward=[1.0])
        for i in range(n)
    ]


def health(bus: Bus, instance: str) -> dict:
    return bus.request(keys.health("memory-store", instance), HealthQuery(), HealthReport).detail


def test_query_many_and_insert_many_send_one_request_each(inproc, client_bus):
    mem = BusMemory(client_bus, timeout_s=5.0)
    pools = {f"uav-{i}": recs(40, 6, seed=i, tag=f"{i}-") for i in range(30)}  # 1200 records: 3 requests
    mem.insert_many(pools)
    assert [mem.count(p) for p in pools] == [40] * 30
    before = health(client_bus, "t1")["requests"]
    got = mem.query_many([(p, r[7].embedding, 3) for p, r in pools.items()] + [("uav-none", [0.0] * 6, 3)])
    mem.insert_many({"uav-0": recs(2, 6, tag="new"), "uav-1": recs(3, 6, tag="new")})
    after = health(client_bus, "t1")["requests"]
    assert after["query_batch"] - before["query_batch"] == 1 and after["query"] == before["query"]
    assert after["insert_batch"] - before["insert_batch"] == 1 and after["insert"] == before["insert"]
    assert before["insert_batch"] == -(-1200 // INSERT_CHUNK)  # big inserts are still chunked
    assert [hits[0].record.observation for hits in got[:-1]] == [f"{i}-7" for i in range(30)]
    assert got[-1] == []  # a pool not created yet: no hits
    assert mem.count("uav-0") == 42 and mem.count("uav-1") == 43


def test_inserts_ride_on_the_query_batch_and_are_seen_by_its_queries(inproc, client_bus):
    """An LLM tick stores the epochs it closed and retrieves in one request: the queries see the new records;
    a refused insert refuses the whole request (nothing stored, nothing answered)."""
    mem = BusMemory(client_bus, timeout_s=5.0)
    mem.insert_many({"uav-0": recs(10, 6, seed=1, tag="old")})
    fresh = {"uav-0": recs(1, 6, seed=9, tag="fresh"), "uav-5": recs(2, 6, seed=8, tag="new5")}
    before = health(client_bus, "t1")["requests"]
    got = mem.query_many(
        [("uav-0", fresh["uav-0"][0].embedding, 1), ("uav-5", fresh["uav-5"][1].embedding, 5)], inserts=fresh
    )
    after = health(client_bus, "t1")["requests"]
    assert after["query_batch"] - before["query_batch"] == 1 and after["insert_batch"] == before["insert_batch"]
    assert got[0][0].record.observation == "fresh0" and got[0][0].distance == 0.0
    assert [h.record.observation for h in got[1]][:1] == ["new51"] and len(got[1]) == 2
    assert mem.count("uav-0") == 11 and mem.count("uav-5") == 2
    with pytest.raises(RemoteError, match="dimension"):
        mem.query_many([("uav-0", [0.0] * 6, 1)], inserts={"uav-5": recs(1, 4, tag="bad"), "uav-6": recs(1, 6)})
    assert mem.count("uav-5") == 2 and mem.count("uav-6") == 0
    big = {"uav-7": recs(INSERT_CHUNK + 1, 6, seed=3)}  # too big to ride along: inserted first, then queried
    assert mem.query_many([("uav-7", big["uav-7"][-1].embedding, 1)], inserts=big)[0][0].distance == 0.0


def test_query_batch_answers_good_items_and_reports_bad_ones(inproc, client_bus):
    mem = BusMemory(client_bus)
    mem.insert("haps", recs(5, 4))
    items = [
        MemoryQueryItem(pool="haps", embedding=[0.1] * 4, k=2),
        MemoryQueryItem(pool="haps", embedding=[0.1] * 3, k=2),  # wrong dimension
        MemoryQueryItem(pool="ghost", embedding=[0.1] * 4, k=2),  # unknown, not missing_ok
    ]
    t0 = time.monotonic()
    reply = client_bus.request(keys.memory("query_batch"), MemoryQueryBatch(items=items), MemoryResultBatch, 10.0)
    # An item's error once kept the handler's query alive until a GC run: the reply came at the timeout.
    assert time.monotonic() - t0 < 3.0
    ok, dim, ghost = reply.results
    assert len(ok.hits) == 2 and ok.error is None
    assert dim.hits == [] and "dimension 4, got 3" in dim.error
    assert "unknown pool 'ghost'" in ghost.error
    with pytest.raises(RemoteError, match=r"item 1 \(pool 'haps'\): .*dimension 4, got 3"):
        mem.query_many([("haps", [0.1] * 4, 2), ("haps", [0.1] * 3, 2)])
    # A malformed item (built without client-side validation) refuses the whole request, naming it.
    bad = MemoryQueryItem.model_construct(pool="haps", embedding=[0.1] * 4, k=0, missing_ok=False)
    with pytest.raises(RemoteError, match="invalid_request") as err:
        client_bus.request(
            keys.memory("query_batch"), MemoryQueryBatch.model_construct(items=[items[0], bad]), MemoryResultBatch
        )
    assert "items.1.k" in str(err.value)


def test_insert_batch_is_all_or_nothing(inproc, client_bus):
    mem = BusMemory(client_bus)
    mem.insert("uav-0", recs(3, 4))
    batch = MemoryInsertBatch.model_validate(
        {"items": [{"pool": "uav-1", "records": recs(2, 4)}, {"pool": "uav-0", "records": recs(1, 5)}]}
    )
    with pytest.raises(RemoteError, match=r"bad_request: item 1 \(pool 'uav-0'\) holds embeddings of dimension 4"):
        client_bus.request(keys.memory("insert_batch"), batch, MemoryInsertBatchReply)
    assert mem.count("uav-1") == 0 and mem.count("uav-0") == 3
    batch.items[1].records = recs(1, 4)
    reply = client_bus.request(keys.memory("insert_batch"), batch, MemoryInsertBatchReply)
    assert [(c.pool, c.inserted, c.count) for c in reply.items] == [("uav-1", 2, 2), ("uav-0", 1, 4)]


def test_ivf_service_reuses_its_index_after_kill9(tmp_path, port, client_bus):
    env = {
        "SKYLANE_MEMORY_STORE_INDEX": "ivf",
        "SKYLANE_MEMORY_STORE_IVF_NLIST": "16",
        "SKYLANE_MEMORY_STORE_IVF_NPROBE": "16",  # every cell: exact answers, so the check below is strict
        "SKYLANE_MEMORY_STORE_IVF_TRAIN_RECORDS": "1000",
    }
    sp = ServiceProcess(tmp_path / "mem.sqlite3", port, extra_env=env)
    sp.start(client_bus)
    try:
        mem = BusMemory(client_bus, timeout_s=10.0)
        data = recs(1600, 8, seed=5)
        mem.insert_many({"uav-0": data[:1000]})  # two requests of 500: converted to IVF (and persisted) at 1000
        mem.insert_many({"uav-0": data[1000:]})  # committed; the file still covers 1000
        sp.kill9()
        sp.start(client_bus)
        opened = health(client_bus, f"test-{port}")["opened"]
        assert opened == {"uav-0": {"source": "file", "file_records": 1000, "tail_records": 600}}
        mem2 = BusMemory(client_bus, timeout_s=10.0)
        assert mem2.count("uav-0") == 1600
        got = mem2.query_many([("uav-0", data[i].embedding, 1) for i in (5, 999, 1000, 1599)])
        assert [h[0].record.observation for h in got] == ["o5", "o999", "o1000", "o1599"]
    finally:
        sp.stop()
