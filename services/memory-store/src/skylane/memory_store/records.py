"""The memory store's records in SQLite (WAL): the source of truth.

A record exists once its insert transaction has committed (WAL with ``synchronous=NORMAL`` survives a kill -9
of the process). Table ``records`` holds (pool, seq, embedding as float32 bytes, payload: the record's JSON
without its embedding); table ``pools`` each pool's dimension and size. Position ``i`` in a pool's index is
the record with ``seq = i``, so a hit maps back to its record by (pool, seq).

``records`` is a rowid table (rows in insertion order) with its (pool, seq) primary key as an index: an LLM
tick appends one record to each of 30 pools, which lands on a few trailing pages instead of on one page per
pool as in a table clustered by (pool, seq) (``WITHOUT ROWID``, what files written before 2026-12-22 hold:
they keep it, every statement here reads and writes both). The WAL a commit writes shrank about five-fold
and the commit's CPU time about threefold (30 pools × 1 record, measured with sqlite3 in a scratch
script, not kept). A pool's records are no longer contiguous, so the store reads every vector at open in
one scan of the table (:meth:`RecordDb.all_vectors`), not pool by pool.

WAL checkpoints (copying the log into the database, with its fsyncs) run off the commit path, on a thread of
their own (:class:`WalCheckpointer`); SQLite's automatic one ran inside every ~30th LLM tick's commit.
"""

from __future__ import annotations

import hashlib
import json
import logging
import sqlite3
import threading

import numpy as np

from skylane.schemas import MemoryRecord

log = logging.getLogger("skylane.memory_store")

#: What a record's payload column leaves out (the embedding has its own).
EMBEDDING = {"embedding"}

_SCHEMA = """
CREATE TABLE IF NOT EXISTS pools (name TEXT PRIMARY KEY, dim INTEGER NOT NULL, n INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS records (
    pool TEXT NOT NULL, seq INTEGER NOT NULL, embedding BLOB NOT NULL, payload TEXT NOT NULL,
    PRIMARY KEY (pool, seq)
);
"""


class RecordDb:
    """The SQLite file of a store (``":memory:"``: a throwaway one). Not locked: the store calls it under its
    lock."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.checkpointer: WalCheckpointer | None = None
        self.db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
        try:
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=NORMAL")
            self.db.executescript(_SCHEMA)
            if path != ":memory:":
                # Commits and their durability are unchanged by checkpointing elsewhere: a committed record is in
                # the WAL.
                self.db.execute("PRAGMA wal_autocheckpoint=0")
                self.checkpointer = WalCheckpointer(path)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        if self.checkpointer is not None:
            self.checkpointer.stop()
        self.db.close()  # the last connection: SQLite checkpoints the WAL into the database here

    def pools(self) -> list[tuple[str, int, int]]:
        """(name, dim, n) of every pool."""
        return self.db.execute("SELECT name, dim, n FROM pools").fetchall()

    def vectors(self, pool: str, dim: int, start: int, stop: int) -> np.ndarray:
        """The embeddings of seq start..stop−1 of ``pool``, (stop − start, dim) float32."""
        out = np.empty((stop - start, dim), dtype=np.float32)
        cur = self.db.execute(
            "SELECT embedding FROM records WHERE pool = ? AND seq >= ? AND seq < ? ORDER BY seq", (pool, start, stop)
        )
        i = 0
        while rows := cur.fetchmany(65536):
            out[i : i + len(rows)] = np.frombuffer(b"".join(r[0] for r in rows), dtype=np.float32).reshape(-1, dim)
            i += len(rows)
        if i != len(out):
            raise RuntimeError(f"pool {pool!r}: SQLite holds {start + i} records, its pools row says {stop}")
        return out

    def all_vectors(self, pools: dict[str, tuple[int, int]]) -> dict[str, np.ndarray]:
        """The embeddings of seq 0..n−1 of each of ``pools`` (pool → (dim, n)) as (n, dim) float32, in ONE scan
        of the table in its stored order (in a rowid table one indexed read per pool would visit most of the
        file's pages again for each pool)."""
        if not pools:
            return {}
        seqs: dict[str, list[int]] = {pool: [] for pool in pools}
        blobs: dict[str, list[bytes]] = {pool: [] for pool in pools}
        cur = self.db.execute("SELECT pool, seq, embedding FROM records")
        while rows := cur.fetchmany(65536):
            for pool, seq, emb in rows:
                s = seqs.get(pool)
                if s is not None:
                    s.append(seq)
                    blobs[pool].append(emb)
        out = {}
        for pool, (dim, n) in pools.items():
            order = np.asarray(seqs[pool], dtype=np.int64)
            vecs = np.frombuffer(b"".join(blobs.pop(pool)), dtype=np.float32).reshape(-1, dim)
            keep = (order >= 0) & (order < n)
            if not keep.all():
                order, vecs = order[keep], vecs[keep]
            if len(order) != n:  # (pool, seq) is the primary key: n distinct seqs in 0..n−1 are all of them
                raise RuntimeError(
                    f"pool {pool!r}: SQLite holds {len(order)} of its records 0..{n - 1}, its pools row says {n}"
                )
            out[pool] = arr = np.empty((n, dim), dtype=np.float32)
            arr[order] = vecs
        return out

    def fingerprint(self, pool: str, count: int) -> str:
        """Hash of the first and last of ``count`` embeddings: a file left from a pool that was cleared and
        refilled (or from another database) does not match the records SQLite holds now."""
        rows = self.db.execute(
            "SELECT embedding FROM records WHERE pool = ? AND seq IN (0, ?) ORDER BY seq", (pool, count - 1)
        ).fetchall()
        return hashlib.sha256(b"".join(r[0] for r in rows)).hexdigest()[:32]

    def commit(self, rows: list[tuple], pools: dict[str, tuple[int, int]]) -> None:
        """Insert ``rows`` (pool, seq, embedding bytes, payload) and set each pool's (dim, n), in ONE transaction."""
        db = self.db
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
        if self.checkpointer is not None:
            self.checkpointer.committed(len(rows))

    def payloads(self, pool: str, seqs: list[int]) -> list[tuple[int, str]]:
        """(seq, payload) of the records ``seqs`` of ``pool`` (in no particular order)."""
        marks = ",".join("?" * len(seqs))
        return self.db.execute(
            f"SELECT seq, payload FROM records WHERE pool = ? AND seq IN ({marks})", (pool, *seqs)
        ).fetchall()

    def export(self, pool: str, offset: int, limit: int) -> list[MemoryRecord]:
        """Records offset..offset + limit − 1 of ``pool`` in insertion order, with their embeddings."""
        rows = self.db.execute(
            "SELECT embedding, payload FROM records WHERE pool = ? AND seq >= ? ORDER BY seq LIMIT ?",
            (pool, offset, limit),
        ).fetchall()
        return [_decode(e, p) for e, p in rows]

    def clear(self, pool: str) -> None:
        """Delete a pool and its records, in one transaction."""
        db = self.db
        db.execute("BEGIN IMMEDIATE")
        try:
            db.execute("DELETE FROM records WHERE pool = ?", (pool,))
            db.execute("DELETE FROM pools WHERE name = ?", (pool,))
            db.execute("COMMIT")
        except BaseException:
            db.execute("ROLLBACK")
            raise


def payload_row(pool: str, seq: int, vec: np.ndarray, rec: MemoryRecord) -> tuple:
    """The ``records`` row of ``rec`` at (pool, seq) with its float32 embedding ``vec``."""
    return (pool, seq, vec.tobytes(), rec.model_dump_json(exclude=EMBEDDING))


def _decode(embedding: bytes, payload: str) -> MemoryRecord:
    return MemoryRecord.model_validate(
        {**json.loads(payload), "embedding": np.frombuffer(embedding, dtype=np.float32).tolist()}
    )


class WalCheckpointer:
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
