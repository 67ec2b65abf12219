"""The haps-meta service process: the :class:`~skylane.haps_meta.controller.MetaController` on the bus.

Serves ``skylane/ep/*/haps/reset`` (EpisodeStart → EpisodeAck), ``.../decide`` (HapsMetaObservation →
HapsDirective, with the decision's reflections and LLM exchanges: the sim publishes them) and ``.../end``
(EpisodeStop → EpisodeAck).
"""

from __future__ import annotations

from pydantic import Field
from pydantic_settings import SettingsConfigDict

from skylane.bus import Bus
from skylane.cognition.memory_client import DECISION_MEMORY_TIMEOUT_S, MemoryBackend, make_memory
from skylane.runtime import Service, ServiceSettings, episode_scoped, run_service
from skylane.schemas import EpisodeStart, EpisodeStop, HapsMetaObservation, keys

from .controller import MetaController


class HapsMetaSettings(ServiceSettings):
    model_config = SettingsConfigDict(env_prefix="SKYLANE_HAPS_META_", extra="forbid", env_nested_delimiter="__")

    memory: MemoryBackend = Field(
        default=MemoryBackend.bus,
        description="Where the 'haps' pool lives: the memory-store service (bus) or this process.",
    )
    memory_timeout_s: float = Field(
        default=DECISION_MEMORY_TIMEOUT_S,
        gt=0,
        description="Deadline of one memory request (bus backend), seconds: past it the tier decides without "
        "memories, counted (memory_unavailable in metrics.json).",
    )


class HapsMetaService(Service):
    name = "haps-meta"

    def __init__(self, bus: Bus, settings: HapsMetaSettings, controller: MetaController | None = None) -> None:
        super().__init__(bus, settings)
        self.controller = controller or MetaController(make_memory(bus, settings.memory, settings.memory_timeout_s))

    def on_start(self) -> None:
        c = self.controller
        self.bus.queryable(keys.haps_any("reset"), EpisodeStart, episode_scoped(c.reset))
        self.bus.queryable(keys.haps_any("decide"), HapsMetaObservation, episode_scoped(c.decide))
        self.bus.queryable(keys.haps_any("end"), EpisodeStop, episode_scoped(c.end))
        self.drop_orphaned_episodes(
            lambda: c.stats()["episodes"], lambda ep, why: c.end(EpisodeStop(episode_id=ep, reason=why))
        )

    def health_detail(self) -> dict:
        return self.controller.stats()


def main(argv: list[str] | None = None) -> int:
    return run_service(HapsMetaService, HapsMetaSettings, argv)
