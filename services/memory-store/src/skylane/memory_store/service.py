"""The memory-store service process: settings and bus wiring around :class:`MemoryStore`.

Queryables (``skylane.schemas.keys.memory(op)``): ``insert`` (MemoryInsert → MemoryInsertReply),
``query`` (MemoryQuery → MemoryResult), ``count`` / ``clear`` / ``export`` (MemoryPoolRequest →
MemoryPoolReply). Bad input (wrong dimension, unknown pool, k out of range, invalid payload) gets an
error reply that says what is wrong and is counted; the service keeps running.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path

from pydantic import Field
from pydantic_settings import SettingsConfigDict

from skylane.bus import Bus
from skylane.runtime import Service, ServiceSettings, run_service
from skylane.schemas import (
    MemoryInsert,
    MemoryInsertReply,
    MemoryPoolReply,
    MemoryPoolRequest,
    MemoryQuery,
    MemoryResult,
    keys,
)

from .store import IndexKind, IndexParams, MemoryStore

log = logging.getLogger("skylane.memory_store")


class MemoryStoreSettings(ServiceSettings):
    model_config = SettingsConfigDict(env_prefix="SKYLANE_MEMORY_STORE_", extra="forbid", env_nested_delimiter="__")

    db_path: Path = Field(
        default=Path("runs/memory/memory.sqlite3"),
        description="SQLite file holding every pool (':memory:' for a throwaway store). Pools persist across episodes.",
    )
    index: IndexKind = Field(default=IndexKind.flat, description="flat = exact top-K (default); hnsw = approximate.")
    hnsw_m: int = Field(default=32, ge=4, le=128)
    hnsw_ef_search: int = Field(default=64, ge=8, le=4096)
    search_threads: int = Field(default=1, ge=1, le=64, description="FAISS OpenMP threads (process-wide).")


class MemoryStoreService(Service):
    name = "memory-store"

    def __init__(self, bus: Bus, settings: MemoryStoreSettings) -> None:
        super().__init__(bus, settings)
        self.cfg = settings
        self.store: MemoryStore | None = None
        self._counts = {"insert": 0, "query": 0, "count": 0, "clear": 0, "export": 0}
        self._lock = threading.Lock()

    def on_start(self) -> None:
        params = IndexParams(
            kind=self.cfg.index,
            hnsw_m=self.cfg.hnsw_m,
            hnsw_ef_search=self.cfg.hnsw_ef_search,
            search_threads=self.cfg.search_threads,
        )
        self.store = MemoryStore(self.cfg.db_path, params)
        log.info("memory store open", extra={"db_path": str(self.cfg.db_path), "pools": self.store.pools()})
        b = self.bus
        b.queryable(keys.memory("insert"), MemoryInsert, self._insert)
        b.queryable(keys.memory("query"), MemoryQuery, self._query)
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

    def _query(self, req: MemoryQuery, _key: str) -> MemoryResult:
        hits = self._tick("query").query(req.pool, req.embedding, req.k, missing_ok=req.missing_ok)
        return MemoryResult(pool=req.pool, hits=hits)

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
        pools = self.store.pools() if self.store is not None else {}
        return {"requests": ops, "pools": len(pools), "records": sum(pools.values()), "index": self.cfg.index.value}


def main(argv: list[str] | None = None) -> int:
    return run_service(MemoryStoreService, MemoryStoreSettings, argv)
