"""A HAPS tick: the channel's meta-observation → haps-meta's Offload / Recall / Idle → the channel applies it,
before any UAV decides. A missing directive is Idle (counted in haps_fallbacks); a haps-meta that restarted
and lost the episode is reset and asked again."""

from __future__ import annotations

from skylane.bus import Bus, BusError, RemoteError
from skylane.schemas import (
    EpisodeAck,
    EpisodeStart,
    HapsActionKind,
    HapsDirective,
    HapsMetaObservation,
    NetworkState,
    TickRequest,
    keys,
)

from .metrics import EpisodeMetrics
from .reporting import report_tiers


class HapsRound:
    """The HAPS tier's side of one episode (the runner's thread only); ``q_meta``/``q_apply``: the channel's
    queriers of its meta and apply ops."""

    def __init__(self, bus: Bus, start: EpisodeStart, metrics: EpisodeMetrics, q_meta, q_apply) -> None:
        self.bus, self.start, self.ep, self.m = bus, start, start.episode_id, metrics
        self.q_meta, self.q_apply = q_meta, q_apply
        self.deadline_s = start.scenario.haps.decision_deadline_s

    def reset(self) -> EpisodeAck:
        """haps-meta takes the episode (its EpisodeStart) or says why not."""
        return self.bus.request(keys.haps(self.ep, "reset"), self.start, EpisodeAck, 10.0)

    def decide(self, k: int, net: NetworkState) -> tuple[HapsDirective, NetworkState]:
        """Tick k's directive and the network state after it (``net`` itself when Idle)."""
        m = self.m
        with m.timed("haps"):
            meta = self.q_meta.request(TickRequest(episode_id=self.ep, tick=k), HapsMetaObservation)
            try:
                directive = self._ask(k, meta)
            except BusError as exc:
                m.haps_fallbacks += 1
                m.events.append(f"tick {k}: HAPS directive missing ({exc}); Idle")
                directive = HapsDirective(
                    episode_id=self.ep, tick=k, action=HapsActionKind.idle, source="fallback", rationale=str(exc)[:300]
                )
        m.haps_actions[directive.action.value] += 1
        m.add_outcomes("haps", {directive.source: 1})
        if directive.memory_unavailable:
            m.memory_unavailable["haps"] += 1
        if directive.reflections or directive.exchanges:
            report_tiers(self.bus, self.ep, m, directive.reflections, directive.exchanges)
            directive = directive.model_copy(update={"reflections": [], "exchanges": []})  # published once
        self.bus.publish(keys.events(self.ep, "haps"), directive)
        if directive.action is not HapsActionKind.idle:
            net = self.q_apply.request(directive, NetworkState)
        return directive, net

    def _ask(self, k: int, meta: HapsMetaObservation) -> HapsDirective:
        key = keys.haps(self.ep, "decide")
        try:
            return self.bus.request(key, meta, HapsDirective, self.deadline_s)
        except RemoteError as exc:
            if "was not reset" not in exc.detail:
                raise
        # haps-meta restarted and lost the episode: reset it there (its policy starts afresh) and ask again
        ack = self.reset()
        if not ack.accepted:
            raise RemoteError(keys.haps(self.ep, "reset"), "refused", ack.detail)
        self.m.events.append(f"tick {k}: haps-meta had lost the episode (restarted?); reset it again")
        return self.bus.request(key, meta, HapsDirective, self.deadline_s)
