"""The agents' :class:`~skylane.cognition.memory.Memory` over the bus, served by the memory-store service.

Same semantics as :class:`~skylane.cognition.memory.InProcessMemory`: a query on a pool that holds
nothing yet answers no hits. Failures surface as :mod:`skylane.bus` errors (``NoResponder`` when no
memory-store runs, ``RequestTimeout``, ``RemoteError`` with the service's reason for bad input).
"""

from __future__ import annotations

from collections.abc import Iterator
from enum import Enum

import numpy as np

from skylane.bus import Bus, LiveSet, NoResponder
from skylane.schemas import (
    MemoryHit,
    MemoryInsert,
    MemoryInsertReply,
    MemoryPoolReply,
    MemoryPoolRequest,
    MemoryQuery,
    MemoryRecord,
    MemoryResult,
    keys,
)

from .memory import InProcessMemory, Memory

#: Records per insert request: bounds one message (~1 KiB per record) while keeping round trips few.
INSERT_CHUNK = 500


class BusMemory:
    """Memory pools held by the memory-store service. Thread-safe (one declared querier per op)."""

    def __init__(self, bus: Bus, timeout_s: float = 5.0) -> None:
        self.bus = bus
        self.timeout_s = timeout_s
        self._q = {
            op: bus.querier(keys.memory(op), timeout_s) for op in ("insert", "query", "count", "clear", "export")
        }
        # Only ask when a memory-store is alive: a query with no responder issued from inside another
        # query's handler (the agents' case) holds back that outer reply until its timeout (Zenoh 1.10).
        self._stores = LiveSet(bus, keys.alive_all("memory-store")).start()
        self._stores.wait_for(bool, 0.5)

    def _require_store(self) -> None:
        if not self._stores.snapshot():
            raise NoResponder("no memory-store service is alive")

    def insert(self, pool: str, records: list[MemoryRecord]) -> int:
        """Append records (bulk: sent in chunks of ``INSERT_CHUNK``); return the pool's size after the insert."""
        self._require_store()
        if not records:
            return self.count(pool)
        n = 0
        for i in range(0, len(records), INSERT_CHUNK):
            reply = self._q["insert"].request(
                MemoryInsert(pool=pool, records=records[i : i + INSERT_CHUNK]), MemoryInsertReply
            )
            n = reply.count
        return n

    def query(self, pool: str, embedding: list[float] | np.ndarray, k: int) -> list[MemoryHit]:
        """The k nearest records by Euclidean distance, nearest first (fewer if the pool is smaller)."""
        self._require_store()
        if k <= 0:
            raise ValueError(f"k must be ≥ 1, got {k}")
        emb = np.asarray(embedding, dtype=float).reshape(-1).tolist()
        req = MemoryQuery(pool=pool, embedding=emb, k=k, missing_ok=True)
        return self._q["query"].request(req, MemoryResult).hits

    def query_many(self, requests: list[tuple[str, list[float] | np.ndarray, int]]) -> list[list[MemoryHit]]:
        """Several (pool, embedding, k) queries in flight at once: one round trip instead of one each."""
        self._require_store()
        msgs = []
        for pool, embedding, k in requests:
            if k <= 0:
                raise ValueError(f"k must be ≥ 1, got {k}")
            emb = np.asarray(embedding, dtype=float).reshape(-1).tolist()
            msgs.append((keys.memory("query"), MemoryQuery(pool=pool, embedding=emb, k=k, missing_ok=True)))
        out = []
        for reply in self.bus.request_many(msgs, MemoryResult, self.timeout_s):
            if isinstance(reply, Exception):
                raise reply
            out.append(reply.hits)
        return out

    def insert_many(self, records: dict[str, list[MemoryRecord]]) -> None:
        """Records for several pools, all requests in flight at once."""
        self._require_store()
        msgs = [
            (keys.memory("insert"), MemoryInsert(pool=pool, records=recs[i : i + INSERT_CHUNK]))
            for pool, recs in records.items()
            for i in range(0, len(recs), INSERT_CHUNK)
        ]
        for reply in self.bus.request_many(msgs, MemoryInsertReply, self.timeout_s):
            if isinstance(reply, Exception):
                raise reply

    def count(self, pool: str) -> int:
        self._require_store()
        return self._q["count"].request(MemoryPoolRequest(pool=pool), MemoryPoolReply).count

    def clear(self, pool: str) -> None:
        self._require_store()
        self._q["clear"].request(MemoryPoolRequest(pool=pool), MemoryPoolReply)

    def export(self, pool: str, page: int = 1000) -> Iterator[MemoryRecord]:
        """Every record of a pool in insertion order, fetched ``page`` records per request."""
        offset = 0
        while True:
            reply = self._q["export"].request(MemoryPoolRequest(pool=pool, offset=offset, limit=page), MemoryPoolReply)
            recs = reply.records or []
            yield from recs
            offset += len(recs)
            if not recs or offset >= reply.count:
                return


class MemoryBackend(str, Enum):
    """Where an agent's memory pools live."""

    inprocess = "inprocess"  # this process only (fast sweeps; lost when it exits)
    bus = "bus"  # the memory-store service (durable, shared, accumulates across episodes)


def make_memory(bus: Bus, backend: MemoryBackend, timeout_s: float = 5.0) -> Memory:
    if backend is MemoryBackend.bus:
        return BusMemory(bus, timeout_s=timeout_s)
    return InProcessMemory()
