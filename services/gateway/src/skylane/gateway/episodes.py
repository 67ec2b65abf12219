"""Launching, tracking and stopping episodes: the gateway's side of the sim's control plane.

The manager turns API calls into bus requests (keys.ctl('start'|'stop'|'status')), follows each
episode's EpisodeStatus stream into the registry, and owns one recorder per episode it launched.
Errors are typed so the API can map them to status codes without guessing.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

from skylane.bus import Bus, BusError, RemoteError
from skylane.schemas import (
    EpisodeAck,
    EpisodeQuery,
    EpisodeStart,
    EpisodeState,
    EpisodeStatus,
    EpisodeStop,
    ScenarioConfig,
    keys,
)

from .reconcile import Reconciler
from .recorder import EpisodeRecorder
from .registry import ACTIVE, FINAL, EpisodeRecord, EpisodeRegistry
from .rerun_streams import drop_orphaned
from .settings import GatewaySettings

log = logging.getLogger("skylane.gateway.episodes")


class EpisodeError(Exception):
    """Base: ``status_code`` and a message that says what is wrong."""

    status_code = 400


class LimitExceeded(EpisodeError):
    status_code = 422


class TooManyEpisodes(EpisodeError):
    status_code = 429


class UnknownEpisode(EpisodeError):
    status_code = 404


class EpisodeConflict(EpisodeError):
    status_code = 409


class SimUnavailable(EpisodeError):
    status_code = 503


@dataclass
class _Live:
    """What the gateway holds for an episode it follows, from launch until its recorder is closed.

    ``released`` is set once the recorder's file is complete and its live port free; until then the entry
    stays (its slot is not handed out again and the recording is not served half-written)."""

    subscriber: object
    recorder: EpisodeRecorder | None = None
    slot: int | None = None
    closing: bool = False
    released: threading.Event = field(default_factory=threading.Event)


class EpisodeManager:
    def __init__(self, bus: Bus, registry: EpisodeRegistry, settings: GatewaySettings) -> None:
        self.bus, self.registry, self.settings = bus, registry, settings
        self._live: dict[str, _Live] = {}
        self._lock = threading.RLock()
        self.stats = {"launched": 0, "refused": 0, "status_messages": 0, "recordings": 0, "interrupted": 0}
        # The sims are asked about every running episode (skylane.gateway.reconcile); off: trust the messages.
        self.reconciler: Reconciler | None = None
        if settings.reconcile_period_s > 0:
            self.reconciler = Reconciler(
                bus, registry, self._apply, self._lost, period_s=settings.reconcile_period_s
            ).start()

    # --- launching ------------------------------------------------------------------------------
    def check_limits(self, sc: ScenarioConfig) -> None:
        s = self.settings
        if sc.n_uavs > s.max_uavs:
            raise LimitExceeded(f"n_uavs={sc.n_uavs} exceeds the gateway limit max_uavs={s.max_uavs}")
        if sc.duration_s > s.max_duration_s:
            raise LimitExceeded(
                f"duration_s={sc.duration_s} exceeds the gateway limit max_duration_s={s.max_duration_s}"
            )

    def launch(self, sc: ScenarioConfig, episode_id: str | None = None) -> EpisodeRecord:
        self.check_limits(sc)
        ep = episode_id or f"{sc.name[:40].replace('.', '-')}-{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(3)}"
        runs_dir = str(self.settings.runs_dir)
        with self._lock:
            active = self.registry.count_active()
            if active >= self.settings.max_concurrent_episodes:
                self.stats["refused"] += 1
                raise TooManyEpisodes(
                    f"{active} episodes queued or running; the gateway limit max_concurrent_episodes="
                    f"{self.settings.max_concurrent_episodes} is reached"
                )
            try:
                self.registry.create(ep, sc, runs_dir)
            except KeyError as exc:
                raise EpisodeConflict(str(exc.args[0])) from None
            live = self._follow(ep, sc, record=self.settings.record)
        try:
            ack = self.bus.request(
                keys.ctl("start"),
                EpisodeStart(episode_id=ep, scenario=sc, runs_dir=runs_dir),
                EpisodeAck,
                self.settings.sim_timeout_s,
            )
        except BusError as exc:
            self._finish(ep, EpisodeState.failed, f"the sim did not accept the episode: {exc}")
            raise SimUnavailable(f"the sim is not reachable on {keys.ctl('start')}: {exc}") from None
        if not ack.accepted:
            self._finish(ep, EpisodeState.failed, f"refused by the sim: {ack.detail}")
            self.stats["refused"] += 1
            raise TooManyEpisodes(f"the sim refused the episode: {ack.detail}")
        self.registry.update(ep, EpisodeState.running, reason="")
        self.stats["launched"] += 1
        log.info("episode launched", extra={"episode": ep, "recording": bool(live.recorder)})
        rec = self.registry.get(ep)
        assert rec is not None
        return rec

    def _follow(self, ep: str, sc: ScenarioConfig | None, record: bool) -> _Live:
        """Subscribe to the episode's status (and start its recorder) before the sim can publish."""
        recorder, slot = None, None
        if record:
            slot = self._free_slot()
            port = None
            if self.settings.rerun_grpc_port is not None and slot is not None:
                port = self.settings.rerun_grpc_port + slot
            recorder = EpisodeRecorder(
                self.bus,
                ep,
                Path(self.settings.runs_dir) / ep / "recording.rrd",
                grpc_port=port,
                scenario=sc,
                grpc_bind_ip=self.settings.rerun_bind_ip,
            )
            try:
                recorder.start()
                self.stats["recordings"] += 1
            except Exception:  # a taken port must not stop the episode: record to the file only
                log.exception("live recorder failed to start; recording to file only", extra={"episode": ep})
                recorder = EpisodeRecorder(
                    self.bus, ep, Path(self.settings.runs_dir) / ep / "recording.rrd", scenario=sc
                ).start()
                slot = None
        sub = self.bus.subscribe(keys.status(ep), EpisodeStatus, self._on_status)
        live = _Live(sub, recorder, slot)
        self._live[ep] = live
        return live

    def _free_slot(self) -> int | None:
        used = {lv.slot for lv in self._live.values()}
        return next((i for i in range(self.settings.max_concurrent_episodes) if i not in used), None)

    # --- following ------------------------------------------------------------------------------
    def _on_status(self, st: EpisodeStatus, _key: str) -> None:
        """A status message: progress is taken as it comes; a final state only once a sim confirms it (anyone
        can publish on the status key), which the reconciler asks for at once."""
        self.stats["status_messages"] += 1
        if st.state in FINAL and self.reconciler is not None:
            self.reconciler.confirm(st.episode_id)
            return
        self._apply(st)

    def _apply(self, st: EpisodeStatus) -> None:
        """An episode's status as its sim reports it."""
        self.registry.update(
            st.episode_id,
            st.state,
            reason=st.reason,
            tick=st.tick,
            total_ticks=st.total_ticks or None,
            metrics=st.metrics,
            events=st.events,
        )
        if st.state in FINAL:
            # The recorder's own subscriber may still hold the last messages: close it off the bus thread.
            threading.Thread(target=self._release, args=(st.episode_id,), daemon=True).start()

    def _lost(self, ep: str, reason: str) -> None:
        self._finish(ep, EpisodeState.failed, reason)

    def _finish(self, ep: str, state: EpisodeState, reason: str) -> None:
        self.registry.update(ep, state, reason=reason)
        self._release(ep)

    def _release(self, ep: str, wait_s: float = 2.0) -> None:
        """Stop following ``ep`` and close its recorder; the entry (and its live slot) goes only once the
        recorder is closed. Idempotent: a second caller while one is closing returns at once."""
        with self._lock:
            live = self._live.get(ep)
            if live is None or live.closing:
                return
            live.closing = True
        try:
            try:
                live.subscriber.undeclare()  # type: ignore[attr-defined]
            except Exception:
                pass
            if live.recorder is not None:
                live.recorder.wait_finished(wait_s)
                live.recorder.close()
                drop_orphaned()  # Rerun keeps a closed recording's stream and threads until told (rerun_streams)
        finally:
            with self._lock:
                if self._live.get(ep) is live:
                    del self._live[ep]
            live.released.set()

    def wait_released(self, ep: str, timeout_s: float) -> bool:
        """Wait until the gateway no longer holds ``ep`` (its recording complete); False on timeout."""
        live = self._live.get(ep)
        return live is None or live.released.wait(timeout_s)

    def recording_pending(self, ep: str) -> bool:
        """True while ``ep``'s recorder is open: its file is still being written."""
        live = self._live.get(ep)
        return live is not None and live.recorder is not None

    # --- queries --------------------------------------------------------------------------------
    def get(self, ep: str) -> EpisodeRecord:
        rec = self.registry.get(ep)
        if rec is None:
            raise UnknownEpisode(f"no episode {ep!r}")
        return rec

    def stop(self, ep: str, reason: str = "stopped through the gateway") -> EpisodeRecord:
        rec = self.get(ep)
        if rec.state in FINAL:
            raise EpisodeConflict(f"episode {ep!r} is already {rec.state.value}; only a running episode can be stopped")
        try:
            ack = self.bus.request(
                keys.ctl("stop"), EpisodeStop(episode_id=ep, reason=reason), EpisodeAck, self.settings.sim_timeout_s
            )
        except BusError as exc:
            if self.reconciler is not None and self.reconciler.check(ep) in FINAL:
                return self.get(ep)  # its sim is gone: the episode is marked failed ("sim lost") now
            raise SimUnavailable(f"the sim did not answer the stop request: {exc}") from None
        if not ack.accepted:
            raise EpisodeConflict(f"the sim refused to stop {ep!r}: {ack.detail}")
        return self.get(ep)

    def live_episodes(self) -> list[str]:
        return sorted(self._live)

    def live_recorder(self, ep: str) -> EpisodeRecorder | None:
        """The recorder of an episode still recording (None once it is closing)."""
        live = self._live.get(ep)
        return live.recorder if live is not None and not live.closing else None

    def viewer(self, ep: str, api_base: str) -> dict:
        """Links for the web viewer: live gRPC while the episode runs, the saved .rrd otherwise."""
        rec = self.get(ep)
        s = self.settings
        host = s.viewer_host()
        recorder = self.live_recorder(ep)
        live = recorder is not None and recorder.grpc_port is not None and rec.state in ACTIVE
        source = (
            f"rerun+http://{host}:{recorder.grpc_port}/proxy"
            if live and recorder is not None
            else f"{api_base.rstrip('/')}/episodes/{ep}/recording.rrd"
        )
        web = f"http://{host}:{s.rerun_web_port}/?url={quote(source, safe='')}" if s.rerun_web_port else None
        return {"episode_id": ep, "live": live, "source_url": source, "viewer_url": web, "state": rec.state.value}

    # --- restart recovery -----------------------------------------------------------------------
    def recover(self) -> None:
        """Reconcile episodes a previous gateway left queued/running with what the sim knows."""
        for rec in self.registry.unfinished():
            try:
                st = self.bus.request(
                    keys.ctl("status"), EpisodeQuery(episode_id=rec.id), EpisodeStatus, self.settings.sim_timeout_s
                )
            except RemoteError as exc:
                self._interrupt(rec.id, f"gateway restarted and the sim does not know the episode ({exc.detail})")
                continue
            except BusError as exc:
                self._interrupt(rec.id, f"gateway restarted and the sim did not answer ({exc})")
                continue
            if st.state in FINAL:
                self._apply(st)
            else:
                # Still running in the sim: follow it again (its recording was the old gateway's).
                with self._lock:
                    self._follow(rec.id, self.registry.scenario(rec.id), record=False)
                self._apply(st)
                log.info("re-attached to a running episode", extra={"episode": rec.id})

    def _interrupt(self, ep: str, reason: str) -> None:
        self.stats["interrupted"] += 1
        self.registry.update(ep, EpisodeState.interrupted, reason=reason)
        log.warning("episode marked interrupted", extra={"episode": ep, "reason": reason})

    def close(self) -> None:
        if self.reconciler is not None:
            self.reconciler.close()
        for ep in list(self._live):
            self._release(ep, wait_s=0.0)
        for ep, live in list(self._live.items()):  # releases in progress on other threads: let them finish
            if not live.released.wait(10.0):
                log.warning("recorder still closing at shutdown", extra={"episode": ep})
