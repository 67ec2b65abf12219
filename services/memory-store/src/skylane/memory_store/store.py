"""Durable episodic memory: the store façade over records in SQLite and one vector index per pool kept in step.

* :mod:`.records`: SQLite (WAL) is the source of truth: a record exists once its insert transaction has
  committed; position ``i`` in a pool's index is the record with ``seq = i`` in that pool, so a hit maps back
  to its record by (pool, seq).
* :mod:`.indexes`: the per-pool index (exact by default, :class:`~skylane.memory_store.exact.ExactIndex`;
  IVF or HNSW only when asked for), derived state, appended to after every committed insert. The exact index
  is rebuilt from SQLite at open.
* :mod:`.index_files`: the approximate indexes persisted beside the SQLite file (``<db>.index/<pool>.faiss``)
  on close, on :meth:`MemoryStore.checkpoint`, and every ``checkpoint_records`` inserts; at open a persisted
  index is loaded and the records SQLite holds beyond it (a kill -9 after inserts) are appended; a file that
  does not match SQLite is rebuilt and logged.
* :mod:`.cache`: hits are decoded once, a bounded LRU of each hit record's content per (pool, seq).
* :mod:`.db_lock`: one store per database file (:class:`StoreInUse` for a second one).
"""

from __future__ import annotations

import functools
import logging
import math
import re
import threading
from collections.abc import Iterable
from pathlib import Path
from typing import TextIO

import faiss
import numpy as np
from pydantic import TypeAdapter

from skylane.schemas import MemoryEntry, MemoryHit, MemoryRecord

from . import index_files
from .cache import RecordCache
from .db_lock import StoreInUse, hold_exclusive
from .exact import ExactIndex, distances, warm_up
from .index_files import index_file
from .indexes import IndexKind, IndexParams, PoolIndex, add, build, configure, is_approximate
from .records import RecordDb, payload_row

__all__ = ["MAX_K", "IndexKind", "IndexParams", "MemoryStore", "StoreInUse", "UnknownPool"]

log = logging.getLogger("skylane.memory_store")

_HITS = TypeAdapter(list[MemoryHit])
_HITS_MANY = TypeAdapter(list[list[MemoryHit]])
_POOL = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
MAX_K = 100
#: The largest magnitude an embedding component may have: what float32 (the index's dtype) holds.
_F32_MAX = float(np.finfo(np.float32).max)


class UnknownPool(ValueError):
    pass


class MemoryStore:
    """Pools of :class:`MemoryRecord` with top-K Euclidean retrieval. Thread-safe.

    ``path`` is a SQLite file (``":memory:"`` for a throwaway store, which persists no index either).
    ``opened`` says, per pool, how its index was obtained at open (``source`` = ``file`` / ``rebuilt``,
    ``file_records``, ``tail_records``): the service reports it in its health detail.
    """

    def __init__(self, path: str | Path, params: IndexParams | None = None) -> None:
        self.path = str(path)
        self.params = params or IndexParams()
        self.index_dir: Path | None = None
        self._held: TextIO | None = None
        if self.path != ":memory:":
            Path(self.path).parent.mkdir(parents=True, exist_ok=True)
            self.index_dir = Path(self.path + ".index")
            self._held = hold_exclusive(self.path)  # before any read: another store's state is not ours
        self._records: RecordDb | None = None
        try:
            self._records = RecordDb(self.path)
            warm_up()  # numba's kernels compiled or loaded now (once a process), not in the first query
            self._lock = threading.RLock()
            self._pools: dict[str, PoolIndex] = {}
            self._cache = RecordCache(self.params.cache_records)
            self._closed = False
            self.opened: dict[str, dict] = {}
            self._open_pools()
        except BaseException:  # a store that did not open holds nothing: the file stays free for the next
            if self._records is not None:
                self._records.close()
            self._release()
            raise

    @property
    def _db(self):
        """The SQLite connection (for tests and benchmarks that inspect the database)."""
        return self._records.db

    # --- lifecycle ---------------------------------------------------------------------------
    def close(self) -> None:
        """Persist the approximate indexes, then close SQLite. Idempotent."""
        with self._lock:
            if self._closed:
                return
            try:
                self.checkpoint()
            finally:
                self._closed = True
                self._records.close()
                self._release()

    def _release(self) -> None:
        """Give up the file's lock (the kernel does the same when the process dies)."""
        if self._held is not None:
            self._held.close()
            self._held = None

    def checkpoint(self) -> list[str]:
        """Write every approximate index that has records its file lacks; return those pools."""
        with self._lock:
            done = [name for name, p in self._pools.items() if self._persist(name, p)]
            return done

    def _open_pools(self) -> None:
        """Every pool's index at open: the persisted file plus the tail SQLite holds beyond it, or a rebuild."""
        with self._lock:
            pools = self._records.pools()
            loaded = {name: self._load_persisted(name, dim, n) for name, dim, n in pools}
            # the pools rebuilt from SQLite: their vectors in one scan of the table
            rebuild = self._records.all_vectors({name: (dim, n) for name, dim, n in pools if loaded[name] is None})
            for name, dim, n in pools:
                p = loaded[name]
                if p is None:
                    p = PoolIndex(build(self.params, dim, rebuild.pop(name)), dim)
                    self.opened[name] = {"source": "rebuilt", "file_records": 0, "tail_records": n}
                else:
                    tail = n - p.index.ntotal
                    if tail:
                        add(self.params, p, self._records.vectors(name, dim, p.index.ntotal, n))
                    self.opened[name] = {"source": "file", "file_records": p.persisted, "tail_records": tail}
                self._pools[name] = p
                self._persist(name, p)  # a rebuilt approximate index is slow to build: keep it for next time
                log.info("pool loaded", extra={"pool": name, "count": n, "dim": dim, **self.opened[name]})

    def _persist(self, pool: str, p: PoolIndex) -> bool:
        """Write ``pool``'s approximate index when its file covers fewer records than it holds."""
        path = index_file(self.index_dir, pool)
        n = p.index.ntotal
        if path is None or not is_approximate(p.index) or n == p.persisted:
            return False
        header = {
            **index_files.identity(self.params, p.dim),
            "count": n,
            "fingerprint": self._records.fingerprint(pool, n),
        }
        nbytes = index_files.write(path, header, p.index)
        p.persisted = n
        log.info("index persisted", extra={"pool": pool, "count": n, "bytes": nbytes})
        return True

    def _load_persisted(self, pool: str, dim: int, n: int) -> PoolIndex | None:
        """``pool``'s persisted index when there is one that matches SQLite's ``n`` records, else None."""
        path = index_file(self.index_dir, pool)
        if path is None or self.params.kind is IndexKind.flat or not path.exists():
            return None
        try:
            want = index_files.identity(self.params, dim)
            idx, count = index_files.read(path, want, n, lambda c: self._records.fingerprint(pool, c))
        except Exception as exc:  # unreadable or stale: SQLite has everything, rebuild from it
            why = {"pool": pool, "file": str(path), "why": repr(exc)}
            log.warning("persisted index not used; rebuilding", extra=why)
            return None
        configure(self.params, idx)
        return PoolIndex(idx, dim, persisted=count)

    # --- operations --------------------------------------------------------------------------
    def pools(self) -> dict[str, int]:
        with self._lock:
            return {name: p.index.ntotal for name, p in self._pools.items()}

    def index_kinds(self) -> dict[str, str]:
        """Pool → the index it uses now (``ExactIndex``, ``IndexIVFFlat``, ``IndexHNSWFlat``)."""
        with self._lock:
            return {name: type(p.index).__name__ for name, p in self._pools.items()}

    def cache_stats(self) -> dict[str, int]:
        with self._lock:
            return self._cache.stats()

    def count(self, pool: str) -> int:
        _check_pool(pool)
        with self._lock:
            p = self._pools.get(pool)
            return 0 if p is None else p.index.ntotal

    def insert(self, pool: str, records: list[MemoryRecord]) -> int:
        """Append ``records`` in one transaction; return the pool's size after it."""
        return self.insert_many([(pool, records)])[0]

    def insert_many(self, batch: Iterable[tuple[str, list[MemoryRecord]]]) -> list[int]:
        """Append records to several pools in ONE transaction: all of them or none.

        Every item is checked (pool name, one dimension per pool, within the batch too) before anything
        is written, so a bad item refuses the whole batch with a ``ValueError`` naming it. Returns each
        item's pool size after the batch, in order.
        """
        items = [(pool, records) for pool, records in batch]

        def where(i: int, pool: str) -> str:  # only for an error message
            return f"item {i} (pool {pool!r})" if len(items) > 1 else f"pool {pool!r}"

        prepared = _prepared_at_once(items)
        if prepared is None:  # checked item by item
            prepared = []
            for i, (pool, records) in enumerate(items):
                _check_pool(pool)
                if records:
                    with np.errstate(over="ignore"):  # an overflow is refused just below, by name
                        vecs = np.asarray([r.embedding for r in records], dtype=np.float32)
                else:
                    vecs = None
                if vecs is not None and vecs.ndim != 2:
                    raise ValueError(f"{where(i, pool)}: every embedding of one insert must have the same dimension")
                if vecs is not None and not np.isfinite(vecs).all():
                    # finite in the request (float64 JSON) but not as the float32 the index holds: such a vector
                    # is at distance inf from every query and would break the pool's answers
                    j = int(np.flatnonzero(~np.isfinite(vecs).all(axis=1))[0])
                    raise ValueError(
                        f"{where(i, pool)}: record {j}'s embedding does not fit float32 (|x| ≤ {_F32_MAX:.4g}, "
                        "what the index stores): normalise φ(o)"
                    )
                prepared.append((i, pool, records, vecs))
        with self._lock:
            batch_dims: dict[str, int] = {}  # the batch's pools: dimension, size after the batch
            size: dict[str, int] = {}
            rows, spans = [], []  # spans: (pool, first seq, vectors, records) to apply after the commit
            for i, pool, records, vecs in prepared:
                if vecs is None:
                    continue
                dim = vecs.shape[1]
                known = batch_dims.get(pool)
                if known is None:
                    p = self._pools.get(pool)
                    known = batch_dims[pool] = dim if p is None else p.dim
                    size[pool] = 0 if p is None else p.index.ntotal
                if known != dim:
                    raise ValueError(f"{where(i, pool)} holds embeddings of dimension {known}, got {dim}")
                n0 = size[pool]
                rows += [payload_row(pool, n0 + j, vecs[j], r) for j, r in enumerate(records)]
                spans.append((pool, n0, vecs, records))
                size[pool] = n0 + len(records)
            if rows:
                self._records.commit(rows, {pool: (batch_dims[pool], size[pool]) for pool in size})
            for pool, n0, vecs, records in spans:
                p = self._pools.get(pool)
                if p is None:
                    p = self._pools[pool] = PoolIndex(build(self.params, vecs.shape[1], vecs[:0]), vecs.shape[1])
                add(self.params, p, vecs)
                self._cache.put_inserted(pool, n0, records)
            if self.params.kind is not IndexKind.flat:  # a flat store holds no approximate index
                for pool in size:
                    p = self._pools[pool]
                    if is_approximate(p.index) and (
                        p.persisted == 0  # just converted to IVF: keep the training
                        or 0 < self.params.checkpoint_records <= p.index.ntotal - p.persisted
                    ):
                        self._persist(pool, p)
            return [size[pool] if pool in size else self.count(pool) for _, pool, *_ in prepared]

    def query(
        self,
        pool: str,
        embedding: list[float] | np.ndarray,
        k: int,
        missing_ok: bool = False,
        with_embeddings: bool = False,
    ) -> list[MemoryHit]:
        """The ``k`` nearest records by Euclidean distance, nearest first (fewer if the pool is smaller).
        A hit's record has no embedding unless ``with_embeddings`` (then: the stored float32 vector)."""
        q = np.asarray(embedding, dtype=np.float32).reshape(1, -1)
        with self._lock:
            found = self._query(pool, q, bool(np.isfinite(q).all()), k, missing_ok, with_embeddings)
        return _HITS.validate_python(found) if found else []

    def _query(
        self, pool: str, q: np.ndarray, finite: bool, k: int, missing_ok: bool, with_embeddings: bool
    ) -> list[dict]:
        """``query`` of the float32 row ``q`` (shape (1, d)), under the lock; ``finite``: q holds no NaN/inf.
        The hits as the dicts a :class:`MemoryHit` validates from (the caller validates a batch's at once)."""
        _check_pool(pool)
        if not 1 <= k <= MAX_K:
            raise ValueError(f"k must be in 1..{MAX_K}, got {k}")
        if not finite:
            raise ValueError("embedding holds a non-finite value")
        p = self._pools.get(pool)
        if p is None:
            if missing_ok:
                return []
            raise UnknownPool(f"unknown pool {pool!r} (known: {sorted(self._pools)[:20]})")
        if q.shape[1] != p.dim:
            raise ValueError(f"pool {pool!r} holds embeddings of dimension {p.dim}, got {q.shape[1]}")
        if p.index.ntotal == 0:
            return []
        idx = p.index
        if isinstance(idx, ExactIndex):  # numba, no OpenMP
            seqs, dist = idx.search(q, k)
        else:
            faiss.omp_set_num_threads(self.params.search_threads)
            _, ids = idx.search(q, min(k, idx.ntotal))
            found = ids[0][ids[0] >= 0]
            # Exact distances from the stored float32 vectors, ranked as the exact index ranks them
            # (an approximate index gives its own approximation of the distances)
            dist = distances(idx.reconstruct_batch(found), q)
            order = np.lexsort((found, dist))
            seqs, dist = found[order], dist[order]
        seq_list, dist_list = seqs.tolist(), dist.tolist()
        # sum() is non-finite iff a distance is (k finite float64 distances of float32 vectors cannot overflow)
        if not math.isfinite(sum(dist_list)):
            # a record stored before inserts were checked (non-finite float32): never anyone's neighbour
            keep = np.isfinite(dist)
            seqs, dist = seqs[keep], dist[keep]
            seq_list, dist_list = seqs.tolist(), dist.tolist()
        hits = self._hits(pool, seq_list, dist_list)
        if with_embeddings:
            vecs = idx.vectors[seqs] if isinstance(idx, ExactIndex) else idx.reconstruct_batch(seqs)
            for h, v in zip(hits, vecs.tolist(), strict=True):
                h["record"] = h["record"].model_copy(update={"embedding": v})
        return hits

    def query_many(
        self, requests: Iterable[tuple[str, list[float] | np.ndarray, int, bool, bool]]
    ) -> list[list[MemoryHit] | ValueError]:
        """``query`` for each (pool, embedding, k, missing_ok, with_embeddings), in order. An item the store
        refuses (unknown pool, wrong dimension, bad K) is its ``ValueError`` in the answer; the others are
        answered."""
        requests = list(requests)
        # One float32 conversion and one finiteness check for the batch (an LLM tick: 30 rows of one
        # dimension); rows of different lengths (or that do not convert) go one by one, inside the item's try
        try:
            qs = np.asarray([r[1] for r in requests], dtype=np.float32)
        except (ValueError, TypeError):
            qs = None
        if qs is not None and qs.ndim == 2:
            finite = np.isfinite(qs).all(axis=1).tolist()
        else:
            qs = None
        out: list[list[dict] | ValueError] = []
        with self._lock:  # one acquisition for the batch: the items do not interleave with inserts
            for i, (pool, embedding, k, missing_ok, with_embeddings) in enumerate(requests):
                try:
                    if qs is None:
                        q = np.asarray(embedding, dtype=np.float32).reshape(1, -1)
                        ok = bool(np.isfinite(q).all())
                    else:
                        q, ok = qs[i : i + 1], finite[i]
                    out.append(self._query(pool, q, ok, k, missing_ok, with_embeddings))
                except ValueError as exc:
                    # Without its traceback: that chain of frames reaches the bus handler's zenoh Query (via
                    # a cycle through ``out``), which then lived until a GC run, and the requester's get
                    # returned only at its timeout (measured: 5 s for a batch with one refused item).
                    out.append(exc.with_traceback(None))
        # One validation of every hit of the batch, cheaper than one per query or a constructor per hit (and
        # constructors are faster than model_construct for models this small, pydantic 2.14); the cached
        # entries in them pass as they are
        try:
            found = iter(_HITS_MANY.validate_python([a for a in out if not isinstance(a, ValueError)]))
        except ValueError:  # a query's hits refused (none should be): each query answered on its own
            return [a if isinstance(a, ValueError) else _validated(a) for a in out]
        return [a if isinstance(a, ValueError) else next(found) for a in out]

    def _hits(self, pool: str, seqs: list[int], dist: list[float]) -> list[dict]:
        """The hits of ``seqs`` (nearest first) at distances ``dist`` as MemoryHit dicts, their records from
        the cache or SQLite."""
        if not seqs:
            return []
        recs = self._cache.get_many(pool, seqs)
        missing = [seq for seq, r in recs.items() if r is None]
        if missing:
            for seq, payload in self._records.payloads(pool, missing):
                recs[seq] = rec = MemoryEntry.model_validate_json(payload)  # the payload has no embedding
                self._cache.put((pool, seq), rec)
        return [{"distance": d, "record": recs[s]} for s, d in zip(seqs, dist, strict=True)]

    def export(self, pool: str, offset: int = 0, limit: int = 1000) -> tuple[int, list[MemoryRecord]]:
        """(pool size, records[offset : offset + limit]) in insertion order."""
        _check_pool(pool)
        with self._lock:
            if pool not in self._pools:
                raise UnknownPool(f"unknown pool {pool!r} (known: {sorted(self._pools)[:20]})")
            return self._pools[pool].index.ntotal, self._records.export(pool, offset, limit)

    def clear(self, pool: str) -> int:
        """Drop a pool (its records, index, index file and cached records); return how many records it held."""
        _check_pool(pool)
        with self._lock:
            # The file goes first: a crash after it but before the commit costs a rebuild, never a stale index.
            path = index_file(self.index_dir, pool)
            if path is not None:
                path.unlink(missing_ok=True)
            p = self._pools.pop(pool, None)
            self.opened.pop(pool, None)
            self._cache.drop_pool(pool)
            self._records.clear(pool)
            return 0 if p is None else p.index.ntotal


def _validated(hits: list[dict]) -> list[MemoryHit] | ValueError:
    try:
        return _HITS.validate_python(hits)
    except ValueError as exc:
        return exc.with_traceback(None)


def _prepared_at_once(items: list[tuple[str, list[MemoryRecord]]]) -> list[tuple] | None:
    """``insert_many``'s checked items (index, pool, records, float32 vectors or None) from ONE conversion of
    every embedding of the batch (an LLM tick: one record for each of hundreds of pools), or None when the
    batch is not that simple (embeddings of several dimensions, a value that does not fit float32, a bad pool
    name): then the items are checked one by one, and a bad one is refused by name."""
    try:
        for pool, _ in items:
            _check_pool(pool)
        with np.errstate(over="ignore"):
            vecs = np.asarray([r.embedding for _, records in items for r in records], dtype=np.float32)
    except (ValueError, TypeError):
        return None
    if vecs.ndim != 2 or not np.isfinite(vecs).all():
        return None
    out, n0 = [], 0
    for i, (pool, records) in enumerate(items):
        n = len(records)
        out.append((i, pool, records, vecs[n0 : n0 + n] if n else None))
        n0 += n
    return out


@functools.lru_cache(maxsize=4096)  # a valid name is checked once (a refusal raises: never cached)
def _check_pool(pool: str) -> None:
    if not _POOL.match(pool):
        raise ValueError(f"pool name {pool!r} must match {_POOL.pattern}")
