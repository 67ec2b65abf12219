"""A misbehaving uav-agent host for the fault tests: it accepts UAVs, then answers every tick with a
message of the wrong schema (what a buggy or foreign client would send)."""

from __future__ import annotations

import sys

from skylane.runtime import Service, ServiceSettings, run_service
from skylane.schemas import AgentAssignment, EpisodeAck, EpisodeStop, ObservationBatch, keys


class RogueHost(Service):
    name = "uav-agent"

    def on_start(self) -> None:
        inst = self.instance
        self.bus.queryable(keys.host_any(inst, "assign"), AgentAssignment, self._assign)
        self.bus.queryable(keys.host_any(inst, "act"), ObservationBatch, self._act)
        self.bus.queryable(keys.host_any(inst, "end"), EpisodeStop, self._end)

    def _assign(self, a: AgentAssignment, _k: str) -> EpisodeAck:
        return EpisodeAck(episode_id=a.episode_id, accepted=True)

    def _act(self, b: ObservationBatch, _k: str) -> EpisodeAck:
        return EpisodeAck(episode_id=b.episode_id, accepted=True, detail="not an ActionBatch")

    def _end(self, s: EpisodeStop, _k: str) -> EpisodeAck:
        return EpisodeAck(episode_id=s.episode_id, accepted=True)


if __name__ == "__main__":
    sys.exit(run_service(RogueHost, ServiceSettings))
