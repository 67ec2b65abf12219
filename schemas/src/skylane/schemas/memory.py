"""Episodic vector memory: records (o, a, R, o', c) with a normalized embedding φ(o)."""

from __future__ import annotations

from pydantic import Field

from .base import EpisodeId, Message, Model

#: Pool names: 'haps' for the meta-controller, 'uav-<id>' per edge agent, or any [A-Za-z0-9_-] name.
PoolName = str


class MemoryRecord(Model):
    embedding: list[float] = Field(min_length=1, description="φ(o): normalized state embedding.")
    observation: str = Field(description="The discretized observation T(o) as text.")
    action: str
    reward: list[float] = Field(description="Tier reward: R^HAPS (len 1) or the UAV reward vector.")
    next_observation: str = ""
    correction: str = Field(default="", max_length=600, description="c: reflection note, empty for positive exemplars.")
    episode_id: EpisodeId | None = None
    tick: int | None = Field(default=None, ge=0)


class MemoryInsert(Message):
    pool: PoolName = Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")
    records: list[MemoryRecord] = Field(min_length=1)


class MemoryInsertReply(Message):
    pool: PoolName
    inserted: int
    count: int = Field(description="Records in the pool after the insert.")


class MemoryQuery(Message):
    pool: PoolName = Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")
    embedding: list[float] = Field(min_length=1)
    k: int = Field(default=5, ge=1, le=100)
    missing_ok: bool = Field(
        default=False, description="An unknown pool answers no hits instead of an error (agents' first query)."
    )


class MemoryHit(Model):
    distance: float = Field(ge=0, description="Euclidean distance ‖φ(o) − φ(o_i)‖₂.")
    record: MemoryRecord


class MemoryResult(Message):
    pool: PoolName
    hits: list[MemoryHit]


class MemoryPoolRequest(Message):
    """count / clear / export of one pool. Export pages through the pool with offset/limit (insertion order)."""

    pool: PoolName = Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")
    offset: int = Field(default=0, ge=0, description="Export: first record (0 = oldest).")
    limit: int = Field(default=1000, ge=1, le=10000, description="Export: at most this many records per reply.")


class MemoryPoolReply(Message):
    pool: PoolName
    count: int
    records: list[MemoryRecord] | None = Field(default=None, description="Only for export.")
