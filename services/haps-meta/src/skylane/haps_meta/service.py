"""The haps-meta service process: the :class:`~skylane.haps_meta.controller.MetaController` on the bus.

Serves ``skylane/ep/*/haps/reset`` (EpisodeStart → EpisodeAck), ``.../decide`` (HapsMetaObservation →
HapsDirective) and ``.../end`` (EpisodeStop → EpisodeAck); publishes reflections on
``skylane/ep/<ep>/events/reflection`` and LLM exchanges on ``.../events/llm``.
"""

from __future__ import annotations

from enum import Enum

from pydantic import Field
from pydantic_settings import SettingsConfigDict

from skylane.bus import Bus
from skylane.cognition.memory import InProcessMemory, Memory
from skylane.runtime import Service, ServiceSettings, run_service
from skylane.schemas import EpisodeStart, EpisodeStop, HapsMetaObservation, keys

from .controller import MetaController


class MemoryBackend(str, Enum):
    inprocess = "inprocess"
    bus = "bus"


class HapsMetaSettings(ServiceSettings):
    model_config = SettingsConfigDict(env_prefix="SKYLANE_HAPS_META_", extra="forbid", env_nested_delimiter="__")

    memory: MemoryBackend = Field(default=MemoryBackend.inprocess, description="Where the 'haps' memory pool lives.")
    memory_timeout_s: float = Field(default=5.0, gt=0, description="Per memory request (bus backend).")


class HapsMetaService(Service):
    name = "haps-meta"

    def __init__(self, bus: Bus, settings: HapsMetaSettings, controller: MetaController | None = None) -> None:
        super().__init__(bus, settings)
        self.controller = controller or MetaController(make_memory(bus, settings))
        self.controller.on_reflection = lambda r: bus.publish(keys.events(r.episode_id, "reflection"), r)
        self.controller.on_exchange = lambda x: bus.publish(keys.events(x.episode_id, "llm"), x)

    def on_start(self) -> None:
        c = self.controller
        self.bus.queryable(keys.haps_any("reset"), EpisodeStart, _checked(c.reset))
        self.bus.queryable(keys.haps_any("decide"), HapsMetaObservation, _checked(c.decide))
        self.bus.queryable(keys.haps_any("end"), EpisodeStop, _checked(c.end))

    def health_detail(self) -> dict:
        return self.controller.stats()


def _checked(fn):
    """The episode id in the key must be the one in the message."""

    def handler(msg, key: str):
        ep = keys.episode_of(key)
        if ep != msg.episode_id:
            raise ValueError(f"message for episode {msg.episode_id!r} sent on the key of episode {ep!r}")
        return fn(msg)

    return handler


def make_memory(bus: Bus, settings: HapsMetaSettings) -> Memory:
    if settings.memory is MemoryBackend.bus:
        from skylane.cognition.memory_client import BusMemory

        return BusMemory(bus, timeout_s=settings.memory_timeout_s)
    return InProcessMemory()


def main(argv: list[str] | None = None) -> int:
    return run_service(HapsMetaService, HapsMetaSettings, argv)
