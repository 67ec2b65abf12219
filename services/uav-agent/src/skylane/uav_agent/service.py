"""The uav-agent service process: an :class:`~skylane.uav_agent.host.AgentHost` behind bus queryables.

Serves ``skylane/ep/*/host/<instance>/{assign,act,end}`` (AgentAssignment → EpisodeAck,
ObservationBatch → ActionBatch, EpisodeStop → EpisodeAck). The runtime's liveliness token
``skylane/alive/uav-agent/<instance>`` is how the episode runner finds this host.
"""

from __future__ import annotations

from enum import Enum

from pydantic import Field
from pydantic_settings import SettingsConfigDict

from skylane.bus import Bus
from skylane.cognition.memory import InProcessMemory, Memory
from skylane.runtime import Service, ServiceSettings, run_service
from skylane.schemas import AgentAssignment, EpisodeStop, ObservationBatch, keys

from .host import AgentHost


class MemoryBackend(str, Enum):
    inprocess = "inprocess"  # pools live in this process (lost when it exits)
    bus = "bus"  # the memory-store service's pools (skylane/memory/*)


class UavAgentSettings(ServiceSettings):
    model_config = SettingsConfigDict(env_prefix="SKYLANE_UAV_AGENT_", extra="forbid", env_nested_delimiter="__")

    memory: MemoryBackend = Field(default=MemoryBackend.inprocess, description="Where the agents' memory pools live.")
    memory_timeout_s: float = Field(default=5.0, gt=0, description="Per memory request (bus backend).")
    checkpoint_dir: str = Field(default="runs/checkpoints", description="Where DDQN train mode saves checkpoints.")


class UavAgentService(Service):
    name = "uav-agent"

    def __init__(self, bus: Bus, settings: UavAgentSettings, host: AgentHost | None = None) -> None:
        super().__init__(bus, settings)
        self.host = host or AgentHost(
            settings.instance, make_memory(bus, settings), checkpoint_dir=settings.checkpoint_dir
        )

    def on_start(self) -> None:
        inst = self.instance
        self.bus.queryable(keys.host_any(inst, "assign"), AgentAssignment, self._checked(self.host.assign))
        self.bus.queryable(keys.host_any(inst, "act"), ObservationBatch, self._checked(self.host.act))
        self.bus.queryable(keys.host_any(inst, "end"), EpisodeStop, self._checked(self.host.end))

    def on_stop(self) -> None:
        self.host.close()

    def health_detail(self) -> dict:
        return self.host.stats()

    @staticmethod
    def _checked(fn):
        """The episode id in the key must be the one in the message (a misrouted request is refused)."""

        def handler(msg, key: str):
            ep = keys.episode_of(key)
            if ep != msg.episode_id:
                raise ValueError(f"message for episode {msg.episode_id!r} sent on the key of episode {ep!r}")
            return fn(msg)

        return handler


def make_memory(bus: Bus, settings: UavAgentSettings) -> Memory:
    if settings.memory is MemoryBackend.bus:
        from skylane.cognition.memory_client import BusMemory

        return BusMemory(bus, timeout_s=settings.memory_timeout_s)
    return InProcessMemory()


def main(argv: list[str] | None = None) -> int:
    return run_service(UavAgentService, UavAgentSettings, argv)
