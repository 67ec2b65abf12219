"""The memory-store service process: settings and bus wiring around :class:`MemoryStore`.

Queryables (``skylane.schemas.keys.memory(op)``): ``insert`` (MemoryInsert → MemoryInsertReply),
``query`` (MemoryQuery → MemoryResult), ``query_batch`` (MemoryQueryBatch → MemoryResultBatch: one
reply for many pools; an item the store refuses carries its error, the others are answered),
``insert_batch`` (MemoryInsertBatch → MemoryInsertBatchReply: one SQLite transaction for all its pools,
refused whole if any item is bad), ``count`` / ``clear`` / ``export`` (MemoryPoolRequest →
MemoryPoolReply). Bad input (wrong dimension, unknown pool, k out of range, invalid payload) gets an
error reply that says what is wrong and is counted; the service keeps running.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path

from pydantic import Field, TypeAdapter
from pydantic_settings import SettingsConfigDict

from skylane.bus import Bus
from skylane.runtime import ConfigError, Service, ServiceSettings, run_service
from skylane.schemas import (
    MemoryInsert,
    MemoryInsertReply,
    MemoryPoolReply,
    MemoryPoolRequest,
    MemoryQuery,
    MemoryResult,
    keys,
)
from skylane.schemas.memory import (
    MemoryInsertBatch,
    MemoryInsertBatchReply,
    MemoryInsertCount,
    MemoryQueryBatch,
    MemoryResultBatch,
    MemoryResultItem,
)

from .store import IndexKind, IndexParams, MemoryStore, StoreInUse

log = logging.getLogger("skylane.memory_store")
_RESULT_ITEMS = TypeAdapter(list[MemoryResultItem])


class MemoryStoreSettings(ServiceSettings):
    model_config = SettingsConfigDict(env_prefix="SKYLANE_MEMORY_STORE_", extra="forbid", env_nested_delimiter="__")

    db_path: Path = Field(
        default=Path("runs/memory/memory.sqlite3"),
        description="SQLite file holding every pool (':memory:' for a throwaway store). Pools persist across "
        "episodes. One store per file: a second one on the same file refuses to start (the launcher gives each "
        "stack its own file; skylane up / episode run --data-dir).",
    )
    index: IndexKind = Field(
        default=IndexKind.flat,
        description="flat = exact top-K (default); ivf / hnsw = approximate (persisted beside the SQLite file).",
    )
    hnsw_m: int = Field(default=IndexParams.hnsw_m, ge=4, le=128, description="HNSW graph degree.")
    hnsw_ef_search: int = Field(default=IndexParams.hnsw_ef_search, ge=8, le=4096, description="HNSW search breadth.")
    ivf_nlist: int = Field(default=IndexParams.ivf_nlist, ge=1, le=65536, description="IVF cells (k-means centroids).")
    ivf_nprobe: int = Field(default=IndexParams.ivf_nprobe, ge=1, le=65536, description="IVF cells scanned per query.")
    ivf_train_records: int = Field(
        default=IndexParams.ivf_train_records, ge=1, description="IVF: a pool stays exact below this many records."
    )
    cache_records: int = Field(
        default=IndexParams.cache_records, ge=0, description="Decoded records kept in memory (LRU, all pools)."
    )
    checkpoint_records: int = Field(
        default=IndexParams.checkpoint_records,
        ge=0,
        description="Persist an approximate index after this many records beyond its file (0: on stop only).",
    )
    search_threads: int = Field(default=1, ge=1, le=64, description="FAISS OpenMP threads (process-wide).")


class MemoryStoreService(Service):
    name = "memory-store"

    def __init__(self, bus: Bus, settings: MemoryStoreSettings) -> None:
        super().__init__(bus, settings)
        self.cfg = settings
        self.store: MemoryStore | None = None
        self._counts = dict.fromkeys(("insert", "insert_batch", "query", "query_batch", "count", "clear", "export"), 0)
        self._lock = threading.Lock()

    def on_start(self) -> None:
        c = self.cfg
        params = IndexParams(
            kind=c.index,
            hnsw_m=c.hnsw_m,
            hnsw_ef_search=c.hnsw_ef_search,
            ivf_nlist=c.ivf_nlist,
            ivf_nprobe=c.ivf_nprobe,
            ivf_train_records=c.ivf_train_records,
            search_threads=c.search_threads,
            cache_records=c.cache_records,
            checkpoint_records=c.checkpoint_records,
        )
        try:
            self.store = MemoryStore(self.cfg.db_path, params)
        except StoreInUse as exc:  # another stack's store has the file: stop at start, saying what to set
            raise ConfigError(str(exc)) from None
        log.info("memory store open", extra={"db_path": str(self.cfg.db_path), "pools": self.store.pools()})
        b = self.bus
        b.queryable(keys.memory("insert"), MemoryInsert, self._insert)
        b.queryable(keys.memory("query"), MemoryQuery, self._query)
        b.queryable(keys.memory("insert_batch"), MemoryInsertBatch, self._insert_batch)
        b.queryable(keys.memory("query_batch"), MemoryQueryBatch, self._query_batch)
        b.queryable(keys.memory("count"), MemoryPoolRequest, self._count)
        b.queryable(keys.memory("clear"), MemoryPoolRequest, self._clear)
        b.queryable(keys.memory("export"), MemoryPoolRequest, self._export)

    def on_stop(self) -> None:
        if self.store is not None:
            self.store.close()

    def _tick(self, op: str) -> MemoryStore:
        with self._lock:
            self._counts[op] += 1
        if self.store is None or self.stopping:
            raise ValueError("memory-store is not serving (starting or stopping)")
        return self.store

    def _insert(self, req: MemoryInsert, _key: str) -> MemoryInsertReply:
        n = self._tick("insert").insert(req.pool, req.records)
        return MemoryInsertReply(pool=req.pool, inserted=len(req.records), count=n)

    # Replies are built validated: for these small models pydantic's validating constructor is faster than
    # model_construct (pydantic 2.14), and hits that are already models pass through as they are.
    def _query(self, req: MemoryQuery, _key: str) -> MemoryResult:
        hits = self._tick("query").query(req.pool, req.embedding, req.k, req.missing_ok, req.with_embeddings)
        return MemoryResult(pool=req.pool, hits=hits)

    def _insert_batch(self, req: MemoryInsertBatch, _key: str) -> MemoryInsertBatchReply:
        counts = self._tick("insert_batch").insert_many((it.pool, it.records) for it in req.items)
        return MemoryInsertBatchReply(
            items=[
                MemoryInsertCount(pool=it.pool, inserted=len(it.records), count=n)
                for it, n in zip(req.items, counts, strict=True)
            ]
        )

    def _query_batch(self, req: MemoryQueryBatch, _key: str) -> MemoryResultBatch:
        store = self._tick("query_batch")
        if req.inserts:  # first, so the queries see them (the paper's order: store the epoch, then retrieve)
            store.insert_many((it.pool, it.records) for it in req.inserts)
        answers = store.query_many((q.pool, q.embedding, q.k, q.missing_ok, q.with_embeddings) for q in req.items)
        # one validation of the reply's items (cheaper than a constructor per item)
        results = _RESULT_ITEMS.validate_python(
            [
                {"pool": q.pool, "hits": [], "error": str(a)}
                if isinstance(a, Exception)
                else {"pool": q.pool, "hits": a}
                for q, a in zip(req.items, answers, strict=True)
            ]
        )
        return MemoryResultBatch(results=results)

    def _count(self, req: MemoryPoolRequest, _key: str) -> MemoryPoolReply:
        return MemoryPoolReply(pool=req.pool, count=self._tick("count").count(req.pool))

    def _clear(self, req: MemoryPoolRequest, _key: str) -> MemoryPoolReply:
        return MemoryPoolReply(pool=req.pool, count=self._tick("clear").clear(req.pool))

    def _export(self, req: MemoryPoolRequest, _key: str) -> MemoryPoolReply:
        n, recs = self._tick("export").export(req.pool, req.offset, req.limit)
        return MemoryPoolReply(pool=req.pool, count=n, records=recs)

    def health_detail(self) -> dict:
        with self._lock:
            ops = dict(self._counts)
        store = self.store
        pools = store.pools() if store is not None else {}
        return {
            "requests": ops,
            "pools": len(pools),
            "records": sum(pools.values()),
            "index": self.cfg.index.value,
            # how each pool's index came up at start (persisted file + appended tail, or rebuilt)
            "opened": dict(store.opened) if store is not None else {},
            "cache": store.cache_stats() if store is not None else {},
        }


def main(argv: list[str] | None = None) -> int:
    return run_service(MemoryStoreService, MemoryStoreSettings, argv)
