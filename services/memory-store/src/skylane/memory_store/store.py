"""Durable episodic memory: records in SQLite (WAL), one FAISS index per pool kept in step.

SQLite is the source of truth: a record exists once its insert transaction has committed (WAL with
``synchronous=NORMAL`` survives a kill -9 of the process). The FAISS indexes are derived state, rebuilt
from SQLite when the store opens and appended to after every committed insert. Position ``i`` in a pool's
index is the record with ``seq = i`` in that pool, so a hit maps back to its row by primary key.

Exact search (``IndexFlatL2``) is the default; HNSW is used only when asked for (``index="hnsw"``),
with its recall measured by ``bench/memory.py``.
"""

from __future__ import annotations

import json
import logging
import re
import sqlite3
import threading
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import faiss
import numpy as np

from skylane.schemas import MemoryHit, MemoryRecord

log = logging.getLogger("skylane.memory_store")

_POOL = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
MAX_K = 100

_SCHEMA = """
CREATE TABLE IF NOT EXISTS pools (name TEXT PRIMARY KEY, dim INTEGER NOT NULL, n INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS records (
    pool TEXT NOT NULL, seq INTEGER NOT NULL, embedding BLOB NOT NULL, payload TEXT NOT NULL,
    PRIMARY KEY (pool, seq)
) WITHOUT ROWID;
"""


class IndexKind(str, Enum):
    flat = "flat"  # exact Euclidean top-K
    hnsw = "hnsw"  # approximate; only by explicit config


@dataclass(frozen=True)
class IndexParams:
    kind: IndexKind = IndexKind.flat
    hnsw_m: int = 32
    hnsw_ef_search: int = 64
    hnsw_ef_construction: int = 80
    search_threads: int = 1
    """FAISS OpenMP threads. One query at a time gains nothing from more, and OpenMP spin-waiting on a
    busy 2-core machine made queries many times slower. Applied on every call:
    ``omp_set_num_threads`` only affects the calling thread, and queries arrive on the bus's threads."""


class UnknownPool(ValueError):
    pass


class MemoryStore:
    """Pools of :class:`MemoryRecord` with top-K Euclidean retrieval. Thread-safe.

    ``path`` is a SQLite file (``":memory:"`` for a throwaway store).
    """

    def __init__(self, path: str | Path, params: IndexParams | None = None) -> None:
        self.path = str(path)
        self.params = params or IndexParams()
        if self.path != ":memory:":
            Path(self.path).parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.executescript(_SCHEMA)
        self._lock = threading.RLock()
        self._index: dict[str, faiss.Index] = {}
        self._dim: dict[str, int] = {}
        self._rebuild()

    # --- lifecycle ---------------------------------------------------------------------------
    def close(self) -> None:
        with self._lock:
            self._db.close()

    def _new_index(self, dim: int) -> faiss.Index:
        p = self.params
        if p.kind is IndexKind.hnsw:
            idx = faiss.IndexHNSWFlat(dim, p.hnsw_m)
            idx.hnsw.efSearch = p.hnsw_ef_search
            idx.hnsw.efConstruction = p.hnsw_ef_construction
            return idx
        return faiss.IndexFlatL2(dim)

    def _rebuild(self) -> None:
        """Derive every pool's index from SQLite (at open: the committed records, nothing else)."""
        with self._lock:
            for name, dim, _n in self._db.execute("SELECT name, dim, n FROM pools").fetchall():
                idx = self._new_index(dim)
                cur = self._db.execute("SELECT embedding FROM records WHERE pool = ? ORDER BY seq", (name,))
                while rows := cur.fetchmany(65536):
                    idx.add(np.frombuffer(b"".join(r[0] for r in rows), dtype=np.float32).reshape(-1, dim))
                self._index[name], self._dim[name] = idx, dim
                log.info("pool loaded", extra={"pool": name, "count": idx.ntotal, "dim": dim})

    # --- operations --------------------------------------------------------------------------
    def pools(self) -> dict[str, int]:
        with self._lock:
            return {name: idx.ntotal for name, idx in self._index.items()}

    def count(self, pool: str) -> int:
        _check_pool(pool)
        with self._lock:
            idx = self._index.get(pool)
            return 0 if idx is None else idx.ntotal

    def insert(self, pool: str, records: list[MemoryRecord]) -> int:
        """Append ``records`` in one transaction; return the pool's size after it."""
        _check_pool(pool)
        if not records:
            return self.count(pool)
        vecs = np.asarray([r.embedding for r in records], dtype=np.float32)
        if vecs.ndim != 2:
            raise ValueError("every embedding of one insert must have the same dimension")
        dim = vecs.shape[1]
        payloads = [r.model_dump_json(exclude={"embedding"}) for r in records]
        with self._lock:
            known = self._dim.get(pool)
            if known is not None and known != dim:
                raise ValueError(f"pool {pool!r} holds embeddings of dimension {known}, got {dim}")
            idx = self._index.get(pool) or self._new_index(dim)
            n0 = idx.ntotal
            rows = [(pool, n0 + i, vecs[i].tobytes(), payloads[i]) for i in range(len(records))]
            db = self._db
            db.execute("BEGIN IMMEDIATE")
            try:
                db.executemany("INSERT INTO records (pool, seq, embedding, payload) VALUES (?, ?, ?, ?)", rows)
                db.execute(
                    "INSERT INTO pools (name, dim, n) VALUES (?, ?, ?) ON CONFLICT(name) DO UPDATE SET n = excluded.n",
                    (pool, dim, n0 + len(rows)),
                )
                db.execute("COMMIT")
            except BaseException:
                db.execute("ROLLBACK")
                raise
            faiss.omp_set_num_threads(self.params.search_threads)
            idx.add(vecs)
            self._index[pool], self._dim[pool] = idx, dim
            return idx.ntotal

    def query(
        self, pool: str, embedding: list[float] | np.ndarray, k: int, missing_ok: bool = False
    ) -> list[MemoryHit]:
        """The ``k`` nearest records by Euclidean distance, nearest first (fewer if the pool is smaller)."""
        _check_pool(pool)
        if not 1 <= k <= MAX_K:
            raise ValueError(f"k must be in 1..{MAX_K}, got {k}")
        q = np.asarray(embedding, dtype=np.float32).reshape(1, -1)
        if not np.isfinite(q).all():
            raise ValueError("embedding holds a non-finite value")
        with self._lock:
            idx = self._index.get(pool)
            if idx is None:
                if missing_ok:
                    return []
                raise UnknownPool(f"unknown pool {pool!r} (known: {sorted(self._index)[:20]})")
            if q.shape[1] != self._dim[pool]:
                raise ValueError(f"pool {pool!r} holds embeddings of dimension {self._dim[pool]}, got {q.shape[1]}")
            if idx.ntotal == 0:
                return []
            faiss.omp_set_num_threads(self.params.search_threads)
            d2, ids = idx.search(q, min(k, idx.ntotal))
            found = [(float(d), int(i)) for d, i in zip(d2[0], ids[0], strict=True) if i >= 0]
            return self._hits(pool, q[0], found)

    def _hits(self, pool: str, q: np.ndarray, found: list[tuple[float, int]]) -> list[MemoryHit]:
        if not found:
            return []
        seqs = [i for _, i in found]
        marks = ",".join("?" * len(seqs))
        rows = self._db.execute(
            f"SELECT seq, embedding, payload FROM records WHERE pool = ? AND seq IN ({marks})", (pool, *seqs)
        ).fetchall()
        by_seq = {seq: (emb, payload) for seq, emb, payload in rows}
        hits = []
        for _, seq in found:
            emb, payload = by_seq[seq]
            vec = np.frombuffer(emb, dtype=np.float32)
            # Exact distance from the stored vector (FAISS returns squared float32 distances).
            dist = float(np.linalg.norm(vec - q))
            rec = MemoryRecord.model_validate({**json.loads(payload), "embedding": vec.tolist()})
            hits.append((dist, seq, rec))
        hits.sort(key=lambda h: (h[0], h[1]))  # nearest first; ties by insertion order
        return [MemoryHit(distance=d, record=r) for d, _, r in hits]

    def export(self, pool: str, offset: int = 0, limit: int = 1000) -> tuple[int, list[MemoryRecord]]:
        """(pool size, records[offset : offset + limit]) in insertion order."""
        _check_pool(pool)
        with self._lock:
            if pool not in self._index:
                raise UnknownPool(f"unknown pool {pool!r} (known: {sorted(self._index)[:20]})")
            rows = self._db.execute(
                "SELECT embedding, payload FROM records WHERE pool = ? AND seq >= ? ORDER BY seq LIMIT ?",
                (pool, offset, limit),
            ).fetchall()
            n = self._index[pool].ntotal
        recs = [
            MemoryRecord.model_validate({**json.loads(p), "embedding": np.frombuffer(e, dtype=np.float32).tolist()})
            for e, p in rows
        ]
        return n, recs

    def clear(self, pool: str) -> int:
        """Drop a pool (its records and index); return how many records it held. Unknown pools: 0."""
        _check_pool(pool)
        with self._lock:
            idx = self._index.pop(pool, None)
            self._dim.pop(pool, None)
            db = self._db
            db.execute("BEGIN IMMEDIATE")
            try:
                db.execute("DELETE FROM records WHERE pool = ?", (pool,))
                db.execute("DELETE FROM pools WHERE name = ?", (pool,))
                db.execute("COMMIT")
            except BaseException:
                db.execute("ROLLBACK")
                raise
            return 0 if idx is None else idx.ntotal


def _check_pool(pool: str) -> None:
    if not _POOL.match(pool):
        raise ValueError(f"pool name {pool!r} must match {_POOL.pattern}")
