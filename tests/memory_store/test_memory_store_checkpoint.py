"""WAL checkpoints run on the store's own thread, not inside commits, and still reach the database file."""

from __future__ import annotations

import time

import numpy as np

from skylane.memory_store.store import MemoryStore
from skylane.schemas import MemoryRecord


def _records(rng: np.random.Generator, n: int) -> list[MemoryRecord]:
    return [
        MemoryRecord(embedding=v.tolist(), observation="signal=fair", action="cruise", reward=[1.0])
        for v in rng.uniform(-1, 1, size=(n, 22)).astype(np.float32)
    ]


def test_wal_is_checkpointed_in_the_background(tmp_path):
    rng = np.random.default_rng(0)
    db = tmp_path / "m.sqlite3"
    store = MemoryStore(db)
    try:
        assert store._db.execute("PRAGMA wal_autocheckpoint").fetchone()[0] == 0  # none inside a commit
        empty = db.stat().st_size
        for _ in range(50):  # 1500 records: past the checkpointer's 1000
            store.insert_many((f"uav-{u}", _records(rng, 1)) for u in range(30))
        deadline = time.monotonic() + 10.0
        while db.stat().st_size < empty + 200_000 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert db.stat().st_size >= empty + 200_000  # the records were copied from the WAL into the file
        assert store.count("uav-7") == 50
    finally:
        store.close()
    reopened = MemoryStore(db)
    try:
        assert reopened.pools() == {f"uav-{u}": 50 for u in range(30)}
    finally:
        reopened.close()
