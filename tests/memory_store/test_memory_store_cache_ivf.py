"""MemoryStore: the decoded-record cache, batched operations in one transaction, the IVF index and the
persisted approximate indexes (reused at reopen, tail appended after a crash, rebuilt when unusable)."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from memstore_helpers import recall_at_k

from skylane.cognition.memory import InProcessMemory
from skylane.memory_store.store import IndexKind, IndexParams, MemoryStore, UnknownPool
from skylane.schemas import MemoryRecord

#: A small IVF: 16 cells, converted from flat at 640 records (FAISS wants ≥ 39 per cell).
IVF = IndexParams(kind=IndexKind.ivf, ivf_nlist=16, ivf_nprobe=4, ivf_train_records=640)


def recs(vecs: np.ndarray, tag: str = "r", start: int = 0) -> list[MemoryRecord]:
    return [
        MemoryRecord(embedding=v.tolist(), observation=f"{tag}{start + i}", action="hold", reward=[float(i)])
        for i, v in enumerate(vecs)
    ]


def answers(store: MemoryStore, queries: np.ndarray, pool: str = "p", k: int = 5) -> list[list[tuple[str, float]]]:
    return [[(h.record.observation, round(h.distance, 5)) for h in store.query(pool, q, k)] for q in queries]


def test_cached_hits_equal_uncached_and_reopened_ones(tmp_path):
    rng = np.random.default_rng(10)
    data = rng.normal(size=(600, 8))  # float64: the store keeps float32, and so must its cached records
    qs = rng.normal(size=(40, 8))
    small = MemoryStore(tmp_path / "a.db", IndexParams(cache_records=50))  # far fewer than the pool: evicts
    none = MemoryStore(tmp_path / "b.db", IndexParams(cache_records=0))
    ref = InProcessMemory()
    for s in (small, none, ref):
        s.insert("p", recs(data[:350]))
        s.insert("p", recs(data[350:], start=350))
    got = [small.query("p", q, 5) for q in qs]
    assert small.cache_stats()["records"] <= 50 and small.cache_stats()["hits"] > 0
    assert got == [none.query("p", q, 5) for q in qs]  # the whole hit
    assert got == [small.query("p", q, 5) for q in qs]  # again, now partly from the cache
    for a, b in zip(got, [ref.query("p", q, 5) for q in qs], strict=True):
        assert [h.record.observation for h in a] == [h.record.observation for h in b]
        np.testing.assert_allclose([h.distance for h in a], [h.distance for h in b], rtol=1e-5)
    small.close()
    reopened = MemoryStore(tmp_path / "a.db", IndexParams(cache_records=50))
    assert [reopened.query("p", q, 5) for q in qs] == got  # cold cache, records decoded from SQLite
    assert all(h.record.embedding == [] for hits in got for h in hits)  # not asked for
    for store in (reopened, none):
        with_emb = [store.query("p", q, 5, with_embeddings=True) for q in qs]
        assert [[h.distance for h in hits] for hits in with_emb] == [[h.distance for h in hits] for hits in got]
        for hits in with_emb:  # the stored float32 vector, whatever the input was
            for h in hits:
                i = int(h.record.observation[1:])
                assert h.record.embedding == np.float32(data[i]).tolist()


def test_clear_drops_cached_records(tmp_path):
    store = MemoryStore(tmp_path / "m.db")
    store.insert("p", recs(np.eye(4, dtype=np.float32)))
    store.clear("p")
    store.insert("p", recs(np.eye(4, dtype=np.float32), tag="new"))
    assert store.query("p", [1, 0, 0, 0], 1)[0].record.observation == "new0"


def test_insert_many_is_one_transaction(tmp_path):
    db = tmp_path / "m.db"
    store = MemoryStore(db)
    store.insert("a", recs(np.zeros((2, 4), dtype=np.float32)))
    # A bad item is found before anything is written: the whole batch is refused, naming it.
    batch = [("a", recs(np.ones((3, 4)))), ("b", recs(np.ones((2, 6)))), ("b", recs(np.ones((1, 5))))]
    with pytest.raises(ValueError, match=r"item 2 \(pool 'b'\) holds embeddings of dimension 6, got 5"):
        store.insert_many(batch)
    assert store.pools() == {"a": 2}
    # A failure inside SQLite (a real trigger aborts rows of pool 'boom') rolls back every pool of the batch.
    with sqlite3.connect(db) as c:
        c.execute(
            "CREATE TRIGGER boom BEFORE INSERT ON records WHEN NEW.pool = 'boom' BEGIN SELECT RAISE(ABORT, 'x'); END"
        )
    with pytest.raises(sqlite3.IntegrityError):
        store.insert_many([("a", recs(np.ones((3, 4)))), ("c", recs(np.ones((2, 4)))), ("boom", recs(np.ones((1, 4))))])
    assert store.pools() == {"a": 2} and store.query("c", [0, 0, 0, 0], 1, missing_ok=True) == []
    # The same pool twice in one batch continues its numbering; sizes are per item, after the batch.
    assert store.insert_many(
        [("a", recs(np.ones((3, 4)), "x")), ("d", recs(np.ones((1, 2)))), ("a", recs(np.ones((1, 4)), "y"))]
    ) == [
        6,
        1,
        6,
    ]
    store.close()
    again = MemoryStore(db)
    assert again.pools() == {"a": 6, "d": 1}
    _, page = again.export("a")
    assert [r.observation for r in page] == ["r0", "r1", "x0", "x1", "x2", "y0"]


def test_query_many_answers_each_item_or_its_error(tmp_path):
    store = MemoryStore(tmp_path / "m.db")
    store.insert("a", recs(np.eye(3, dtype=np.float32)))
    out = store.query_many(
        [
            ("a", [0, 1, 0], 1, False, False),
            ("ghost", [0, 0, 0], 1, False, False),
            ("a", [1, 0], 1, False, False),
            ("new", [1], 2, True, False),
        ]
    )
    assert out[0][0].record.observation == "r1"
    assert isinstance(out[1], UnknownPool) and "unknown pool 'ghost'" in str(out[1])
    assert isinstance(out[2], ValueError) and "dimension 3, got 2" in str(out[2])
    assert out[3] == []


def test_query_many_of_one_dimension_equals_one_query_per_item(tmp_path):
    """The batch's embeddings are converted and checked together: same answers, same refusals, item by item."""
    rng = np.random.default_rng(3)
    store = MemoryStore(tmp_path / "m.db")
    pools = [f"uav-{u}" for u in range(6)]
    store.insert_many(
        (p, recs(rng.uniform(-1, 1, size=(40 + 9 * u, 4)).astype(np.float32))) for u, p in enumerate(pools)
    )
    qs = rng.uniform(-1, 1, size=(len(pools), 4))
    items = [(p, q, 5, False, False) for p, q in zip(pools, qs, strict=True)]
    items += [("uav-0", [0.0, np.nan, 0.0, 0.0], 5, False, False), ("uav-1", qs[0], 0, False, False)]
    items += [("ghost", qs[1], 3, True, False), ("uav-2", qs[2], 2, False, True)]
    out = store.query_many(items)
    for (pool, q, k, missing_ok, emb), got in zip(items, out, strict=True):
        try:
            want = store.query(pool, q, k, missing_ok, emb)
        except ValueError as exc:
            assert isinstance(got, ValueError) and str(got) == str(exc)
            continue
        assert [(h.distance, h.record) for h in got] == [(h.distance, h.record) for h in want]
    assert "non-finite" in str(out[6]) and "k must be" in str(out[7]) and out[8] == []
    assert len(out[9][0].record.embedding) == 4


def test_ivf_converts_at_the_threshold_and_recall_is_high(tmp_path):
    rng = np.random.default_rng(11)
    data = rng.normal(size=(3000, 16)).astype(np.float32)
    approx = MemoryStore(tmp_path / "ivf.db", IndexParams(**{**IVF.__dict__, "ivf_nprobe": 8}))
    exact = MemoryStore(":memory:")
    approx.insert("p", recs(data[:639]))
    assert approx.index_kinds() == {"p": "ExactIndex"}  # below the threshold: exact
    assert not (tmp_path / "ivf.db.index" / "p.faiss").exists()
    approx.insert("p", recs(data[639:700], start=639))  # crosses it
    assert approx.index_kinds() == {"p": "IndexIVFFlat"}
    assert (tmp_path / "ivf.db.index" / "p.faiss").exists()  # the training is kept at once
    approx.insert("p", recs(data[700:], start=700))
    exact.insert("p", recs(data))
    qs = rng.normal(size=(60, 16))
    assert recall_at_k(exact, approx, "p", qs, 5) >= 0.9  # nprobe 8 of 16 cells
    # Distances are exact even from the approximate index; the nearest of a stored vector is itself.
    top = approx.query("p", data[1234], 3)
    assert top[0].record.observation == "r1234" and top[0].distance == pytest.approx(0.0, abs=1e-6)
    assert [h.distance for h in top] == sorted(h.distance for h in top)


_CRASHING_WRITER = """
import json, sys
import numpy as np
from test_memory_store_cache_ivf import IVF, answers, recs
from skylane.memory_store.store import MemoryStore
rng = np.random.default_rng(12)
data, qs = rng.normal(size=(900, 8)).astype(np.float32), rng.normal(size=(20, 8))
first = MemoryStore(sys.argv[1], IVF)
first.insert("p", recs(data[:640]))  # converted and persisted at 640
first.insert("p", recs(data[640:], start=640))  # committed, but the file still covers 640
print(json.dumps(answers(first, qs)), flush=True)
import os, signal
os.kill(os.getpid(), signal.SIGKILL)  # never closed: no checkpoint, no clean stop
"""


def test_persisted_index_reused_and_tail_appended_after_a_crash(tmp_path):
    rng = np.random.default_rng(12)
    rng.normal(size=(900, 8))  # the writer's data: the queries come after it
    qs = rng.normal(size=(20, 8))
    db = tmp_path / "m.db"
    # The first store runs in a process killed with SIGKILL after its inserts (one store per file: it must die
    # before the next opens the file).
    here = str(Path(__file__).resolve().parent)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([here, os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", _CRASHING_WRITER, str(db)], capture_output=True, text=True, env=env)
    assert out.returncode == -signal.SIGKILL, out.stderr[-2000:]
    want = [[tuple(h) for h in hits] for hits in json.loads(out.stdout)]
    second = MemoryStore(db, IVF)
    assert second.opened == {"p": {"source": "file", "file_records": 640, "tail_records": 260}}
    assert second.count("p") == 900 and second.index_kinds() == {"p": "IndexIVFFlat"}
    assert answers(second, qs) == want
    second.close()  # writes the file covering all 900
    third = MemoryStore(db, IVF)
    assert third.opened["p"] == {"source": "file", "file_records": 900, "tail_records": 0}
    assert answers(third, qs) == want
    third.close()
    # Without a file the index is rebuilt from SQLite, trained on the same first records: same answers.
    (tmp_path / "m.db.index" / "p.faiss").unlink()
    fourth = MemoryStore(db, IVF)
    assert fourth.opened["p"]["source"] == "rebuilt" and answers(fourth, qs) == want
    assert (tmp_path / "m.db.index" / "p.faiss").exists()  # and kept for the next start
    # A search-time knob may change between runs without a rebuild.
    fourth.close()
    assert MemoryStore(db, IndexParams(**{**IVF.__dict__, "ivf_nprobe": 16})).opened["p"]["source"] == "file"


def test_unusable_index_files_are_rebuilt(tmp_path, caplog):
    rng = np.random.default_rng(13)
    db = tmp_path / "m.db"
    store = MemoryStore(db, IVF)
    store.insert("a", recs(rng.normal(size=(700, 8))))
    store.insert("b", recs(rng.normal(size=(700, 4))))
    qs8, qs4 = rng.normal(size=(10, 8)), rng.normal(size=(10, 4))
    want_a, want_b = answers(store, qs8, "a"), answers(store, qs4, "b")
    store.close()
    files = tmp_path / "m.db.index"
    (files / "b.faiss").write_bytes((files / "a.faiss").read_bytes())  # another pool's index: dimension 8
    (files / "a.faiss").write_bytes(b"not an index")
    again = MemoryStore(db, IVF)
    assert {p: o["source"] for p, o in again.opened.items()} == {"a": "rebuilt", "b": "rebuilt"}
    assert answers(again, qs8, "a") == want_a and answers(again, qs4, "b") == want_b
    assert sum("persisted index not used" in r.message for r in caplog.records) == 2
    # A file whose records are not SQLite's (e.g. copied from another database) is not trusted either.
    again.close()
    other = MemoryStore(tmp_path / "o.db", IVF)
    other.insert("a", recs(rng.normal(size=(700, 8))))
    other.close()
    (files / "a.faiss").write_bytes((tmp_path / "o.db.index" / "a.faiss").read_bytes())
    assert MemoryStore(db, IVF).opened["a"]["source"] == "rebuilt"


def test_clear_drops_the_index_file_and_flat_persists_nothing(tmp_path):
    db = tmp_path / "m.db"
    store = MemoryStore(db, IVF)
    store.insert("p", recs(np.random.default_rng(14).normal(size=(700, 8))))
    assert (tmp_path / "m.db.index" / "p.faiss").exists()
    assert store.clear("p") == 700
    assert not (tmp_path / "m.db.index" / "p.faiss").exists()
    store.close()
    flat = MemoryStore(tmp_path / "f.db")
    flat.insert("p", recs(np.ones((500, 4))))
    flat.close()
    assert not (tmp_path / "f.db.index").exists()


def test_hnsw_is_persisted_too(tmp_path):
    rng = np.random.default_rng(15)
    data = rng.normal(size=(300, 8)).astype(np.float32)
    params = IndexParams(kind=IndexKind.hnsw, hnsw_m=8)
    store = MemoryStore(tmp_path / "m.db", params)
    store.insert("p", recs(data))
    want = answers(store, data[:5])
    store.close()
    again = MemoryStore(tmp_path / "m.db", params)
    assert again.opened["p"] == {"source": "file", "file_records": 300, "tail_records": 0}
    assert answers(again, data[:5]) == want
    again.close()
    # Built with another graph degree: not reused.
    assert (
        MemoryStore(tmp_path / "m.db", IndexParams(kind=IndexKind.hnsw, hnsw_m=16)).opened["p"]["source"] == "rebuilt"
    )
