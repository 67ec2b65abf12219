"""How both tiers use their :class:`~skylane.cognition.memory.Memory`: advisorily.

Memory helps a decision but never stops one: a store that is down, refuses, or passes the deciding tier's
``memory_timeout_s`` costs a warning and a count in the tier's ``totals`` (``memory_errors`` per failed
request, ``memory_unavailable`` per decision made without memories, ``memory_inserts`` per stored
record), and the tier decides without memories.
"""

from __future__ import annotations

import logging
from collections import Counter

from skylane.schemas import MemoryHit, MemoryRecord

from .memory import Memory


def insert(memory: Memory, records: dict[str, list[MemoryRecord]], totals: Counter, log: logging.Logger) -> None:
    """Store ``records`` (pool → records) in one request; a failure is counted and logged, not raised."""
    if not records:
        return
    try:
        memory.insert_many(records)
        totals["memory_inserts"] += sum(len(r) for r in records.values())
    except Exception as exc:  # memory is advisory: a dead store must not stop the agents
        totals["memory_errors"] += 1
        log.warning("memory insert failed", extra={"pools": len(records), "error": str(exc)})


def query_many(
    memory: Memory,
    requests: list[tuple[str, list[float], int]],
    totals: Counter,
    log: logging.Logger,
    inserts: dict[str, list[MemoryRecord]] | None = None,
) -> list[list[MemoryHit]] | None:
    """The hits of each (pool, embedding, k), after storing ``inserts``, in one round trip; None when the
    memory failed (the ``len(requests)`` decisions go without memories: counted in ``memory_unavailable``)."""
    try:
        hits = memory.query_many(requests, inserts=inserts)
    except Exception as exc:  # memory is advisory: decide without it (past memory_timeout_s: the same)
        totals["memory_errors"] += 1
        totals["memory_unavailable"] += len(requests)
        log.warning(
            "memory query failed; deciding without memories", extra={"queries": len(requests), "error": str(exc)}
        )
        return None
    if inserts:
        totals["memory_inserts"] += sum(len(r) for r in inserts.values())
    return hits
