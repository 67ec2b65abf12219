"""Episodic vector memory: records (o, a, R, o', c) with a normalized embedding φ(o)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from .base import EpisodeId, Message, Model

#: Pool names: 'haps' for the meta-controller, 'uav-<id>' per edge agent, or any [A-Za-z0-9_-] name.
PoolName = str
#: A pool name as a request field: it ends up in SQLite and in index file names, so it is checked here.
RequestPool = Annotated[PoolName, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")]
#: Top-K of one query.
TopK = Annotated[int, Field(ge=1, le=100)]
#: Items in one batch request: an LLM tick asks for one pool per UAV (tens), so this only bounds abuse.
MAX_BATCH_ITEMS = 1024


class MemoryEntry(Model):
    """A record as a hit carries it: the embedding only when the query asked for it (the agents read the
    text and the reward, never φ(o_i), and the embedding is about half of a hit's bytes)."""

    embedding: list[float] = Field(
        default_factory=list, description="φ(o): empty in a hit unless its query set with_embeddings."
    )
    observation: str = Field(description="The discretized observation T(o) as text.")
    action: str
    reward: list[float] = Field(description="Tier reward: R^HAPS (len 1) or the UAV reward vector.")
    next_observation: str = ""
    correction: str = Field(default="", max_length=600, description="c: reflection note, empty for positive exemplars.")
    episode_id: EpisodeId | None = None
    tick: int | None = Field(default=None, ge=0)


class MemoryRecord(MemoryEntry):
    """A stored record (insert, export): its embedding is required."""

    embedding: list[float] = Field(min_length=1, description="φ(o): normalized state embedding.")


class MemoryInsertItem(Model):
    """Records for one pool: the body of :class:`MemoryInsert`, and an item of :class:`MemoryInsertBatch`."""

    pool: RequestPool
    records: list[MemoryRecord] = Field(min_length=1)


class MemoryInsert(Message, MemoryInsertItem):
    pass


class MemoryInsertCount(Model):
    pool: PoolName
    inserted: int
    count: int = Field(description="Records in the pool after the insert.")


class MemoryInsertReply(Message, MemoryInsertCount):
    pass


class MemoryQueryItem(Model):
    """One top-K query: the body of :class:`MemoryQuery`, and an item of :class:`MemoryQueryBatch`."""

    pool: RequestPool
    embedding: list[float] = Field(min_length=1)
    k: TopK = 5
    missing_ok: bool = Field(
        default=False, description="An unknown pool answers no hits instead of an error (agents' first query)."
    )
    with_embeddings: bool = Field(default=False, description="Hits carry their records' embeddings too.")


class MemoryQuery(Message, MemoryQueryItem):
    pass


class MemoryHit(Model):
    distance: float = Field(ge=0, description="Euclidean distance ‖φ(o) − φ(o_i)‖₂.")
    record: MemoryEntry


class MemoryResult(Message):
    pool: PoolName
    hits: list[MemoryHit]


class MemoryPoolRequest(Message):
    """count / clear / export of one pool. Export pages through the pool with offset/limit (insertion order)."""

    pool: RequestPool
    offset: int = Field(default=0, ge=0, description="Export: first record (0 = oldest).")
    limit: int = Field(default=1000, ge=1, le=10000, description="Export: at most this many records per reply.")


class MemoryPoolReply(Message):
    pool: PoolName
    count: int
    records: list[MemoryRecord] | None = Field(default=None, description="Only for export.")


# --- batches: one request for many pools (an LLM tick retrieves and stores for every UAV at once) ---------


class MemoryQueryBatch(Message):
    """Several top-K queries answered by one reply, in order.

    A malformed item (pool name, K out of range, empty embedding) refuses the whole request
    (``invalid_request`` naming the item); an item the store cannot answer (wrong dimension for its pool,
    unknown pool without ``missing_ok``) gets its ``error`` and the other items are still answered.
    """

    items: list[MemoryQueryItem] = Field(min_length=1, max_length=MAX_BATCH_ITEMS)
    inserts: list[MemoryInsertItem] = Field(
        default_factory=list,
        max_length=MAX_BATCH_ITEMS,
        description="Records appended before any item is answered, as a MemoryInsertBatch would (one "
        "transaction, all or none; a refused insert refuses the request): an agent host stores the epochs it "
        "just closed and retrieves for the next ones in one round trip.",
    )


class MemoryResultItem(Model):
    pool: PoolName
    hits: list[MemoryHit] = Field(default_factory=list, description="Nearest first; empty when error is set.")
    error: str | None = Field(default=None, description="Why this item was not answered (None: answered).")


class MemoryResultBatch(Message):
    results: list[MemoryResultItem] = Field(description="One per query of the batch, in the same order.")


class MemoryInsertBatch(Message):
    """Records for several pools, committed in one SQLite transaction: all items or none.

    Every item is checked (dimension against its pool and within the batch) before anything is
    written, so a bad item refuses the whole batch with an error that names it.
    """

    items: list[MemoryInsertItem] = Field(min_length=1, max_length=MAX_BATCH_ITEMS)


class MemoryInsertBatchReply(Message):
    items: list[MemoryInsertCount] = Field(description="One per item of the batch, in the same order.")
