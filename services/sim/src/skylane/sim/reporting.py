"""What an episode reports: its outputs on disk (scenario.json, metrics.json, ticks.csv), the final summary,
the degraded flag's inputs, the reason a failed episode gives, and the tiers' reports (reflections, LLM
exchanges) on the bus."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from skylane.bus import Bus, BusError
from skylane.runtime.version import code_version
from skylane.schemas import (
    EpisodeState,
    EpisodeStatus,
    LlmExchange,
    NetworkState,
    Reflection,
    ScenarioConfig,
    keys,
)

from .degraded import degraded_reasons
from .metrics import EpisodeMetrics

log = logging.getLogger("skylane.sim.episode")

#: Seconds after a stop request by which the episode is reported stopped even if the tick in progress is
#: still waiting for a slow answer (an LLM tick's deadline is 120 s); the full final status follows.
STOP_GRACE_S = 1.0
#: The live status goes out once a simulated second, but in lockstep at most once per this many wall seconds:
#: an episode running 40× real time would otherwise publish (and every watcher decode) 40 statuses a second.
#: Real-time episodes publish every simulated second.
LIVE_STATUS_MIN_INTERVAL_S = 0.1
#: Which service answers a per-episode key's segment, for the reason an episode fails with.
_SERVICE_OF = {"channel": "channel", "haps": "haps-meta", "host": "uav-agent"}


@dataclass
class EpisodeResult:
    episode_id: str
    state: EpisodeState
    reason: str
    metrics: dict
    out_dir: Path | None


def report_tiers(
    bus: Bus, episode_id: str, metrics: EpisodeMetrics, reflections: list[Reflection], exchanges: list[LlmExchange]
) -> None:
    """The one route of both tiers' reports (a host's in its ActionBatch, haps-meta's in its HapsDirective):
    each reflection counted by tier (metrics.json ``reflections``) and published on ``events/reflection``,
    each LLM exchange published on ``events/llm``."""
    for r in reflections:
        metrics.reflections[r.tier] += 1
        bus.publish(keys.events(episode_id, "reflection"), r)
    for x in exchanges:
        bus.publish(keys.events(episode_id, "llm"), x)


def failure_reason(exc: Exception) -> str:
    """The reason a failed episode reports: a bus error on another service's key names that service
    ("channel lost: …"), anything else its type and message."""
    if isinstance(exc, BusError):
        parts = str(exc).split("/")
        for seg, svc in _SERVICE_OF.items():
            if seg in parts[3:5]:
                return f"{svc} lost: {exc}"
    return f"{type(exc).__name__}: {exc}"


def prepare_output(out_dir: Path, sc: ScenarioConfig) -> None:
    """Create the output directory and write the exact scenario first: an unwritable directory fails the
    episode at its start with the reason, not after it has flown."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "scenario.json").write_text(sc.model_dump_json(indent=2))
    except OSError as exc:
        raise RuntimeError(f"cannot write the episode's output directory {out_dir}: {exc}") from None


def write_outputs(metrics: EpisodeMetrics, out_dir: Path, summary: dict) -> str:
    """metrics.json and ticks.csv; the reason the episode fails when they cannot be written ('' if written)."""
    try:
        metrics.write(out_dir, summary)
    except OSError as exc:
        log.error("cannot write the episode's outputs", extra={"episode": out_dir.name, "error": str(exc)})
        return f"cannot write the episode's outputs to {out_dir}: {exc}"
    return ""


def live_counts(m: EpisodeMetrics | None) -> dict:
    """What :func:`.degraded.degraded_reasons` reads from a summary, taken from the running metrics."""
    if m is None:
        return {}
    return {
        "haps_fallbacks": m.haps_fallbacks,
        "memory_unavailable": m.memory_unavailable,
        "decision_outcomes": {tier: dict(c) for tier, c in m.outcomes.items()},
    }


@dataclass
class HoldRecord:
    """UAVs that flew the sim's hold-position law (:mod:`.hold`) at least once, and the UAV-ticks it flew."""

    uavs: set[int]
    uav_ticks: int = 0

    def add(self, ids: list[int]) -> None:
        self.uavs.update(ids)
        self.uav_ticks += len(ids)


def degraded_fields(summary: dict, hosts_lost, hold: HoldRecord, max_fallback_share: float) -> dict:
    """``degraded`` and ``degraded_reasons`` from what was counted so far (:mod:`.degraded`)."""
    reasons = degraded_reasons(
        summary,
        hosts_lost=hosts_lost,
        hold_uavs=hold.uavs,
        hold_uav_ticks=hold.uav_ticks,
        max_fallback_share=max_fallback_share,
    )
    return {"degraded": bool(reasons), "degraded_reasons": reasons[:50]}


def final_summary(
    m: EpisodeMetrics,
    sc: ScenarioConfig,
    *,
    wall_time_s: float,
    loop_s: float | None,
    setup_s: float,
    state: EpisodeState,
    reason: str,
    hold: HoldRecord,
) -> dict:
    """metrics.json's content: the metrics' summary and what the runner knows of the episode."""
    summary = m.summary(wall_time_s=wall_time_s, loop_s=loop_s)
    summary.update(setup_s=setup_s, state=state.value, reason=reason, scenario=sc.name, seed=sc.seed)
    summary["code_version"] = code_version().model_dump()  # the code that made these numbers
    return summary | {"hold_fallback": {"uavs": sorted(hold.uavs), "uav_ticks": hold.uav_ticks}}


class StatusReports:
    """The episode runner's status messages, its world and network publications, and its stop request (a
    base of :class:`.episode.EpisodeRunner`, which sets the attributes read here)."""

    #: time.monotonic() of the last live status (none yet: long ago)
    _status_at: float = -1e9

    def stop(self, reason: str = "stopped by request") -> None:
        """Stop at the next tick; reported stopped within STOP_GRACE_S even if this tick waits longer."""
        self._stop_reason = reason
        self._stop.set()
        t = threading.Timer(STOP_GRACE_S, self._stop_overdue)
        t.daemon = True
        t.start()

    def _live_status_due(self, realtime: bool) -> bool:
        """Whether a live status goes out at this simulated second (see LIVE_STATUS_MIN_INTERVAL_S)."""
        now = time.monotonic()
        if realtime or now - self._status_at >= LIVE_STATUS_MIN_INTERVAL_S:
            self._status_at = now
            return True
        return False

    def _stop_overdue(self) -> None:
        with self._final_lock:
            if self._final_status is not None:
                return
            st = self.status().model_copy(update={"state": EpisodeState.stopped, "reason": self._stop_reason})
            self._final_status, self.state = st, EpisodeState.stopped
        log.info("episode reported stopped before its tick ended", extra={"episode": self.ep, "tick": self.tick})
        self._publish_status(st)

    def status(self) -> EpisodeStatus:
        """The live status, or the final one once it went out."""
        return self._final_status if self._final_status is not None else self._status_of()

    def _status_of(self, summary: dict | None = None, reason: str = "", state: EpisodeState | None = None):
        """A status with the live metrics, or (``summary`` given) the final one with every event."""
        m = self.metrics
        return EpisodeStatus(
            episode_id=self.ep,
            state=state or self.state,
            tick=self.tick,
            total_ticks=self.sc.n_ticks,
            reason=reason,
            metrics=(m.live() if m else {}) if summary is None else summary,
            events=list(m.events if summary is not None else m.events[-20:]) if m else [],
            **self._degraded(live_counts(m) if summary is None else summary),
        )

    def _degraded(self, summary: dict) -> dict:
        lost = self.hosts.lost if hasattr(self, "hosts") else ()
        return degraded_fields(summary, lost, self.held, self.sc.agents.max_fallback_share)

    def _publish_status(self, st: EpisodeStatus) -> None:
        self.bus.publish(keys.status(self.ep), st)
        if self.on_status:
            self.on_status(st)

    def _publish(self, k: int, net: NetworkState) -> None:
        """Tick k's world state (built only when someone subscribes: a sweep has nobody) and network state."""
        if self.pub_world is None:
            return
        with self.metrics.timed("publish"):
            if self.pub_world.matching:
                self.pub_world.put(self.world.world_state(self.ep, k))
            self.pub_net.put(net)

    def _finish(self, wall_s: float, state: EpisodeState, reason: str) -> EpisodeResult:
        """The episode's end: metrics.json and ticks.csv written (an unwritable directory fails the episode),
        the final status published (it replaces an early 'stopped' one)."""
        summary, m = {}, self.metrics
        if m is not None:
            summary = final_summary(m, self.sc, wall_time_s=wall_s, loop_s=self.loop_s, setup_s=self.setup_s,
                                    state=state, reason=reason, hold=self.held)  # fmt: skip
            summary |= self._degraded(summary)
            unwritable = write_outputs(m, self.out_dir, summary)
            if unwritable:
                state, reason = EpisodeState.failed, unwritable
                summary["state"], summary["reason"] = state.value, reason
        final = self._status_of(summary, reason, state)
        with self._final_lock:
            self._final_status, self.state = final, state
        self._publish_status(final)
        log.info("episode ended", extra={"episode": self.ep, "state": state.value, "reason": reason})
        return EpisodeResult(self.ep, state, reason, summary, self.out_dir if m else None)
