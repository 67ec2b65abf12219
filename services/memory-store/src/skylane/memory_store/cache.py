"""The memory store's cache of decoded hit records: a bounded LRU over all pools, keyed by (pool, seq).

A hit is decoded once: its record's content (:class:`~skylane.schemas.MemoryEntry`, no embedding: the index
holds the vectors) is filled from the records an insert already holds and lazily from SQLite on a miss.
"""

from __future__ import annotations

from collections import OrderedDict

from skylane.schemas import MemoryEntry, MemoryRecord


class RecordCache:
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
        if type(rec) is not MemoryEntry:
            rec = self._d[key] = entry_of(rec)
        self._d.move_to_end(key)
        return rec

    def get_many(self, pool: str, seqs: list[int]) -> dict[int, MemoryEntry | None]:
        """``get`` of (pool, seq) for each of ``seqs`` (distinct), by seq: one call for a query's hits."""
        d, out, found = self._d, {}, 0
        get, to_end = d.get, d.move_to_end
        for seq in seqs:
            key = (pool, seq)
            rec = get(key)
            if rec is not None:
                found += 1
                if type(rec) is not MemoryEntry:  # an inserted record (a MemoryRecord), on its first hit
                    rec = d[key] = entry_of(rec)
                to_end(key)
            out[seq] = rec
        self.hits += found
        self.misses += len(out) - found
        return out

    def put(self, key: tuple[str, int], rec: MemoryEntry) -> None:
        if self.capacity <= 0:
            return
        self._d[key] = rec
        self._d.move_to_end(key)
        while len(self._d) > self.capacity:
            self._d.popitem(last=False)

    def put_inserted(self, pool: str, n0: int, records: list[MemoryRecord]) -> None:
        """The records of an insert, at seq n0, n0 + 1, …: only the newest ``capacity`` of a bulk insert would
        survive anyway."""
        for j in range(max(0, len(records) - self.capacity), len(records)):
            self.put((pool, n0 + j), records[j])

    def drop_pool(self, pool: str) -> None:
        for key in [k for k in self._d if k[0] == pool]:
            del self._d[key]

    def stats(self) -> dict[str, int]:
        return {"records": len(self), "capacity": self.capacity, "hits": self.hits, "misses": self.misses}


def entry_of(rec: MemoryRecord) -> MemoryEntry:
    """An inserted record's content as a hit carries it (no embedding). The record was validated when it
    arrived and its fields are MemoryEntry's, so the entry takes them as they are (a validated constructor
    cost ~8 µs a record, pydantic's model_construct more; this ~1 µs)."""
    e = _new_entry(MemoryEntry)
    fields = {**rec.__dict__, "embedding": []}
    _set(e, "__dict__", fields)
    _set(e, "__pydantic_fields_set__", set(fields))  # every field given, as to the constructor
    _set(e, "__pydantic_extra__", None)
    _set(e, "__pydantic_private__", None)
    return e


_new_entry = MemoryEntry.__new__
_set = object.__setattr__
