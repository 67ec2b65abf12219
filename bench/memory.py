"""Memory benchmark: top-5 retrieval latency (p50/p99) per pool size, in-process and through the bus
against a real memory-store process; batched insert throughput; recall of the approximate index.

    .venv/bin/python bench/memory.py                    # 10k, 100k, 1M records (a few minutes)
    .venv/bin/python bench/memory.py --sizes 10000 --queries 200
    .venv/bin/python bench/memory.py --sizes 10000 --hnsw-records 1000000   # HNSW at 1M

Prints one JSON object. Embeddings have the UAV embedding's dimension (22), uniform in [-1, 1].
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from skylane.bus import Bus, BusMode, BusSettings
from skylane.cognition.discretize import UAV_EMBED_DIM
from skylane.cognition.memory import InProcessMemory
from skylane.cognition.memory_client import BusMemory
from skylane.memory_store.store import IndexKind, IndexParams, MemoryStore
from skylane.schemas import MemoryRecord

REPO = Path(__file__).resolve().parents[1]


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


def timed(fn, queries: np.ndarray) -> list[float]:
    out = []
    for q in queries:
        t0 = time.perf_counter()
        fn(q)
        out.append(time.perf_counter() - t0)
    return out


def fill(store: MemoryStore, pool: str, n: int, rng: np.random.Generator, batch: int = 20_000) -> float:
    t0 = time.perf_counter()
    for i in range(0, n, batch):
        vecs = rng.uniform(-1, 1, size=(min(batch, n - i), UAV_EMBED_DIM)).astype(np.float32)
        store.insert(pool, records(vecs, i))
    return n / (time.perf_counter() - t0)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServiceProcess:
    def __init__(self, db: Path, port: int, index: str = "flat") -> None:
        env = {
            **os.environ,
            "SKYLANE_MEMORY_STORE_DB_PATH": str(db),
            "SKYLANE_MEMORY_STORE_INDEX": index,
            "SKYLANE_BUS_MODE": "peer",
            "SKYLANE_BUS_CONNECT": f'["tcp/127.0.0.1:{port}"]',
            "SKYLANE_BUS_LISTEN": '["tcp/127.0.0.1:0"]',
            "SKYLANE_INSTANCE": f"bench-{port}",
            "SKYLANE_LOG_LEVEL": "WARNING",
        }
        self.instance = f"bench-{port}"
        self.proc = subprocess.Popen([sys.executable, "-m", "skylane.memory_store"], env=env, cwd=REPO)

    def wait(self, bus: Bus, timeout_s: float = 300.0) -> float:
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < timeout_s:
            if bus.alive(f"skylane/alive/memory-store/{self.instance}", timeout_s=0.5):
                return time.perf_counter() - t0
            if self.proc.poll() is not None:
                raise RuntimeError("memory-store exited")
            time.sleep(0.1)
        raise TimeoutError("memory-store did not come up")

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(30)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--queries", type=int, default=1000)
    ap.add_argument("--k", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hnsw-records", type=int, default=100_000, help="pool size of the HNSW recall/latency run")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    queries = rng.uniform(-1, 1, size=(args.queries, UAV_EMBED_DIM)).astype(np.float32)
    out: dict = {"dim": UAV_EMBED_DIM, "k": args.k, "queries": args.queries, "sizes": {}}
    port = free_port()
    settings = BusSettings(mode=BusMode.peer, listen=[f"tcp/127.0.0.1:{port}"], connect=[], query_timeout_s=30.0)
    with tempfile.TemporaryDirectory() as tmp, Bus(settings, name="bench-client") as bus:
        for n in args.sizes:
            db = Path(tmp) / f"mem-{n}.sqlite3"
            store = MemoryStore(db)
            fill_rate = fill(store, "uav-0", n, rng)
            res: dict = {"fill_records_per_s": round(fill_rate)}
            res["in_process_store"] = pct(timed(lambda q, s=store: s.query("uav-0", q, args.k), queries))
            store.close()
            if n <= 100_000:  # the numpy reference (InProcessMemory) at the smaller sizes
                ref = InProcessMemory()
                vecs = np.random.default_rng(args.seed).uniform(-1, 1, size=(n, UAV_EMBED_DIM)).astype(np.float32)
                ref.insert("p", records(vecs))
                res["in_process_numpy"] = pct(timed(lambda q, r=ref: r.query("p", q, args.k), queries))
            svc = ServiceProcess(db, port)
            try:
                res["service_start_s"] = round(svc.wait(bus), 2)  # includes rebuilding the index from SQLite
                mem = BusMemory(bus, timeout_s=30.0)
                mem.query("uav-0", queries[0], args.k)  # warm the route
                res["through_bus"] = pct(timed(lambda q, m=mem: m.query("uav-0", q, args.k), queries))
                batch = records(rng.uniform(-1, 1, size=(10_000, UAV_EMBED_DIM)).astype(np.float32))
                t0 = time.perf_counter()
                mem.insert("bench-insert", batch)
                res["bus_insert_batched_records_per_s"] = round(len(batch) / (time.perf_counter() - t0))
                t0 = time.perf_counter()
                for r in batch[:300]:
                    mem.insert("bench-insert-1", [r])
                res["bus_insert_single_records_per_s"] = round(300 / (time.perf_counter() - t0))
            finally:
                svc.stop()
            out["sizes"][str(n)] = res
        # Approximate index: only by explicit config; its recall against the exact answer.
        n = args.hnsw_records
        data = rng.uniform(-1, 1, size=(n, UAV_EMBED_DIM)).astype(np.float32)
        exact, approx = MemoryStore(":memory:"), MemoryStore(":memory:", IndexParams(kind=IndexKind.hnsw))
        build_s = {}
        for name, s in (("flat", exact), ("hnsw", approx)):
            t0 = time.perf_counter()
            for i in range(0, n, 50_000):
                s.insert("p", records(data[i : i + 50_000], i))
            build_s[name] = round(time.perf_counter() - t0, 1)
        qs = queries[:200]
        hits = sum(
            len(
                {h.record.observation for h in exact.query("p", q, args.k)}
                & {h.record.observation for h in approx.query("p", q, args.k)}
            )
            for q in qs
        )
        out["hnsw"] = {
            "records": n,
            "insert_s": build_s,
            "recall_at_k": round(hits / (args.k * len(qs)), 4),
            "flat": pct(timed(lambda q: exact.query("p", q, args.k), qs)),
            "hnsw": pct(timed(lambda q: approx.query("p", q, args.k), qs)),
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
