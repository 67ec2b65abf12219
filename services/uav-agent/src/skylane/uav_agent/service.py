"""The uav-agent service process: an :class:`~skylane.uav_agent.host.AgentHost` behind bus queryables.

Serves ``skylane/ep/*/host/<instance>/{assign,act,end}`` (AgentAssignment → EpisodeAck,
ObservationBatch → ActionBatch, EpisodeStop → EpisodeAck). The runtime's liveliness token
``skylane/alive/uav-agent/<instance>`` is how the episode runner finds this host.
"""

from __future__ import annotations

from pydantic import Field
from pydantic_settings import SettingsConfigDict

from skylane.bus import Bus
from skylane.cognition.memory_client import DECISION_MEMORY_TIMEOUT_S, MemoryBackend, make_memory
from skylane.runtime import Service, ServiceSettings, episode_scoped, run_service
from skylane.schemas import AgentAssignment, EpisodeStop, ObservationBatch, keys

from .host import AgentHost


class UavAgentSettings(ServiceSettings):
    model_config = SettingsConfigDict(env_prefix="SKYLANE_UAV_AGENT_", extra="forbid", env_nested_delimiter="__")

    memory: MemoryBackend = Field(
        default=MemoryBackend.bus,
        description="Where the agents' pools live: the memory-store service (bus) or this process.",
    )
    memory_timeout_s: float = Field(
        default=DECISION_MEMORY_TIMEOUT_S,
        gt=0,
        description="Deadline of one memory request (bus backend), seconds: past it the tier decides without "
        "memories, counted (memory_unavailable in metrics.json).",
    )
    checkpoint_dir: str = Field(default="runs/checkpoints", description="Where DDQN train mode saves checkpoints.")


class UavAgentService(Service):
    name = "uav-agent"

    def __init__(self, bus: Bus, settings: UavAgentSettings, host: AgentHost | None = None) -> None:
        super().__init__(bus, settings)
        self.host = host or AgentHost(
            settings.instance,
            make_memory(bus, settings.memory, settings.memory_timeout_s),
            checkpoint_dir=settings.checkpoint_dir,
        )

    def on_start(self) -> None:
        inst = self.instance
        self.bus.queryable(keys.host_any(inst, "assign"), AgentAssignment, episode_scoped(self.host.assign))
        self.bus.queryable(keys.host_any(inst, "act"), ObservationBatch, episode_scoped(self.host.act))
        self.bus.queryable(keys.host_any(inst, "end"), EpisodeStop, episode_scoped(self.host.end))
        self.drop_orphaned_episodes(
            self.host.episodes, lambda ep, why: self.host.end(EpisodeStop(episode_id=ep, reason=why))
        )

    def on_stop(self) -> None:
        self.host.close()

    def health_detail(self) -> dict:
        return self.host.stats()


def main(argv: list[str] | None = None) -> int:
    return run_service(UavAgentService, UavAgentSettings, argv)
