"""The agents' memory interface, and an in-process exact implementation.

Both tiers keep episodic pools of (o, a, R, o', c) records with an embedding φ(o) and retrieve the top-K
by Euclidean distance. The memory-store service serves the same interface over the bus
(:class:`skylane.cognition.memory_client.BusMemory`); :class:`InProcessMemory` is the same semantics
in one process, used when no memory-store runs (fast sweeps, unit tests).
"""

from __future__ import annotations

import threading
from typing import Protocol

import numpy as np
from pydantic import TypeAdapter

from skylane.schemas import MemoryHit, MemoryRecord

_HITS = TypeAdapter(list[MemoryHit])


def _embeddings(records: list[MemoryRecord]) -> np.ndarray:
    """(n, d) float32 of the records' embeddings; what float32 cannot hold becomes ±inf (the callers refuse
    it by name); ragged lengths raise ValueError."""
    with np.errstate(over="ignore"):
        return np.asarray([r.embedding for r in records], dtype=np.float32)


class Memory(Protocol):
    def insert(self, pool: str, records: list[MemoryRecord]) -> int:
        """Append records; return the pool's size after the insert."""
        ...

    def query(self, pool: str, embedding: list[float] | np.ndarray, k: int) -> list[MemoryHit]:
        """The k nearest records by Euclidean distance, nearest first (fewer if the pool is smaller)."""
        ...

    def query_many(
        self,
        requests: list[tuple[str, list[float] | np.ndarray, int]],
        inserts: dict[str, list[MemoryRecord]] | None = None,
    ) -> list[list[MemoryHit]]:
        """``query`` for each (pool, embedding, k), in order, after ``insert_many(inserts)``; the bus client
        sends it all at once."""
        ...

    def insert_many(self, records: dict[str, list[MemoryRecord]]) -> None:
        """``insert`` for each pool."""
        ...

    def count(self, pool: str) -> int: ...

    def clear(self, pool: str) -> None: ...


class InProcessMemory:
    """Exact top-K over a numpy matrix per pool. Thread-safe."""

    def __init__(self) -> None:
        self._vecs: dict[str, np.ndarray] = {}
        self._n: dict[str, int] = {}
        self._recs: dict[str, list[MemoryRecord]] = {}
        self._lock = threading.Lock()

    def insert(self, pool: str, records: list[MemoryRecord]) -> int:
        return self._insert(pool, records, None)

    def _insert(self, pool: str, records: list[MemoryRecord], new: np.ndarray | None) -> int:
        """Append ``records``, whose embeddings are ``new`` (len(records), d) float32 when the caller has
        converted them already (:meth:`insert_many`; all finite), else converted and checked here."""
        if not records:
            return self.count(pool)
        if new is None:
            new = _embeddings(records)
            if not np.isfinite(new).all():  # as the memory-store: what float32 cannot hold would break every query
                j = int(np.flatnonzero(~np.isfinite(new).all(axis=1))[0])
                raise ValueError(f"pool {pool!r}: record {j}'s embedding does not fit float32 (what the pool stores)")
        with self._lock:
            if pool in self._vecs and self._vecs[pool].shape[1] != new.shape[1]:
                raise ValueError(
                    f"pool {pool!r} holds embeddings of dimension {self._vecs[pool].shape[1]}, got {new.shape[1]}"
                )
            buf = self._vecs.get(pool)
            n = self._n.get(pool, 0)
            if buf is None or n + len(new) > len(buf):
                cap = max(1024, 2 * (n + len(new)))
                grown = np.empty((cap, new.shape[1]), dtype=np.float32)
                if buf is not None:
                    grown[:n] = buf[:n]
                buf = grown
            buf[n : n + len(new)] = new
            self._vecs[pool], self._n[pool] = buf, n + len(new)
            self._recs.setdefault(pool, []).extend(records)
            return self._n[pool]

    def query(self, pool: str, embedding: list[float] | np.ndarray, k: int) -> list[MemoryHit]:
        return self.query_many([(pool, embedding, k)])[0]

    def query_many(
        self,
        requests: list[tuple[str, list[float] | np.ndarray, int]],
        inserts: dict[str, list[MemoryRecord]] | None = None,
    ) -> list[list[MemoryHit]]:
        if inserts:
            self.insert_many(inserts)
        with self._lock:  # once for the whole batch: an LLM tick asks one query per UAV
            found = [self._query(pool, emb, k) for pool, emb, k in requests]
        # One validation of every hit of the batch (cheaper than a constructor per hit, and than one
        # validation per query; model_construct is slower still), cut back into the queries' lists.
        hits = _HITS.validate_python([h for q in found for h in q])
        out, a = [], 0
        for q in found:
            out.append(hits[a : a + len(q)])
            a += len(q)
        return out

    def _query(self, pool: str, embedding: list[float] | np.ndarray, k: int) -> list[dict]:
        """One query's hits, nearest first, as the fields of MemoryHit; the caller holds the lock."""
        if k <= 0:
            raise ValueError(f"k must be ≥ 1, got {k}")
        q = np.asarray(embedding, dtype=np.float32).reshape(-1)
        n = self._n.get(pool, 0)
        if n == 0:
            return []
        mat = self._vecs[pool][:n]
        if mat.shape[1] != q.shape[0]:
            raise ValueError(f"pool {pool!r} holds embeddings of dimension {mat.shape[1]}, got {q.shape[0]}")
        diff = mat - q
        d2 = np.einsum("ij,ij->i", diff, diff)
        kk = min(k, n)
        idx = d2.argpartition(kk - 1)[:kk] if kk < n else np.arange(n)
        sel = d2[idx]
        root = np.sqrt(np.maximum(sel, np.float32(0.0)))  # the float32 root, as the stored distance
        # nearest first, ties by insertion order: the (distance², index) pairs sorted (float32 values exactly)
        order = sorted(zip(sel.tolist(), idx.tolist(), root.tolist(), strict=True))
        recs = self._recs[pool]
        return [{"distance": d, "record": recs[i]} for _, i, d in order]

    def insert_many(self, records: dict[str, list[MemoryRecord]]) -> None:
        """``insert`` for each pool, with one float32 conversion for all of them (an LLM tick closes one epoch
        per UAV, one record in each UAV's pool) when their embeddings have one dimension and fit float32;
        otherwise pool by pool, which refuses what does not fit by name."""
        items = [(pool, recs) for pool, recs in records.items() if recs]
        mats: list[np.ndarray | None] = [None] * len(items)
        if len(items) > 1 and len({len(recs[0].embedding) for _, recs in items}) == 1:
            try:
                flat = _embeddings([r for _, recs in items for r in recs])
            except ValueError:  # embeddings of several lengths within a pool: refused pool by pool
                flat = None
            if flat is not None and np.isfinite(flat).all():
                ends = np.cumsum([len(recs) for _, recs in items]).tolist()
                mats = [flat[a:b] for a, b in zip([0, *ends[:-1]], ends, strict=True)]
        for (pool, recs), new in zip(items, mats, strict=True):
            self._insert(pool, recs, new)

    def count(self, pool: str) -> int:
        with self._lock:
            return self._n.get(pool, 0)

    def clear(self, pool: str) -> None:
        with self._lock:
            self._vecs.pop(pool, None)
            self._n.pop(pool, None)
            self._recs.pop(pool, None)
