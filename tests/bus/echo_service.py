"""A tiny real service for the cross-process bus tests: echoes requests, forwards a topic, counts."""

from __future__ import annotations

import sys

from skylane.runtime import Service, ServiceSettings, run_service
from skylane.schemas import EpisodeAck, EpisodeQuery, EpisodeStop


class EchoService(Service):
    name = "echo"

    def on_start(self) -> None:
        self.forwarded = 0
        self.out = self.bus.publisher("test/out")
        self.bus.queryable("test/echo", EpisodeQuery, self._echo)
        self.bus.subscribe("test/in", EpisodeStop, self._forward)

    def _echo(self, q: EpisodeQuery, _key: str) -> EpisodeAck:
        if q.episode_id == "boom":
            raise RuntimeError("handler failure on purpose")
        if q.episode_id == "bad":
            raise ValueError("episode 'bad' is refused on purpose")
        return EpisodeAck(episode_id=q.episode_id, accepted=True, detail="echo")

    def _forward(self, msg: EpisodeStop, _key: str) -> None:
        self.forwarded += 1
        self.out.put(msg)

    def health_detail(self) -> dict:
        return {"forwarded": self.forwarded}


if __name__ == "__main__":
    sys.exit(run_service(EchoService, ServiceSettings))
