"""The agents' :class:`~skylane.cognition.memory.Memory` over the bus, served by the memory-store service.

Same semantics as :class:`~skylane.cognition.memory.InProcessMemory`: a query on a pool that holds
nothing yet answers no hits. Failures surface as :mod:`skylane.bus` errors (``NoResponder`` when no
memory-store runs, ``RequestTimeout``, ``RemoteError`` with the service's reason for bad input).
"""

from __future__ import annotations

from collections.abc import Iterator
from enum import Enum

import numpy as np
from pydantic import TypeAdapter

from skylane.bus import Bus, LiveSet, NoResponder, RemoteError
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
from skylane.schemas.memory import (
    MAX_BATCH_ITEMS,
    MemoryInsertBatch,
    MemoryInsertBatchReply,
    MemoryInsertItem,
    MemoryQueryBatch,
    MemoryQueryItem,
    MemoryResultBatch,
)

from .memory import InProcessMemory, Memory

#: Records per insert request: bounds one message (~1 KiB per record) while keeping round trips few.
INSERT_CHUNK = 500
#: Seconds a deciding tier (uav-agent, haps-meta) waits for one memory request before it decides without
#: memories (counted: ActionBatch / HapsDirective ``memory_unavailable``, metrics.json ``memory_unavailable``).
#: The default of both services' ``memory_timeout_s`` (SKYLANE_UAV_AGENT_MEMORY_TIMEOUT_S,
#: SKYLANE_HAPS_META_MEMORY_TIMEOUT_S). An LLM tick's 30-pool batch takes far less (docs/memory.md).
DECISION_MEMORY_TIMEOUT_S = 0.5
_OPS = keys.MEMORY_OPS
_QUERY_ITEMS = TypeAdapter(list[MemoryQueryItem])
_INSERT_ITEMS = TypeAdapter(list[MemoryInsertItem])


class BusMemory:
    """Memory pools held by the memory-store service. Thread-safe (one declared querier per op)."""

    def __init__(self, bus: Bus, timeout_s: float = 5.0) -> None:
        self.bus = bus
        self.timeout_s = timeout_s
        self._q = {op: bus.querier(keys.memory(op), timeout_s) for op in _OPS}
        # Only ask when a memory-store is alive: with none, fail at once instead of asking the network. (That
        # a failed request inside another query's handler held the outer reply back until the outer timeout
        # was the bus's doing, fixed there: skylane.bus.session, Bus.queryable.)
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

    def query(
        self, pool: str, embedding: list[float] | np.ndarray, k: int, with_embeddings: bool = False
    ) -> list[MemoryHit]:
        """The k nearest records by Euclidean distance, nearest first (fewer if the pool is smaller).
        Their records carry no embedding unless ``with_embeddings`` (the agents never read it)."""
        self._require_store()
        if k <= 0:
            raise ValueError(f"k must be ≥ 1, got {k}")
        emb = np.asarray(embedding, dtype=float).reshape(-1).tolist()
        req = MemoryQuery(pool=pool, embedding=emb, k=k, missing_ok=True, with_embeddings=with_embeddings)
        return self._q["query"].request(req, MemoryResult).hits

    def query_many(
        self,
        requests: list[tuple[str, list[float] | np.ndarray, int]],
        inserts: dict[str, list[MemoryRecord]] | None = None,
    ) -> list[list[MemoryHit]]:
        """Several (pool, embedding, k) queries in ONE request (``MemoryQueryBatch``), answers in order
        (hits without embeddings, as :meth:`query`). ``inserts`` are stored first, in the same request
        when they fit one (``INSERT_CHUNK`` records, ``MAX_BATCH_ITEMS`` pools), else by :meth:`insert_many`
        before it.

        An item the store refuses (e.g. wrong dimension for its pool) raises its ``RemoteError``, as a single
        ``query`` would; a malformed item (bad pool name) is refused by the store as a whole request.
        """
        self._require_store()
        for _, _, k in requests:
            if k <= 0:
                raise ValueError(f"k must be ≥ 1, got {k}")
        embs = _as_lists([e for _, e, _ in requests])
        # one validation of all the items (cheaper than a constructor per item)
        items = _QUERY_ITEMS.validate_python(
            [
                {"pool": pool, "embedding": emb, "k": k, "missing_ok": True}
                for (pool, _, k), emb in zip(requests, embs, strict=True)
            ]
        )
        ins = {pool: recs for pool, recs in (inserts or {}).items() if recs}
        if ins and (not items or len(ins) > MAX_BATCH_ITEMS or sum(len(r) for r in ins.values()) > INSERT_CHUNK):
            self.insert_many(ins)
            ins = {}
        key = keys.memory("query_batch")
        out: list[list[MemoryHit]] = []
        for i in range(0, len(items), MAX_BATCH_ITEMS):
            first = _INSERT_ITEMS.validate_python([{"pool": p, "records": r} for p, r in ins.items()]) if i == 0 else []
            reply = self._q["query_batch"].request(
                MemoryQueryBatch(items=items[i : i + MAX_BATCH_ITEMS], inserts=first), MemoryResultBatch
            )
            for j, res in enumerate(reply.results, start=i):
                if res.error is not None:
                    raise RemoteError(key, "bad_request", f"item {j} (pool {res.pool!r}): {res.error}")
                out.append(res.hits)
        return out

    def insert_many(self, records: dict[str, list[MemoryRecord]]) -> None:
        """Records for several pools in ONE request (``MemoryInsertBatch``, one transaction in the store).

        More than ``INSERT_CHUNK`` records in all are sent as several such requests, one after the other
        (each its own transaction), so one message stays bounded.
        """
        self._require_store()
        for batch in _chunks(records, INSERT_CHUNK):
            self._q["insert_batch"].request(MemoryInsertBatch(items=batch), MemoryInsertBatchReply)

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


def _chunks(records: dict[str, list[MemoryRecord]], size: int) -> Iterator[list[MemoryInsertItem]]:
    """The pools' records as batches of at most ``size`` records (a pool may span two batches)."""
    batch: list[MemoryInsertItem] = []
    room = size
    for pool, recs in records.items():
        i = 0
        while i < len(recs):
            take = recs[i : i + room]
            batch.append(MemoryInsertItem(pool=pool, records=take))
            i, room = i + len(take), room - len(take)
            if room == 0 or len(batch) == MAX_BATCH_ITEMS:
                yield batch
                batch, room = [], size
    if batch:
        yield batch


class MemoryBackend(str, Enum):
    """Where an agent's memory pools live."""

    inprocess = "inprocess"  # this process only (fast sweeps; lost when it exits)
    bus = "bus"  # the memory-store service (durable, shared, accumulates across episodes)


def make_memory(bus: Bus, backend: MemoryBackend, timeout_s: float = 5.0) -> Memory:
    if backend is MemoryBackend.bus:
        return BusMemory(bus, timeout_s=timeout_s)
    return InProcessMemory()


def _as_lists(embeddings: list[list[float] | np.ndarray]) -> list[list[float]]:
    """Each embedding as a flat list of floats: one conversion when they have one length (a tick's UAVs), else
    one by one."""
    try:
        rows = np.asarray(embeddings, dtype=float)
    except ValueError:
        rows = None
    if rows is not None and rows.ndim == 2 and len(rows) == len(embeddings):
        return rows.tolist()
    return [np.asarray(e, dtype=float).reshape(-1).tolist() for e in embeddings]
