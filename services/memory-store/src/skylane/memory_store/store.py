"""Durable episodic memory: records in SQLite (WAL), one FAISS index per pool kept in step.

SQLite is the source of truth: a record exists once its insert transaction has committed (WAL with
``synchronous=NORMAL`` survives a kill -9 of the process). The FAISS indexes are derived state, appended to
after every committed insert. Position ``i`` in a pool's index is the record with ``seq = i`` in that pool,
so a hit maps back to its record by (pool, seq).

Exact search (:class:`~skylane.memory_store.exact.ExactIndex`: an 8-bit integer scan for candidates, an
exact re-rank of every candidate the scan's error bound cannot rule out) is the default, and its index is
rebuilt from SQLite at open. The approximate indexes are used only when asked for (``index="ivf"`` or ``"hnsw"``, recall
measured by ``bench/memory.py``); because they are slow to build (HNSW: minutes at 1M), they are persisted
beside the SQLite file (``<db>.index/<pool>.faiss``) on close, on :meth:`MemoryStore.checkpoint`, and every
``checkpoint_records`` inserts. At open a persisted index is loaded and the records SQLite holds beyond it
(a kill -9 after inserts) are appended; a file that does not match SQLite is rebuilt and logged.

One store per database file: a store holds an exclusive lock on ``<db>.lock`` (``flock``, released by the
kernel when the process dies, kill -9 included) for as long as it is open, and a second store on the same
file refuses to open (:class:`StoreInUse`, naming the file and the holder). Its indexes and sequence numbers
live in its own memory, so a second writer would collide on (pool, seq) and leave each store's index
missing the other's records.

Hits are decoded once: a bounded LRU cache holds each hit record's content (:class:`MemoryEntry`, no
embedding: the index holds the vectors) per (pool, seq), filled from the records an insert already holds and
lazily from SQLite on a miss.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import os
import re
import socket
import sqlite3
import threading
from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import TextIO

import faiss
import numpy as np
from pydantic import TypeAdapter

from skylane.schemas import MemoryEntry, MemoryHit, MemoryRecord

from .exact import ExactIndex, distances, warm_up

log = logging.getLogger("skylane.memory_store")

_HITS = TypeAdapter(list[MemoryHit])
_EMBEDDING = {"embedding"}  # what a record's payload column leaves out (the embedding has its own)
_POOL = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
MAX_K = 100
#: Version of the persisted index file layout (a JSON header line, then the FAISS serialization).
_FILE_FORMAT = 1
#: The largest magnitude an embedding component may have: what float32 (the index's dtype) holds.
_F32_MAX = float(np.finfo(np.float32).max)

_SCHEMA = """
CREATE TABLE IF NOT EXISTS pools (name TEXT PRIMARY KEY, dim INTEGER NOT NULL, n INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS records (
    pool TEXT NOT NULL, seq INTEGER NOT NULL, embedding BLOB NOT NULL, payload TEXT NOT NULL,
    PRIMARY KEY (pool, seq)
) WITHOUT ROWID;
"""


class IndexKind(str, Enum):
    flat = "flat"  # exact Euclidean top-K (the default; ExactIndex)
    ivf = "ivf"  # IVF-Flat, approximate; only by explicit config; pools below ivf_train_records stay flat
    hnsw = "hnsw"  # HNSW, approximate; only by explicit config


@dataclass(frozen=True)
class IndexParams:
    kind: IndexKind = IndexKind.flat
    hnsw_m: int = 32
    hnsw_ef_search: int = 64
    hnsw_ef_construction: int = 80
    ivf_nlist: int = 1024
    """IVF: number of cells (k-means centroids) a pool's vectors are partitioned into."""
    ivf_nprobe: int = 96
    """IVF: cells scanned per query. A query costs ~nlist + N·nprobe/nlist distance computations;
    recall rises with it (1.0 at nprobe = nlist). Chosen by measuring recall@5 at 1M (docs/memory.md)."""
    ivf_train_records: int = 65_536
    """IVF: a pool stays exact (flat) until it holds this many records, then k-means is trained once on its
    first ``ivf_train_records`` vectors (64 per cell at nlist 1024; FAISS wants ≥ 39) and it becomes IVF."""
    search_threads: int = 1
    """FAISS OpenMP threads. One query at a time gains nothing from more, and OpenMP spin-waiting on a
    busy 2-core machine made queries many times slower. Applied on every call:
    ``omp_set_num_threads`` only affects the calling thread, and queries arrive on the bus's threads."""
    cache_records: int = 200_000
    """Records kept in memory (LRU over all pools; ~2 KB each at dimension 22 with short texts, so ~400 MB
    at the default: 30 UAV pools of ~6.6k records each). A cached hit costs no SQLite read and no JSON
    decoding; inserts fill it at ~no cost (bench/memory.py measures both). 0: off."""
    checkpoint_records: int = 100_000
    """Persist an approximate index once it holds this many records more than its file, bounding what a
    restart after kill -9 has to append (HNSW adds ~4k records/s). 0: only on close / checkpoint()."""

    def __post_init__(self) -> None:
        if self.kind is IndexKind.ivf and self.ivf_train_records < self.ivf_nlist:
            raise ValueError(f"ivf_train_records ({self.ivf_train_records}) must be ≥ ivf_nlist ({self.ivf_nlist})")
        if min(self.ivf_nlist, self.ivf_nprobe, self.hnsw_m, self.hnsw_ef_search) < 1:
            raise ValueError("index parameters must be ≥ 1")


class UnknownPool(ValueError):
    pass


class StoreInUse(RuntimeError):
    """The database file is open in another :class:`MemoryStore` (another stack's memory-store, or another
    store in this process). The message (one line: a launcher shows a service's last line) names the file,
    the holder and how to give a stack its own."""


def _hold_exclusive(db_path: str) -> TextIO:
    """An exclusive, non-blocking ``flock`` on ``<db_path>.lock``, holding the holder's pid and host; the
    caller keeps the file open while it uses the database. Raises :class:`StoreInUse` when it is held."""
    lock_path = db_path + ".lock"
    fh = open(lock_path, "a+")  # noqa: SIM115 - held open for the store's life
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.seek(0)
        holder = fh.read().strip() or "unknown holder"
        fh.close()
        raise StoreInUse(
            f"memory database {db_path} is in use by another memory-store ({holder}); give this stack its own: "
            "--data-dir DIR (skylane up / episode run) or SKYLANE_MEMORY_STORE_DB_PATH"
        ) from None
    fh.seek(0)
    fh.truncate()
    fh.write(f"pid {os.getpid()} on {socket.gethostname()}\n")
    fh.flush()
    return fh


@dataclass
class _Pool:
    index: ExactIndex | faiss.Index
    dim: int
    persisted: int = 0  # records the index file on disk covers (0: no file)


class _RecordCache:
    """LRU of decoded hit records per (pool, seq). Not thread-safe: the store calls it under its lock.

    An inserted record is kept as it came and becomes the entry a hit returns (its content without the
    embedding, as when read back from SQLite) on its first hit: inserting stays cheap, and only records
    that are hit pay for the copy.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._d: OrderedDict[tuple[str, int], MemoryEntry] = OrderedDict()
        self.hits = self.misses = 0

    def __len__(self) -> int:
        return len(self._d)

    def get(self, key: tuple[str, int]) -> MemoryEntry | None:
        rec = self._d.get(key)
        if rec is None:
            self.misses += 1
            return None
        self.hits += 1
        if isinstance(rec, MemoryRecord):
            rec = self._d[key] = _entry(rec)
        self._d.move_to_end(key)
        return rec

    def put(self, key: tuple[str, int], rec: MemoryEntry) -> None:
        if self.capacity <= 0:
            return
        self._d[key] = rec
        self._d.move_to_end(key)
        while len(self._d) > self.capacity:
            self._d.popitem(last=False)

    def drop_pool(self, pool: str) -> None:
        for key in [k for k in self._d if k[0] == pool]:
            del self._d[key]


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
            self._held = _hold_exclusive(self.path)  # before any read: another store's state is not ours
        self._checkpointer: _Checkpointer | None = None
        self._db: sqlite3.Connection | None = None
        try:
            self._open()
        except BaseException:  # a store that did not open holds nothing: the file stays free for the next
            if self._checkpointer is not None:
                self._checkpointer.stop()
            if self._db is not None:
                self._db.close()
            self._release()
            raise

    def _open(self) -> None:
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.executescript(_SCHEMA)
        if self.path != ":memory:":
            # WAL checkpoints (copying the log into the database, with its fsyncs) off the commit path: SQLite's
            # automatic one ran inside every ~30th LLM tick's commit (~8 ms, the batch's p99 in bench/memory.py
            # --only llm_tick). Commits and their durability are unchanged: a committed record is in the WAL.
            self._db.execute("PRAGMA wal_autocheckpoint=0")
            self._checkpointer = _Checkpointer(self.path)
        warm_up()  # numba's kernels compiled or loaded now (once a process), not in the first query
        self._lock = threading.RLock()
        self._pools: dict[str, _Pool] = {}
        self._cache = _RecordCache(self.params.cache_records)
        self._closed = False
        self.opened: dict[str, dict] = {}
        self._open_pools()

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
                if self._checkpointer is not None:
                    self._checkpointer.stop()
                self._db.close()  # the last connection: SQLite checkpoints the WAL into the database here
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
            for name, dim, n in self._db.execute("SELECT name, dim, n FROM pools").fetchall():
                p = self._load_persisted(name, dim, n)
                if p is None:
                    p = _Pool(self._build(dim, self._vectors(name, dim, 0, n)), dim)
                    self.opened[name] = {"source": "rebuilt", "file_records": 0, "tail_records": n}
                else:
                    tail = n - p.index.ntotal
                    if tail:
                        self._add(p, self._vectors(name, dim, p.index.ntotal, n))
                    self.opened[name] = {"source": "file", "file_records": p.persisted, "tail_records": tail}
                self._pools[name] = p
                self._persist(name, p)  # a rebuilt approximate index is slow to build: keep it for next time
                log.info("pool loaded", extra={"pool": name, "count": n, "dim": dim, **self.opened[name]})

    def _vectors(self, pool: str, dim: int, start: int, stop: int) -> np.ndarray:
        out = np.empty((stop - start, dim), dtype=np.float32)
        cur = self._db.execute(
            "SELECT embedding FROM records WHERE pool = ? AND seq >= ? AND seq < ? ORDER BY seq", (pool, start, stop)
        )
        i = 0
        while rows := cur.fetchmany(65536):
            out[i : i + len(rows)] = np.frombuffer(b"".join(r[0] for r in rows), dtype=np.float32).reshape(-1, dim)
            i += len(rows)
        if i != len(out):
            raise RuntimeError(f"pool {pool!r}: SQLite holds {start + i} records, its pools row says {stop}")
        return out

    # --- indexes -----------------------------------------------------------------------------
    def _build(self, dim: int, vecs: np.ndarray) -> ExactIndex | faiss.Index:
        """A fresh index of the configured kind holding ``vecs`` (an IVF pool below its threshold: flat)."""
        p = self.params
        faiss.omp_set_num_threads(p.search_threads)
        if p.kind is IndexKind.hnsw:
            idx = faiss.IndexHNSWFlat(dim, p.hnsw_m)
            idx.hnsw.efConstruction = p.hnsw_ef_construction
        elif p.kind is IndexKind.ivf and len(vecs) >= p.ivf_train_records:
            # Trained on the first records, as when a growing pool crosses the threshold: the same index
            # whether it was grown insert by insert or rebuilt from SQLite.
            idx = faiss.IndexIVFFlat(faiss.IndexFlatL2(dim), dim, p.ivf_nlist, faiss.METRIC_L2)
            idx.train(vecs[: p.ivf_train_records])
        else:
            idx = ExactIndex(dim)
        self._configure(idx)
        if len(vecs):
            idx.add(vecs)
        return idx

    def _configure(self, idx: ExactIndex | faiss.Index) -> None:
        """Search-time knobs (not part of a persisted file's identity: they may change between runs)."""
        if isinstance(idx, faiss.IndexHNSW):
            idx.hnsw.efSearch = self.params.hnsw_ef_search
        elif isinstance(idx, faiss.IndexIVF):
            idx.nprobe = self.params.ivf_nprobe
            if idx.direct_map.no():  # hits' exact distances need the stored vectors back (reconstruct)
                idx.make_direct_map()

    def _add(self, p: _Pool, vecs: np.ndarray) -> None:
        faiss.omp_set_num_threads(self.params.search_threads)
        if (
            self.params.kind is IndexKind.ivf
            and isinstance(p.index, ExactIndex)
            and p.index.ntotal + len(vecs) >= self.params.ivf_train_records
        ):
            # The pool crosses the IVF threshold: convert once, from the vectors the exact index holds.
            p.index = self._build(p.dim, np.concatenate([p.index.vectors, vecs]))
            log.info("pool converted to IVF", extra={"count": p.index.ntotal, "nlist": self.params.ivf_nlist})
        else:
            p.index.add(vecs)

    def _approximate(self, idx: ExactIndex | faiss.Index) -> bool:
        return not isinstance(idx, ExactIndex)

    def _identity(self, dim: int) -> dict:
        """What a persisted index must match to be reused (build-time parameters only)."""
        p = self.params
        build = {"hnsw_m": p.hnsw_m} if p.kind is IndexKind.hnsw else {"nlist": p.ivf_nlist}
        return {"format": _FILE_FORMAT, "kind": p.kind.value, "dim": dim, **build}

    def _fingerprint(self, pool: str, count: int) -> str:
        """Hash of the first and last covered embeddings: a file left from a pool that was cleared and
        refilled (or from another database) does not match the records SQLite holds now."""
        rows = self._db.execute(
            "SELECT embedding FROM records WHERE pool = ? AND seq IN (0, ?) ORDER BY seq", (pool, count - 1)
        ).fetchall()
        return hashlib.sha256(b"".join(r[0] for r in rows)).hexdigest()[:32]

    def _index_file(self, pool: str) -> Path | None:
        return None if self.index_dir is None else self.index_dir / f"{pool}.faiss"

    def _persist(self, pool: str, p: _Pool) -> bool:
        path = self._index_file(pool)
        n = p.index.ntotal
        if path is None or not self._approximate(p.index) or n == p.persisted:
            return False
        header = {**self._identity(p.dim), "count": n, "fingerprint": self._fingerprint(pool, n)}
        blob = faiss.serialize_index(p.index)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".faiss.tmp")
        with open(tmp, "wb") as f:
            f.write(json.dumps(header).encode() + b"\n")
            f.write(blob.tobytes())
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)  # atomic: a kill during the write leaves the previous file intact
        p.persisted = n
        log.info("index persisted", extra={"pool": pool, "count": n, "bytes": blob.nbytes})
        return True

    def _load_persisted(self, pool: str, dim: int, n: int) -> _Pool | None:
        path = self._index_file(pool)
        if path is None or self.params.kind is IndexKind.flat or not path.exists():
            return None
        try:
            raw = path.read_bytes()
            head, _, body = raw.partition(b"\n")
            header = json.loads(head)
            want = self._identity(dim)
            if {k: header.get(k) for k in want} != want:
                raise ValueError(f"built as {header}, configured as {want}")
            count = int(header["count"])
            if not 0 < count <= n:
                raise ValueError(f"covers {count} records, SQLite holds {n}")
            if header["fingerprint"] != self._fingerprint(pool, count):
                raise ValueError("its records are not the ones SQLite holds")
            idx = faiss.deserialize_index(np.frombuffer(body, dtype=np.uint8))
            if idx.ntotal != count or idx.d != dim:
                raise ValueError(f"index holds {idx.ntotal} vectors of dimension {idx.d}")
        except Exception as exc:  # unreadable or stale: SQLite has everything, rebuild from it
            why = {"pool": pool, "file": str(path), "why": repr(exc)}
            log.warning("persisted index not used; rebuilding", extra=why)
            return None
        self._configure(idx)
        return _Pool(idx, dim, persisted=count)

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
            c = self._cache
            return {"records": len(c), "capacity": c.capacity, "hits": c.hits, "misses": c.misses}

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
                rows += [
                    (pool, n0 + j, vecs[j].tobytes(), r.model_dump_json(exclude=_EMBEDDING))
                    for j, r in enumerate(records)
                ]
                spans.append((pool, n0, vecs, records))
                size[pool] = n0 + len(records)
            if rows:
                self._commit(rows, {pool: (batch_dims[pool], size[pool]) for pool in size})
            for pool, n0, vecs, records in spans:
                p = self._pools.get(pool)
                if p is None:
                    p = self._pools[pool] = _Pool(self._build(vecs.shape[1], vecs[:0]), vecs.shape[1])
                self._add(p, vecs)
                self._cache_inserted(pool, n0, records)
            if self.params.kind is not IndexKind.flat:  # a flat store holds no approximate index
                for pool in size:
                    p = self._pools[pool]
                    if self._approximate(p.index) and (
                        p.persisted == 0  # just converted to IVF: keep the training
                        or 0 < self.params.checkpoint_records <= p.index.ntotal - p.persisted
                    ):
                        self._persist(pool, p)
            return [size[pool] if pool in size else self.count(pool) for _, pool, *_ in prepared]

    def _commit(self, rows: list[tuple], pools: dict[str, tuple[int, int]]) -> None:
        db = self._db
        db.execute("BEGIN IMMEDIATE")
        try:
            db.executemany("INSERT INTO records (pool, seq, embedding, payload) VALUES (?, ?, ?, ?)", rows)
            db.executemany(
                "INSERT INTO pools (name, dim, n) VALUES (?, ?, ?) ON CONFLICT(name) DO UPDATE SET n = excluded.n",
                [(pool, dim, n) for pool, (dim, n) in pools.items()],
            )
            db.execute("COMMIT")
        except BaseException:
            db.execute("ROLLBACK")
            raise
        if self._checkpointer is not None:
            self._checkpointer.committed(len(rows))

    def _cache_inserted(self, pool: str, n0: int, records: list[MemoryRecord]) -> None:
        # Only the newest ``capacity`` records of a bulk insert would survive anyway.
        for j in range(max(0, len(records) - self._cache.capacity), len(records)):
            self._cache.put((pool, n0 + j), records[j])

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
            return self._query(pool, q, bool(np.isfinite(q).all()), k, missing_ok, with_embeddings)

    def _query(
        self, pool: str, q: np.ndarray, finite: bool, k: int, missing_ok: bool, with_embeddings: bool
    ) -> list[MemoryHit]:
        """``query`` of the float32 row ``q`` (shape (1, d)), under the lock; ``finite``: q holds no NaN/inf."""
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
        if not np.isfinite(dist).all():
            # a record stored before inserts were checked (non-finite float32): never anyone's neighbour
            keep = np.isfinite(dist)
            seqs, dist = seqs[keep], dist[keep]
        hits = self._hits(pool, seqs.tolist(), dist.tolist())
        if with_embeddings:
            vecs = idx.vectors[seqs] if isinstance(idx, ExactIndex) else idx.reconstruct_batch(seqs)
            for h, v in zip(hits, vecs.tolist(), strict=True):
                h.record = h.record.model_copy(update={"embedding": v})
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
        out: list[list[MemoryHit] | ValueError] = []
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
        return out

    def _hits(self, pool: str, seqs: list[int], dist: list[float]) -> list[MemoryHit]:
        """The hits of ``seqs`` (nearest first) at distances ``dist``, their records from the cache or SQLite."""
        if not seqs:
            return []
        recs = {seq: self._cache.get((pool, seq)) for seq in seqs}
        missing = [seq for seq, r in recs.items() if r is None]
        if missing:
            marks = ",".join("?" * len(missing))
            rows = self._db.execute(
                f"SELECT seq, payload FROM records WHERE pool = ? AND seq IN ({marks})", (pool, *missing)
            ).fetchall()
            for seq, payload in rows:
                recs[seq] = rec = MemoryEntry.model_validate_json(payload)  # the payload has no embedding
                self._cache.put((pool, seq), rec)
        # One validation of the whole list, cheaper than a constructor per hit (and constructors are faster
        # than model_construct for models this small, pydantic 2.14); cached entries pass as they are
        return _HITS.validate_python([{"distance": d, "record": recs[s]} for s, d in zip(seqs, dist, strict=True)])

    def export(self, pool: str, offset: int = 0, limit: int = 1000) -> tuple[int, list[MemoryRecord]]:
        """(pool size, records[offset : offset + limit]) in insertion order."""
        _check_pool(pool)
        with self._lock:
            if pool not in self._pools:
                raise UnknownPool(f"unknown pool {pool!r} (known: {sorted(self._pools)[:20]})")
            rows = self._db.execute(
                "SELECT embedding, payload FROM records WHERE pool = ? AND seq >= ? ORDER BY seq LIMIT ?",
                (pool, offset, limit),
            ).fetchall()
            n = self._pools[pool].index.ntotal
        return n, [_decode(e, p) for e, p in rows]

    def clear(self, pool: str) -> int:
        """Drop a pool (its records, index, index file and cached records); return how many records it held."""
        _check_pool(pool)
        with self._lock:
            # The file goes first: a crash after it but before the commit costs a rebuild, never a stale index.
            path = self._index_file(pool)
            if path is not None:
                path.unlink(missing_ok=True)
            p = self._pools.pop(pool, None)
            self.opened.pop(pool, None)
            self._cache.drop_pool(pool)
            db = self._db
            db.execute("BEGIN IMMEDIATE")
            try:
                db.execute("DELETE FROM records WHERE pool = ?", (pool,))
                db.execute("DELETE FROM pools WHERE name = ?", (pool,))
                db.execute("COMMIT")
            except BaseException:
                db.execute("ROLLBACK")
                raise
            return 0 if p is None else p.index.ntotal


class _Checkpointer:
    """Passive WAL checkpoints on a thread of their own (its own connection), once ``every`` records have
    been committed since the last one: a passive checkpoint does not block the writer, and Python's sqlite3
    releases the GIL while SQLite works."""

    def __init__(self, path: str, every: int = 1000) -> None:
        self._path, self._every, self._pending = path, every, 0
        self._wake = threading.Event()
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name="memory-store-checkpoint", daemon=True)
        self._thread.start()

    def committed(self, records: int) -> None:
        self._pending += records
        if self._pending >= self._every:
            self._pending = 0
            self._wake.set()

    def stop(self) -> None:
        self._stopping = True
        self._wake.set()
        self._thread.join()

    def _run(self) -> None:
        db = sqlite3.connect(self._path, isolation_level=None)
        try:
            while True:
                self._wake.wait()
                self._wake.clear()
                if self._stopping:
                    return
                try:
                    db.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchall()
                except sqlite3.Error as exc:  # busy or failing: the WAL keeps the records, the next one retries
                    log.warning("WAL checkpoint failed", extra={"why": repr(exc)})
        finally:
            db.close()


def _entry(rec: MemoryRecord) -> MemoryEntry:
    """An inserted record's content as a hit carries it (no embedding). Validated: pydantic's constructor is
    faster than model_construct for a model this small (pydantic 2.14)."""
    return MemoryEntry(**{**rec.__dict__, "embedding": []})


def _decode(embedding: bytes, payload: str) -> MemoryRecord:
    return MemoryRecord.model_validate(
        {**json.loads(payload), "embedding": np.frombuffer(embedding, dtype=np.float32).tolist()}
    )


def _check_pool(pool: str) -> None:
    if not _POOL.match(pool):
        raise ValueError(f"pool name {pool!r} must match {_POOL.pattern}")
