"""The channel service process: settings and bus wiring around the library.

Queryables (``keys.channel_any(op)``, one episode per key prefix):
  reset  ChannelReset  → ChannelInfo         new per-episode model (replaces an existing one)
  step   ChannelStepRequest → NetworkState   tick k: tele actions of k−1, then links at the k positions
  meta   TickRequest   → HapsMetaObservation from the latest step
  apply  HapsDirective → NetworkState        Offload / Recall / Idle on the latest tick, recomputed
  info   TickRequest   → ChannelInfo
  end    EpisodeStop   → EpisodeAck          drop the episode's state (accepted=False if it was unknown)
Bad input raises ValueError (the bus answers ``bad_request`` with the message); it is counted per op.
"""

from __future__ import annotations

import logging
import threading
from collections import Counter, OrderedDict
from dataclasses import dataclass, field

from pydantic import Field
from pydantic_settings import SettingsConfigDict

from skylane.runtime import Service, ServiceSettings, run_service
from skylane.schemas import (
    ChannelConfig,
    EpisodeAck,
    EpisodeStop,
    HapsDirective,
    HapsMetaObservation,
    TickRequest,
    keys,
)
from skylane.schemas.network import ChannelInfo, ChannelReset, ChannelStepRequest, NetworkState

from .model import ChannelModel

log = logging.getLogger("skylane.channel")


class ChannelSettings(ServiceSettings):
    model_config = SettingsConfigDict(env_prefix="SKYLANE_CHANNEL_", extra="forbid", env_nested_delimiter="__")

    max_episodes: int = Field(
        default=64, ge=1, description="Episodes kept at once; resetting one more evicts the least recently used."
    )


@dataclass
class _Episode:
    model: ChannelModel
    lock: threading.Lock = field(default_factory=threading.Lock)
    last_tick: int | None = None
    last_state: NetworkState | None = None


class ChannelService(Service):
    name = "channel"

    def __init__(self, bus, settings: ChannelSettings) -> None:
        super().__init__(bus, settings)
        self.max_episodes = settings.max_episodes
        self._episodes: OrderedDict[str, _Episode] = OrderedDict()
        self._lock = threading.Lock()
        self.served: Counter[str] = Counter()
        self.refused: Counter[str] = Counter()
        self.last_refusal = ""
        self.evicted = 0

    # --- lifecycle --------------------------------------------------------------------------------
    def on_start(self) -> None:
        # A first model compiles the kernels (seconds with an empty numba cache, as on a fresh clone) or loads
        # them: before the service announces itself, not inside an episode's reset and its deadline.
        ChannelModel(ChannelConfig(), 1)
        ops = {
            "reset": (ChannelReset, self.handle_reset),
            "step": (ChannelStepRequest, self.handle_step),
            "meta": (TickRequest, self.handle_meta),
            "apply": (HapsDirective, self.handle_apply),
            "info": (TickRequest, self.handle_info),
            "end": (EpisodeStop, self.handle_end),
        }
        for op, (model, fn) in ops.items():
            self.bus.queryable(keys.channel_any(op), model, self._counted(op, fn))
        self.drop_orphaned_episodes(
            self._episode_ids, lambda ep, why: self.handle_end(EpisodeStop(episode_id=ep, reason=why))
        )

    def _episode_ids(self) -> list[str]:
        with self._lock:
            return list(self._episodes)

    def health_detail(self) -> dict:
        with self._lock:
            eps = {k: e.last_tick for k, e in self._episodes.items()}
        return {
            "episodes": len(eps),
            "episode_ticks": dict(list(eps.items())[-16:]),
            "served": dict(self.served),
            "refused": dict(self.refused),
            "last_refusal": self.last_refusal,
            "evicted": self.evicted,
        }

    def _counted(self, op: str, fn):
        def handler(req, key: str):
            try:
                ep = keys.episode_of(key)
                if ep != req.episode_id:
                    raise ValueError(f"request for episode {req.episode_id!r} sent on the key of episode {ep!r}")
                out = fn(req)
            except ValueError as exc:
                self.refused[op] += 1
                self.last_refusal = f"{op}: {exc}"[:300]
                log.warning("refused request", extra={"op": op, "key": key, "error": str(exc)})
                raise
            self.served[op] += 1
            return out

        return handler

    def _episode(self, episode_id: str) -> _Episode:
        with self._lock:
            ep = self._episodes.get(episode_id)
            if ep is None:
                raise ValueError(f"unknown episode {episode_id!r}: send channel/reset first")
            self._episodes.move_to_end(episode_id)
            return ep

    # --- handlers (plain methods, so they can be called without a bus) ---------------------------
    def handle_reset(self, req: ChannelReset) -> ChannelInfo:
        if req.tick != 0:
            raise ValueError(f"reset must be sent with tick 0, got {req.tick}")
        ep = _Episode(ChannelModel(req.config, req.n_uavs, req.seed))
        with self._lock:
            self._episodes.pop(req.episode_id, None)
            self._episodes[req.episode_id] = ep
            while len(self._episodes) > self.max_episodes:
                old, _ = self._episodes.popitem(last=False)
                self.evicted += 1
                log.info("evicted episode", extra={"episode": old})
        return ep.model.info(req.episode_id, 0)

    def handle_step(self, req: ChannelStepRequest) -> NetworkState:
        ep = self._episode(req.episode_id)
        m = ep.model.n_uavs
        if len(req.positions_m) != m:
            raise ValueError(f"positions_m has {len(req.positions_m)} UAVs, episode {req.episode_id!r} has {m}")
        if req.active is not None and len(req.active) != m:
            raise ValueError(f"active has {len(req.active)} entries, episode {req.episode_id!r} has {m} UAVs")
        with ep.lock:
            if ep.last_tick is not None and req.tick == ep.last_tick and ep.last_state is not None:
                return ep.last_state  # a retried request: the tick was already applied, answer it again
            if ep.last_tick is not None and req.tick < ep.last_tick:
                raise ValueError(f"tick {req.tick} is before the last stepped tick {ep.last_tick}")
            ep.model.step_arrays(req.positions_m, req.tele_kind, req.tele_target, req.active)
            ep.last_tick = req.tick
            ep.last_state = ep.model.to_message(req.episode_id, req.tick)
            return ep.last_state

    def _check_latest(self, ep: _Episode, tick: int, what: str) -> None:
        if ep.last_tick is None:
            raise ValueError(f"{what}: no tick has been stepped yet in this episode")
        if tick != ep.last_tick:
            raise ValueError(f"{what}: tick {tick} is not the latest stepped tick {ep.last_tick}")

    def handle_meta(self, req: TickRequest) -> HapsMetaObservation:
        ep = self._episode(req.episode_id)
        with ep.lock:
            self._check_latest(ep, req.tick, "meta")
            return ep.model.meta_observation(req.episode_id, req.tick)

    def handle_apply(self, req: HapsDirective) -> NetworkState:
        ep = self._episode(req.episode_id)
        with ep.lock:
            self._check_latest(ep, req.tick, "apply")
            ep.model.apply_haps(req)
            ep.last_state = ep.model.to_message(req.episode_id, req.tick)
            return ep.last_state

    def handle_info(self, req: TickRequest) -> ChannelInfo:
        return self._episode(req.episode_id).model.info(req.episode_id, req.tick)

    def handle_end(self, req: EpisodeStop) -> EpisodeAck:
        with self._lock:
            ep = self._episodes.pop(req.episode_id, None)
        detail = f"ended after tick {ep.last_tick}" if ep is not None else "unknown episode (nothing to end)"
        return EpisodeAck(episode_id=req.episode_id, accepted=ep is not None, detail=detail)


def main(argv: list[str] | None = None) -> int:
    return run_service(ChannelService, ChannelSettings, argv)
