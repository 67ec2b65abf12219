"""The records table's layout: new files keep records in insertion order (a rowid table), files written with the
earlier layout (clustered by (pool, seq), ``WITHOUT ROWID``) keep theirs, and both answer the same; a store
reopened from either rebuilds every pool's index from one scan of the table."""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest

from skylane.memory_store.records import RecordDb
from skylane.memory_store.store import MemoryStore
from skylane.schemas import MemoryRecord

DIM = 5
OLD_SCHEMA = """
CREATE TABLE pools (name TEXT PRIMARY KEY, dim INTEGER NOT NULL, n INTEGER NOT NULL);
CREATE TABLE records (
    pool TEXT NOT NULL, seq INTEGER NOT NULL, embedding BLOB NOT NULL, payload TEXT NOT NULL,
    PRIMARY KEY (pool, seq)
) WITHOUT ROWID;
"""


def recs(rng, n: int, tag: str) -> list[MemoryRecord]:
    return [
        MemoryRecord(embedding=rng.random(DIM).tolist(), observation=f"{tag}{i}", action="a", reward=[0.0] * 4)
        for i in range(n)
    ]


def fill(store: MemoryStore, seed: int = 0) -> None:
    """Interleaved inserts into 4 pools (one record each per 'tick', as an LLM tick does), then pool p1 cleared
    and refilled, and a bulk insert into p2 (so a pool's records are far from contiguous in the file)."""
    rng = np.random.default_rng(seed)
    for t in range(90):  # past SMALL_POOL: the exact index builds its grid
        store.insert_many([(f"p{u}", recs(rng, 1, f"t{t}-")) for u in range(4)])
    store.clear("p1")
    for t in range(10):
        store.insert_many([("p1", recs(rng, 1, f"r{t}-")), ("p3", recs(rng, 1, f"s{t}-"))])
    store.insert("p2", recs(rng, 40, "bulk"))


def answers(store: MemoryStore) -> list:
    rng = np.random.default_rng(7)
    out = []
    for pool in ("p0", "p1", "p2", "p3"):
        for _ in range(5):
            hits = store.query(pool, rng.random(DIM).tolist(), 6)
            out.append([(round(h.distance, 9), h.record.observation) for h in hits])
    return out


def table_sql(path) -> str:
    db = sqlite3.connect(path)
    try:
        return db.execute("SELECT sql FROM sqlite_master WHERE name = 'records'").fetchone()[0]
    finally:
        db.close()


@pytest.mark.parametrize("layout", ["new", "old"])
def test_reopened_store_answers_as_before_in_both_layouts(tmp_path, layout):
    path = tmp_path / "m.sqlite"
    if layout == "old":  # a file created by the earlier schema: the store keeps it as it is
        db = sqlite3.connect(path)
        db.executescript(OLD_SCHEMA)
        db.close()
    store = MemoryStore(path)
    fill(store)
    before, counts = answers(store), store.pools()
    store.close()
    assert ("WITHOUT ROWID" in table_sql(path)) == (layout == "old")
    reopened = MemoryStore(path)
    try:
        assert reopened.pools() == counts == {"p0": 90, "p1": 10, "p2": 130, "p3": 100}
        assert all(o["source"] == "rebuilt" for o in reopened.opened.values())
        assert answers(reopened) == before
        assert [r.observation for r in reopened.export("p1")[1]] == [f"r{t}-0" for t in range(10)]
    finally:
        reopened.close()


def test_all_vectors_equals_the_per_pool_read_and_refuses_a_short_pool(tmp_path):
    path = tmp_path / "m.sqlite"
    store = MemoryStore(path)
    fill(store, seed=3)
    store.close()
    db = RecordDb(str(path))
    try:
        pools = {name: (dim, n) for name, dim, n in db.pools()}
        got = db.all_vectors(pools)
        for name, (dim, n) in pools.items():
            np.testing.assert_array_equal(got[name], db.vectors(name, dim, 0, n))
        with pytest.raises(RuntimeError, match=r"p0.*its pools row says 91"):
            db.all_vectors({"p0": (DIM, 91)})
        assert db.all_vectors({}) == {}
    finally:
        db.close()
