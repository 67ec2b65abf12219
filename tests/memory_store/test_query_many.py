"""BusMemory's batched calls against the real memory-store: same answers as one call per pool."""

from __future__ import annotations

import numpy as np

from skylane.cognition.memory import InProcessMemory
from skylane.cognition.memory_client import BusMemory
from skylane.lab.stack import InProcessStack
from skylane.schemas import MemoryRecord


def rec(v: list[float], tag: str) -> MemoryRecord:
    return MemoryRecord(embedding=v, observation=tag, action="cruise", reward=[0.0, 1.0, 0.0, 0.0])


def test_query_many_and_insert_many_match_the_in_process_semantics(tmp_path) -> None:
    rng = np.random.default_rng(4)
    pools = {f"uav-{i}": [rec(rng.normal(size=6).tolist(), f"{i}-{j}") for j in range(40)] for i in range(5)}
    queries = [(p, rng.normal(size=6), 3) for p in pools] + [("uav-absent", rng.normal(size=6), 3)]
    ref = InProcessMemory()
    ref.insert_many(pools)
    over = {"memory-store": {"db_path": str(tmp_path / "m.sqlite")}}
    with InProcessStack(services=("memory-store",), settings_overrides=over) as stack:
        mem = BusMemory(stack.bus, timeout_s=5.0)
        mem.insert_many(pools)
        assert [mem.count(p) for p in pools] == [40] * 5
        got = mem.query_many(queries)
    want = ref.query_many(queries)
    assert [[h.record.observation for h in hits] for hits in got] == [
        [h.record.observation for h in hits] for hits in want
    ]
    assert got[-1] == [] and all(len(h) == 3 for h in got[:-1])
    for a, b in zip(got[:-1], want[:-1], strict=True):
        assert np.allclose([h.distance for h in a], [h.distance for h in b], atol=1e-5)
