"""The memory-store service over real Zenoh sessions: BusMemory, error replies, kill -9 durability."""

from __future__ import annotations

import numpy as np
import pytest
from memstore_helpers import ServiceProcess

from skylane.bus import RemoteError
from skylane.cognition.memory_client import INSERT_CHUNK, BusMemory
from skylane.schemas import HealthQuery, HealthReport, MemoryQuery, MemoryRecord, MemoryResult, keys
from skylane.schemas.memory import MemoryQueryBatch, MemoryQueryItem, MemoryResultBatch


def recs(n: int, dim: int, seed: int = 0) -> list[MemoryRecord]:
    rng = np.random.default_rng(seed)
    return [
        MemoryRecord(embedding=rng.random(dim).tolist(), observation=f"o{i}", action="cruise", reward=[1.0, 0, 0, 0])
        for i in range(n)
    ]


def test_bus_memory_roundtrip_and_bulk_insert(inproc, client_bus):
    mem = BusMemory(client_bus, timeout_s=5.0)
    data = recs(INSERT_CHUNK * 2 + 7, 6)
    assert mem.query("uav-3", data[0].embedding, 5) == []  # first query of a fresh pool: no hits, no error
    assert mem.insert("uav-3", data) == len(data)
    hits = mem.query("uav-3", data[42].embedding, 3)
    assert hits[0].record.observation == "o42" and hits[0].distance == pytest.approx(0.0, abs=1e-6)
    assert mem.count("uav-3") == len(data)
    exported = list(mem.export("uav-3", page=300))
    assert [r.observation for r in exported] == [r.observation for r in data]
    mem.clear("uav-3")
    assert mem.count("uav-3") == 0


def test_bad_requests_get_error_replies_and_service_keeps_running(inproc, client_bus):
    mem = BusMemory(client_bus)
    mem.insert("haps", recs(3, 4))
    with pytest.raises(RemoteError, match="dimension 4, got 2"):
        mem.query("haps", [0.1, 0.2], 5)
    with pytest.raises(RemoteError, match="unknown pool 'ghost'"):
        client_bus.request(keys.memory("query"), MemoryQuery(pool="ghost", embedding=[0.0] * 4), MemoryResult)
    for k in (0, 100_000):  # built without client-side validation: the service must refuse it itself
        bad = MemoryQuery.model_construct(schema_version="1.0", pool="haps", embedding=[0.0] * 4, k=k, missing_ok=False)
        with pytest.raises(RemoteError, match="invalid_request") as err:
            client_bus.request(keys.memory("query"), bad, MemoryResult)
        assert "k" in str(err.value)
    with pytest.raises(RemoteError, match="dimension 4, got 9"):
        mem.insert("haps", recs(1, 9))
    assert mem.count("haps") == 3
    report = client_bus.request(keys.health("memory-store", "t1"), HealthQuery(), HealthReport)
    assert report.rejected >= 1 and report.detail["records"] == 3 and report.status.value == "ok"


def test_committed_records_survive_kill9(service_process: ServiceProcess, client_bus):
    mem = BusMemory(client_bus, timeout_s=5.0)
    data = recs(1200, 8, seed=3)
    assert mem.insert("uav-0", data) == 1200
    service_process.kill9()
    service_process.start(client_bus)
    mem2 = BusMemory(client_bus, timeout_s=5.0)
    assert mem2.count("uav-0") == 1200
    assert mem2.query("uav-0", data[1100].embedding, 1)[0].record.observation == "o1100"


def test_replies_built_without_validation_equal_validated_ones(inproc, client_bus):
    """The service builds MemoryResult / MemoryResultBatch with model_construct: each must be the message
    that validating its own content gives, and what the client decodes from the wire."""
    mem = BusMemory(client_bus, timeout_s=5.0)
    data = recs(300, 6, seed=5)
    mem.insert("uav-1", data)
    for with_emb in (False, True):
        req = MemoryQuery(pool="uav-1", embedding=data[7].embedding, k=5, with_embeddings=with_emb)
        reply = inproc._query(req, "")
        assert reply == MemoryResult.model_validate(reply.model_dump())
        assert reply == client_bus.request(keys.memory("query"), req, MemoryResult)
        assert reply.hits[0].record.observation == "o7" and len(reply.hits) == 5
        embs = [h.record.embedding for h in reply.hits]
        assert all(embs) if with_emb else not any(embs)
        if with_emb:
            assert embs[0] == np.float32(data[7].embedding).tolist()
    batch = MemoryQueryBatch(
        items=[
            MemoryQueryItem(pool="uav-1", embedding=data[3].embedding, k=2),
            MemoryQueryItem(pool="uav-1", embedding=[0.0] * 2, k=2),  # wrong dimension: its error
            MemoryQueryItem(pool="uav-9", embedding=data[3].embedding, k=2, missing_ok=True, with_embeddings=True),
        ]
    )
    reply = inproc._query_batch(batch, "")
    assert reply == MemoryResultBatch.model_validate(reply.model_dump())
    assert reply == client_bus.request(keys.memory("query_batch"), batch, MemoryResultBatch)
    assert reply.results[0].hits[0].record.observation == "o3" and reply.results[0].hits[0].record.embedding == []
    assert "dimension 6, got 2" in reply.results[1].error and reply.results[2].hits == []
