"""Memory benchmark: top-5 retrieval latency (p50/p99) per pool size, in-process and through the bus
against a real memory-store process, for the exact index (the default) and the approximate ones (IVF,
HNSW); recall@5 of the approximate answers against the exact ones; index build and reopen times
(persisted file vs rebuild from SQLite); a batched query of 30 pools in one request (an LLM tick); insert
throughput.

    .venv/bin/python bench/memory.py                       # 10k, 100k, 1M records (~10 min on 2 cores)
    .venv/bin/python bench/memory.py --out runs/bench/memory.json
    .venv/bin/python bench/memory.py --sizes 10000 --queries 200 --batch-pool-records 1000
    .venv/bin/python bench/memory.py --sizes 1000000 --nprobe-sweep 16 32 64 96 128   # choose nprobe
    .venv/bin/python bench/memory.py --only llm_tick       # an LLM tick's query_batch on 60 s pools (seconds)

Prints one JSON object (also written to --out if given). Embeddings have the UAV embedding's dimension
(22), uniform in [-1, 1] (a hard case for an approximate index: no structure to exploit). Load average
(1 min) is recorded per section: the figures are only as quiet as the machine. Per size, ``flat.transport``
(a request with no work, a query of a 30-record pool) and ``flat.breakdown`` (scan, store.query, reply
encode / decode, reply bytes) say where an exact query's time goes.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

import faiss
import numpy as np

from skylane.bus import Bus, BusMode, BusSettings
from skylane.bus.session import decode, encode
from skylane.cognition.discretize import UAV_EMBED_DIM
from skylane.cognition.memory import InProcessMemory
from skylane.cognition.memory_client import BusMemory
from skylane.memory_store.exact import ExactIndex
from skylane.memory_store.service import MemoryStoreService, MemoryStoreSettings
from skylane.memory_store.store import IndexKind, IndexParams, MemoryStore
from skylane.schemas import MemoryPoolReply, MemoryPoolRequest, MemoryQuery, MemoryRecord, MemoryResult, keys
from skylane.schemas.memory import MemoryInsertItem, MemoryQueryBatch, MemoryQueryItem

REPO = Path(__file__).resolve().parents[1]
POOL = "uav-0"


def records(vecs: np.ndarray, start: int = 0) -> list[MemoryRecord]:
    return [
        MemoryRecord(
            embedding=v.tolist(),
            observation=f"signal=fair; risk=low; traffic=sparse; progress=mid; n={start + i}",
            action="cruise at 10 m/s; tele stay",
            reward=[1.0, 2.0, 0.0, 0.0],
        )
        for i, v in enumerate(vecs)
    ]


def pct(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs) * 1e3
    return {"p50_ms": round(float(np.percentile(a, 50)), 3), "p99_ms": round(float(np.percentile(a, 99)), 3)}


def timed(fn, queries) -> list[float]:
    out = []
    for q in queries:
        t0 = time.perf_counter()
        fn(q)
        out.append(time.perf_counter() - t0)
    return out


def load() -> float:
    return round(os.getloadavg()[0], 2)


def recall(exact: MemoryStore, approx: MemoryStore, queries: np.ndarray, k: int) -> float:
    found = sum(
        len(
            {h.record.observation for h in exact.query(POOL, q, k)}
            & {h.record.observation for h in approx.query(POOL, q, k)}
        )
        for q in queries
    )
    return round(found / (k * len(queries)), 4)


def opened(path: Path, params: IndexParams) -> tuple[MemoryStore, float]:
    t0 = time.perf_counter()
    store = MemoryStore(path, params)
    return store, round(time.perf_counter() - t0, 2)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServiceProcess:
    """``python -m skylane.memory_store`` with the store's parameters, on the bench's bus."""

    def __init__(self, db: Path, port: int, params: IndexParams) -> None:
        self.instance = f"bench-{port}-{time.monotonic_ns()}"
        env = {
            **os.environ,
            "SKYLANE_MEMORY_STORE_DB_PATH": str(db),
            "SKYLANE_MEMORY_STORE_INDEX": params.kind.value,
            "SKYLANE_MEMORY_STORE_IVF_NLIST": str(params.ivf_nlist),
            "SKYLANE_MEMORY_STORE_IVF_NPROBE": str(params.ivf_nprobe),
            "SKYLANE_MEMORY_STORE_IVF_TRAIN_RECORDS": str(params.ivf_train_records),
            "SKYLANE_MEMORY_STORE_HNSW_M": str(params.hnsw_m),
            "SKYLANE_MEMORY_STORE_HNSW_EF_SEARCH": str(params.hnsw_ef_search),
            "SKYLANE_STOP_TIMEOUT_S": "60",  # persisting a 1M-record HNSW index takes longer than the default
            "SKYLANE_BUS_MODE": "peer",
            "SKYLANE_BUS_CONNECT": f'["tcp/127.0.0.1:{port}"]',
            "SKYLANE_BUS_LISTEN": '["tcp/127.0.0.1:0"]',
            "SKYLANE_INSTANCE": self.instance,
            "SKYLANE_LOG_LEVEL": "WARNING",
        }
        self.proc = subprocess.Popen([sys.executable, "-m", "skylane.memory_store"], env=env, cwd=REPO)

    def wait(self, bus: Bus, timeout_s: float = 900.0) -> float:
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < timeout_s:
            if bus.alive(keys.alive("memory-store", self.instance), timeout_s=0.5):
                return round(time.perf_counter() - t0, 2)
            if self.proc.poll() is not None:
                raise RuntimeError("memory-store exited")
            time.sleep(0.05)
        raise TimeoutError("memory-store did not come up")

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(120)


def passes(query, queries: np.ndarray) -> dict:
    """Two passes over the same queries: the first decodes its hits from SQLite unless they are cached
    already, the second finds them all in the cache (what a store that holds the hit records answers)."""
    query(queries[0])  # warm the route / the code paths
    first = pct(timed(query, queries))
    return {"first_pass": first, "repeat_pass": pct(timed(query, queries)), "load_1min": load()}


def through_bus(mem: BusMemory, queries: np.ndarray, k: int) -> dict:
    return passes(lambda q: mem.query(POOL, q, k), queries)


def transport(bus: Bus, mem: BusMemory, queries: np.ndarray, k: int) -> dict:
    """The bus's share: a request with no work (count) and a top-k query of a 30-record pool, the same
    service and session as the big pool's queries (their difference to those is the scan)."""
    mem.insert("bench-tiny", records(rng_of_seed(7).uniform(-1, 1, size=(30, UAV_EMBED_DIM)).astype(np.float32)))
    q = bus.querier(keys.memory("count"), 30.0)
    count = passes(lambda _e: q.request(MemoryPoolRequest(pool="bench-tiny"), MemoryPoolReply), queries)
    tiny = passes(lambda e: mem.query("bench-tiny", e, k), queries)
    return {"count_rtt": count["repeat_pass"], "query_30_records": tiny["repeat_pass"], "load_1min": load()}


def breakdown(store: MemoryStore, queries: np.ndarray, k: int) -> dict:
    """Where an exact query's time goes in-process (repeat pass: hits cached): the scan (ExactIndex and the
    candidates it re-ranked; FAISS IndexFlatL2 and the float16 SQ scan over the same vectors, the exact
    index's scans before), the whole store.query, the reply's
    encoding and the client's decoding (validation), and the reply's size with and without embeddings."""
    idx = store._pools[POOL].index
    assert isinstance(idx, ExactIndex)
    flat = faiss.IndexFlatL2(idx.d)
    flat.add(idx.vectors)
    qs = [q.reshape(1, -1) for q in queries]
    out: dict = {"exact_index_search": passes(lambda q: idx.search(q, k), qs)["repeat_pass"]}
    cands = [(idx.search(q, k), idx.last_candidates)[1] for q in qs]
    out["exact_index_candidates"] = {"mean": round(float(np.mean(cands)), 1), "max": int(np.max(cands))}
    out["faiss_flat_l2_search"] = passes(lambda q: flat.search(q, k), qs)["repeat_pass"]
    # The scan the index used before its 8-bit codes: FAISS float16 SQ padded to 8, K + 16 candidates
    pad = -idx.d % 8
    sq = faiss.IndexScalarQuantizer(idx.d + pad, faiss.ScalarQuantizer.QT_fp16, faiss.METRIC_L2)
    sq.add(np.pad(idx.vectors, ((0, 0), (0, pad))))
    qp = [np.pad(q, ((0, 0), (0, pad))) for q in qs]
    out["faiss_sq_fp16_scan"] = passes(lambda q: sq.search(q, k + 16), qp)["repeat_pass"]
    out["store_query"] = passes(lambda q: store.query(POOL, q, k), queries)["repeat_pass"]
    replies = [MemoryResult(pool=POOL, hits=store.query(POOL, q, k)) for q in queries]
    out["encode_reply"] = pct(timed(encode, replies))
    wire = [encode(r) for r in replies]
    out["decode_reply"] = pct(timed(lambda b: decode(MemoryResult, b), wire))
    with_emb = encode(MemoryResult(pool=POOL, hits=store.query(POOL, queries[0], k, with_embeddings=True)))
    out["reply_bytes"] = {"without_embeddings": len(wire[0]), "with_embeddings": len(with_emb)}
    out["load_1min"] = load()
    return out


def rng_of_seed(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def bus_fill(mem: BusMemory, n: int, rng: np.random.Generator, batch: int = 20_000) -> float:
    """Fill the pool through the service (BusMemory.insert: requests of INSERT_CHUNK records)."""
    t0 = time.perf_counter()
    for i in range(0, n, batch):
        mem.insert(POOL, records(rng.uniform(-1, 1, size=(min(batch, n - i), UAV_EMBED_DIM)).astype(np.float32), i))
    return n / (time.perf_counter() - t0)


def bus_inserts(mem: BusMemory, rng: np.random.Generator) -> dict:
    batch = records(rng.uniform(-1, 1, size=(5_000, UAV_EMBED_DIM)).astype(np.float32))
    out = {}
    # An LLM tick's insert: 30 pools, a few records each, in one insert_batch request (one transaction).
    ticks = [{f"bench-tick-{u}": batch[100 * t + 3 * u : 100 * t + 3 * u + 3] for u in range(30)} for t in range(50)]
    t0 = time.perf_counter()
    for tick in ticks:
        mem.insert_many(tick)
    out["insert_many_30_pools_x3_records_per_s"] = round(90 * len(ticks) / (time.perf_counter() - t0))
    t0 = time.perf_counter()
    for r in batch[:300]:
        mem.insert("bench-insert-1", [r])
    out["single_records_per_s"] = round(300 / (time.perf_counter() - t0))
    return out


def approximate(kind: IndexKind, n: int, db: Path, exact: MemoryStore, args, bus: Bus, port: int) -> dict:
    """Build (rebuild from SQLite at open, file written), reopen from the file, latency, recall, service."""
    base = IndexParams(kind=kind, ivf_nlist=args.ivf_nlist, hnsw_m=args.hnsw_m)
    params = replace(base, ivf_nprobe=args.ivf_nprobe) if kind is IndexKind.ivf else base
    index_file = Path(str(db) + ".index") / f"{POOL}.faiss"
    index_file.unlink(missing_ok=True)
    store, build_s = opened(db, params)  # no file: built from SQLite (and written)
    res: dict = {"index": store.index_kinds()[POOL], "build_at_open_s": build_s, "load_1min": load()}
    if res["index"] == "ExactIndex":  # an IVF pool below its training threshold is exact
        store.close()
        return res
    res["file_mb"] = round(index_file.stat().st_size / 1e6, 1)
    qs = args.q[: args.recall_queries]
    res["recall_at_k"] = recall(exact, store, qs, args.k)
    res["in_process_store"] = passes(lambda q: store.query(POOL, q, args.k), args.q)
    t0 = time.perf_counter()
    store.close()  # nothing new: no write
    store, res["reopen_persisted_s"] = opened(db, params)
    res["close_s"] = round(time.perf_counter() - t0 - res["reopen_persisted_s"], 2)
    assert store.opened[POOL]["source"] == "file", store.opened
    store.close()
    if kind is IndexKind.ivf and args.nprobe_sweep:
        res["nprobe_sweep"] = {}
        for nprobe in args.nprobe_sweep:
            s = MemoryStore(db, replace(params, ivf_nprobe=nprobe))
            res["nprobe_sweep"][str(nprobe)] = {
                "recall_at_k": recall(exact, s, qs, args.k),
                **pct(timed(lambda q, s=s: s.query(POOL, q, args.k), args.q)),
            }
            s.close()
    svc = ServiceProcess(db, port, params)
    try:
        res["service_start_s"] = svc.wait(bus)  # the persisted index, loaded; nothing cached yet
        res["through_bus"] = through_bus(BusMemory(bus, timeout_s=30.0), args.q, args.k)
    finally:
        svc.stop()
    store = MemoryStore(db, params)  # what a checkpoint (or a stop) costs: the whole file is rewritten
    store.insert(POOL, records(rng_of(args).uniform(-1, 1, size=(10, UAV_EMBED_DIM)).astype(np.float32), n))
    t0 = time.perf_counter()
    store.checkpoint()
    res["checkpoint_s"] = round(time.perf_counter() - t0, 2)
    store.close()
    return res


def rng_of(args) -> np.random.Generator:
    return np.random.default_rng(args.seed + 1)


def cache_cost(tmp: str, n: int, rng: np.random.Generator) -> dict:
    """What the hit cache costs: in-process insert rate with it on and off, and its memory per record."""
    vecs = rng.uniform(-1, 1, size=(n, UAV_EMBED_DIM)).astype(np.float32)
    recs = records(vecs)

    def insert_all(store: MemoryStore, part: list[MemoryRecord]) -> float:
        t0 = time.perf_counter()
        for i in range(0, len(part), 5_000):
            store.insert(POOL, part[i : i + 5_000])
        return len(part) / (time.perf_counter() - t0)

    out: dict = {"records": n}
    for name, cap in (("off", 0), ("on", IndexParams.cache_records)):
        store = MemoryStore(Path(tmp) / f"cache-{name}.sqlite3", IndexParams(cache_records=cap))
        out[f"insert_records_per_s_cache_{name}"] = round(insert_all(store, recs))
        store.close()
    store = MemoryStore(Path(tmp) / "cache-mem.sqlite3")
    tracemalloc.start()  # traced separately: tracing slows the allocations it counts
    part = records(vecs[: n // 5])  # made inside the trace: the cache is what keeps them alive
    insert_all(store, part)
    del part
    out["retained_bytes_per_cached_record"] = round(tracemalloc.get_traced_memory()[0] / (n // 5))
    tracemalloc.stop()
    store.close()
    return out


def batched_query(tmp: str, args, bus: Bus, port: int, rng: np.random.Generator) -> dict:
    """30 UAV pools, one query each per tick: one query_batch request vs 30 requests in flight vs in turn."""
    db = Path(tmp) / "batch.sqlite3"
    store = MemoryStore(db)
    pools = [f"uav-{u}" for u in range(30)]
    store.insert_many(
        (p, records(rng.uniform(-1, 1, size=(args.batch_pool_records, UAV_EMBED_DIM)).astype(np.float32)))
        for p in pools
    )
    ticks = [rng.uniform(-1, 1, size=(30, UAV_EMBED_DIM)).astype(np.float32) for _ in range(args.batch_ticks)]
    res: dict = {"pools": 30, "records_per_pool": args.batch_pool_records, "ticks": len(ticks)}
    res["in_process_store"] = pct(  # cached: the records were inserted by this store
        timed(lambda t: store.query_many([(p, e, args.k, True, False) for p, e in zip(pools, t, strict=True)]), ticks)
    )
    store.close()
    svc = ServiceProcess(db, port, IndexParams())
    try:
        svc.wait(bus)
        mem = BusMemory(bus, timeout_s=30.0)

        def many(t: np.ndarray) -> None:
            mem.query_many([(p, e, args.k) for p, e in zip(pools, t, strict=True)])

        def in_flight(t: np.ndarray) -> None:  # what query_many did before the batch message
            msgs = [
                (keys.memory("query"), MemoryQuery(pool=p, embedding=e.tolist(), k=args.k, missing_ok=True))
                for p, e in zip(pools, t, strict=True)
            ]
            for r in bus.request_many(msgs, MemoryResult, 30.0):
                if isinstance(r, Exception):
                    raise r

        res["query_batch_first_pass"] = pct(timed(many, ticks))  # hits decoded from SQLite (cache empty)
        # the same ticks again: every hit cached, so the three ways differ only in how they ask
        res["query_batch_one_request"] = pct(timed(many, ticks))
        res["thirty_requests_in_flight"] = pct(timed(in_flight, ticks))
        res["thirty_requests_in_turn"] = pct(
            timed(lambda t: [mem.query(p, e, args.k) for p, e in zip(pools, t, strict=True)], ticks[:50])
        )
        res["load_1min"] = load()
    finally:
        svc.stop()
    return res


def llm_tick(tmp: str, args, rng: np.random.Generator) -> dict:
    """An agent host's LLM tick as the one-process loop serves it (local dispatch: the decoded request
    handed to the service's handler, no bus): one query_batch of 30 pools, each storing the one epoch it
    just closed and asking for its top-5, on fresh pools grown by one record a tick (a 60 s episode's
    pools). Times the handler (inserts, queries, reply); the requests are built beforehand, as the host
    builds them. Fresh SQLite file per episode (WAL, synchronous=NORMAL: durable, as in the service)."""
    pools = [f"uav-{u}" for u in range(30)]
    times: list[float] = []
    for ep in range(args.llm_tick_episodes):
        svc = MemoryStoreService(None, MemoryStoreSettings(db_path=Path(tmp) / f"llm-tick-{ep}.sqlite3"))
        svc.store = MemoryStore(svc.cfg.db_path)
        try:
            reqs = []
            for t in range(args.llm_tick_ticks):
                vecs = rng.uniform(-1, 1, size=(2, 30, UAV_EMBED_DIM)).astype(np.float32)
                inserts = [
                    MemoryInsertItem(pool=p, records=records(vecs[0, u : u + 1], t * 30 + u))
                    for u, p in enumerate(pools)
                ]
                items = [
                    MemoryQueryItem(pool=p, embedding=vecs[1, u].tolist(), k=args.k, missing_ok=True)
                    for u, p in enumerate(pools)
                ]
                reqs.append(MemoryQueryBatch(items=items, inserts=inserts))
            times += timed(functools.partial(svc._query_batch, _key=keys.memory("query_batch")), reqs)
        finally:
            svc.store.close()
    return {
        "pools": len(pools),
        "ticks": args.llm_tick_ticks,
        "episodes": args.llm_tick_episodes,
        "k": args.k,
        "query_batch": pct(times),
        "load_1min": load(),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--queries", type=int, default=1000)
    ap.add_argument("--recall-queries", type=int, default=300, help="queries for recall@k (exact at 1M: ~20 ms each)")
    ap.add_argument("--k", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ivf-nlist", type=int, default=IndexParams.ivf_nlist)
    ap.add_argument("--ivf-nprobe", type=int, default=IndexParams.ivf_nprobe)
    ap.add_argument("--nprobe-sweep", type=int, nargs="*", default=[], help="IVF nprobe values: recall and latency")
    ap.add_argument("--hnsw-m", type=int, default=IndexParams.hnsw_m)
    ap.add_argument("--hnsw-max", type=int, default=100_000, help="largest pool built as HNSW (264 s at 1M)")
    ap.add_argument("--batch-pool-records", type=int, default=10_000)
    ap.add_argument("--batch-ticks", type=int, default=200)
    ap.add_argument("--cache-records", type=int, default=50_000, help="records of the cache-cost measurement")
    ap.add_argument("--llm-tick-ticks", type=int, default=60, help="llm_tick: ticks of an episode (records per pool)")
    ap.add_argument("--llm-tick-episodes", type=int, default=10, help="llm_tick: episodes, each on a fresh store")
    ap.add_argument("--only", choices=["llm_tick"], help="run only this section")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    args.q = rng.uniform(-1, 1, size=(args.queries, UAV_EMBED_DIM)).astype(np.float32)
    out: dict = {"dim": UAV_EMBED_DIM, "k": args.k, "queries": args.queries, "cpus": os.cpu_count()}
    out["load_1min_start"] = load()
    out["ivf"] = {"nlist": args.ivf_nlist, "nprobe": args.ivf_nprobe, "train_records": IndexParams.ivf_train_records}
    out["sizes"] = {}
    if args.only == "llm_tick":
        with tempfile.TemporaryDirectory() as tmp:
            out["llm_tick"] = llm_tick(tmp, args, rng)
        out["load_1min_end"] = load()
        print(json.dumps(out, indent=2))
        return
    port = free_port()
    settings = BusSettings(mode=BusMode.peer, listen=[f"tcp/127.0.0.1:{port}"], connect=[], query_timeout_s=30.0)
    with tempfile.TemporaryDirectory() as tmp, Bus(settings, name="bench-client") as bus:
        for n in args.sizes:
            db = Path(tmp) / f"mem-{n}.sqlite3"
            res: dict = {"flat": {}}
            svc = ServiceProcess(db, port, IndexParams())
            try:  # filled through the service: its cache holds the newest records, as in a long run
                svc.wait(bus)
                mem = BusMemory(bus, timeout_s=30.0)
                res["bus_fill_records_per_s"] = round(bus_fill(mem, n, rng))
                res["flat"]["through_bus_after_fill"] = through_bus(mem, args.q, args.k)
                res["bus_insert"] = bus_inserts(mem, rng)
            finally:
                svc.stop()
            svc = ServiceProcess(db, port, IndexParams())
            try:  # restarted: index rebuilt from SQLite, cache empty
                res["flat"]["service_start_s"] = svc.wait(bus)
                mem = BusMemory(bus, timeout_s=30.0)
                res["flat"]["through_bus_after_restart"] = through_bus(mem, args.q, args.k)
                res["flat"]["transport"] = transport(bus, mem, args.q, args.k)
            finally:
                svc.stop()
            store, res["flat"]["open_s"] = opened(db, IndexParams())
            res["flat"]["in_process_store"] = passes(lambda q, s=store: s.query(POOL, q, args.k), args.q)
            res["flat"]["breakdown"] = breakdown(store, args.q, args.k)
            store.close()
            if n <= 100_000:  # the numpy reference (InProcessMemory) at the smaller sizes
                ref = InProcessMemory()
                ref.insert("p", records(rng.uniform(-1, 1, size=(n, UAV_EMBED_DIM)).astype(np.float32)))
                res["in_process_numpy"] = pct(timed(lambda q, r=ref: r.query("p", q, args.k), args.q))
            exact = MemoryStore(db)
            for kind in (IndexKind.ivf, IndexKind.hnsw):
                if kind is IndexKind.hnsw and n > args.hnsw_max:
                    continue
                res[kind.value] = approximate(kind, n, db, exact, args, bus, port)
            exact.close()
            out["sizes"][str(n)] = res
            print(json.dumps({str(n): res}), file=sys.stderr, flush=True)  # progress: a 1M run takes minutes
        out["cache_cost"] = cache_cost(tmp, args.cache_records, rng)
        if args.batch_ticks:
            out["batched_query"] = batched_query(tmp, args, bus, port, rng)
        out["llm_tick"] = llm_tick(tmp, args, rng)
    out["load_1min_end"] = load()
    text = json.dumps(out, indent=2)
    if args.out:
        args.out.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
