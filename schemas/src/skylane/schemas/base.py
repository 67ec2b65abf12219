"""Base classes shared by every message on the bus.

Every message carries ``schema_version``; messages that belong to an episode also carry
``episode_id`` and, where they refer to a moment of simulated time, ``tick``.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Self

from pydantic import BaseModel, ConfigDict, Field

from .columns import ColumnsEq
from .nodes import HAPS

SCHEMA_VERSION = "1.0"
#: The per-tick messages with array columns (:mod:`.columns`): ChannelStepRequest, NetworkState,
#: ObservationBatch, ActionBatch. 2.0: columns instead of lists of objects, node codes, tele (kind, target).
TICK_SCHEMA_VERSION = "2.0"

#: Episode ids appear inside Zenoh key expressions, so they must not contain ``/``, ``*``, ``$`` or ``#``.
EpisodeId = Annotated[
    str, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$", description="Episode id, safe inside a key expression.")
]
Tick = Annotated[int, Field(ge=0, description="Base slot index k; one tick = T_fast seconds of simulated time.")]
UavId = Annotated[int, Field(ge=0, description="UAV index 0..M-1 within an episode.")]
Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]

#: A node code (:mod:`.nodes`): terrestrial base stations are 0..B-1, the HAPS is nodes.HAPS (independent of B).
NodeId = Annotated[int, Field(ge=HAPS, description=f"Serving node: 0..B-1 = terrestrial BS, {HAPS} = HAPS.")]


class Model(BaseModel):
    """Strict pydantic base: unknown fields and non-finite floats are refused."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, populate_by_name=True)


class Message(Model):
    """Anything that crosses the bus."""

    schema_version: Literal["1.0"] = SCHEMA_VERSION


class EpisodeMessage(Message):
    """A message that belongs to one episode."""

    episode_id: EpisodeId


class TickMessage(EpisodeMessage):
    """A message that belongs to one tick of one episode."""

    tick: Tick


class TickColumns(ColumnsEq, TickMessage):
    """A per-tick message whose per-UAV data are array columns (:mod:`.columns`), schema 2.0."""

    schema_version: Literal["2.0"] = TICK_SCHEMA_VERSION  # type: ignore[assignment]

    @classmethod
    def build(cls, **values: Any) -> Self:
        """A message from this process's own values, without validation (receivers over the wire validate):
        the per-tick hot path. Fields left out take their defaults, as in ``model_construct``; it skips what
        ``model_construct`` also does (aliases), ~3× cheaper. Values under other names than the fields': it is
        ``model_construct``."""
        fields = cls.__pydantic_fields__  # not cls.model_fields: a deprecated class property on pydantic 2.11+
        if values.keys() == fields.keys():
            data = {k: values[k] for k in fields}  # field order, as validated
        elif values.keys() <= fields.keys():
            data = {}
            for k, f in fields.items():
                if k in values:
                    data[k] = values[k]
                elif not f.is_required():
                    data[k] = f.get_default(call_default_factory=True, validated_data=data)
        else:
            return cls.model_construct(**values)
        m = cls.__new__(cls)
        object.__setattr__(m, "__dict__", data)
        object.__setattr__(m, "__pydantic_fields_set__", set(values))
        object.__setattr__(m, "__pydantic_extra__", None)
        object.__setattr__(m, "__pydantic_private__", None)
        return m
