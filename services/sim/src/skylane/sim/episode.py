"""The episode runner: the sim is the clock (../shared/design.md, "The tick").

For tick k (lockstep):
  1. channel: network state for k from positions x(k) and the tele actions decided at k−1;
     this also completes the reward of tick k−1 (its WR and handover flags are those of k);
  2. on HAPS ticks: meta-observation → haps-meta decides Offload/Recall/Idle → channel applies it,
     before any UAV decides;
  3. every agent host gets only its own UAVs' partial observations (noisy kinematics, neighbours,
     serving link, last reward, HAPS directive naming it) and answers with RPMs + tele actions;
     a host that misses the deadline gets the safe fallback (hover RPMs, keep association), counted; a UAV
     with no controller (its host lost, dropped or missing again and again) flies the sim's hold-position
     law (:mod:`.hold`) until a host takes it over, and the episode is marked degraded (:mod:`.degraded`);
  4. physics integrates one slot; safety events for k are recorded.

Real-time mode paces the same loop on the wall clock (× speed factor); a host that has not answered
by the end of its tick flies its last RPMs.

Every tier is reached through the bus only, so this code is the same whether the tiers are processes,
containers, or services sharing one session.
"""

from __future__ import annotations

import gc
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skylane.bus import Bus, BusError, InvalidReply, LiveSet, RemoteError
from skylane.runtime.version import code_version
from skylane.schemas import (
    ActionBatch,
    ChannelInfo,
    ChannelReset,
    ChannelStepRequest,
    EpisodeAck,
    EpisodeMode,
    EpisodeStart,
    EpisodeState,
    EpisodeStatus,
    EpisodeStop,
    HapsActionKind,
    HapsDirective,
    HapsMetaObservation,
    NetworkState,
    TickRequest,
    keys,
)
from skylane.schemas.base import TICK_SCHEMA_VERSION
from skylane.schemas.network import TELE_STAY
from skylane.schemas.nodes import NO_NODE

from .degraded import degraded_reasons
from .hold import HoldLaw
from .hosts import ASSIGN_TIMEOUT_S, HostPool, Unanswering, host_live_set
from .metrics import EpisodeMetrics, UavSeries
from .obs_messages import TickObservations
from .rewards import collided_mask, mission_lengths, uav_rewards
from .world import World, warm_up

log = logging.getLogger("skylane.sim.episode")

#: Consecutive missed deadlines after which a host is treated as dead and its UAVs reassigned.
MAX_MISSES = 3
#: The same in real-time mode, where a tick's deadline is what is left of its wall-clock slot (20 = 1 s at
#: 0.05 s ticks and speed 1): a host that misses that long has stopped flying its UAVs.
MAX_MISSES_REALTIME = 20
#: Consecutive misses of a host after which its UAVs fly the hold-position law instead of the fallback RPMs.
HOLD_AFTER_MISSES = 2
#: Seconds after a stop request by which the episode is reported stopped even if the tick in progress is
#: still waiting for a slow answer (an LLM tick's deadline is 120 s); the full final status follows.
STOP_GRACE_S = 1.0


class EpisodeStopped(Exception):
    pass


#: Which service answers a per-episode key's segment, for the reason an episode fails with.
_SERVICE_OF = {"channel": "channel", "haps": "haps-meta", "host": "uav-agent"}


def _failure_reason(exc: Exception) -> str:
    """The reason a failed episode reports: a bus error on another service's key names that service
    ("channel lost: …"), anything else its type and message."""
    if isinstance(exc, BusError):
        parts = str(exc).split("/")
        for seg, svc in _SERVICE_OF.items():
            if seg in parts[3:5]:
                return f"{svc} lost: {exc}"
    return f"{type(exc).__name__}: {exc}"


@dataclass
class EpisodeResult:
    episode_id: str
    state: EpisodeState
    reason: str
    metrics: dict
    out_dir: Path | None


@dataclass
class _Pending:
    """A tick that has flown, waiting for the next network state to complete its reward and metrics row."""

    tick: int
    active: np.ndarray
    step: object  # the world's StepEvents
    terms: tuple
    fallbacks: int
    misses: int
    directive: HapsDirective | None


class EpisodeRunner:
    """Runs one episode to its end. ``run()`` blocks; ``stop()`` may be called from any thread."""

    def __init__(
        self,
        bus: Bus,
        start: EpisodeStart,
        *,
        on_status: Callable[[EpisodeStatus], None] | None = None,
        publish_world: bool = True,
        live: LiveSet | None = None,
        unanswering: Unanswering | None = None,
        assign_timeout_s: float = ASSIGN_TIMEOUT_S,
    ) -> None:
        self.bus = bus
        self.start = start
        self.sc = start.scenario
        self.ep = start.episode_id
        self.on_status = on_status
        self.publish_world = publish_world
        self.live = live
        self.unanswering = unanswering
        self.assign_timeout_s = assign_timeout_s
        self._stop = threading.Event()
        self._stop_reason = ""
        self.state = EpisodeState.queued
        self.tick = 0
        self.metrics: EpisodeMetrics | None = None
        self.out_dir = Path(start.runs_dir) / self.ep
        self.setup_s = 0.0
        self.loop_s: float | None = None
        self._hold_uavs: set[int] = set()  # UAVs that flew the hold-position law at least once
        self._hold_uav_ticks = 0
        self._final_lock = threading.Lock()
        self._final_sent = False  # a stopped status went out before the loop ended (stop())
        self._final_status: EpisodeStatus | None = None

    # ------------------------------------------------------------------------------------------
    def stop(self, reason: str = "stopped by request") -> None:
        """Stop at the next tick; reported stopped within STOP_GRACE_S even if this tick waits longer."""
        self._stop_reason = reason
        self._stop.set()
        t = threading.Timer(STOP_GRACE_S, self._stop_overdue)
        t.daemon = True
        t.start()

    def _stop_overdue(self) -> None:
        with self._final_lock:
            if self._final_sent:
                return
            st = self.status().model_copy(update={"state": EpisodeState.stopped, "reason": self._stop_reason})
            self._final_status, self.state, self._final_sent = st, EpisodeState.stopped, True
        log.info("episode reported stopped before its tick ended", extra={"episode": self.ep, "tick": self.tick})
        self._publish_status(st)

    def status(self) -> EpisodeStatus:
        if self._final_status is not None:  # ended (or reported stopped): the final word
            return self._final_status
        return EpisodeStatus(
            episode_id=self.ep,
            state=self.state,
            tick=self.tick,
            total_ticks=self.sc.n_ticks,
            metrics=self.metrics.live() if self.metrics else {},
            events=list(self.metrics.events[-20:]) if self.metrics else [],
            **self._degraded(self._live_counts()),
        )

    def _publish_status(self, st: EpisodeStatus) -> None:
        self.bus.publish(keys.status(self.ep), st)
        if self.on_status:
            self.on_status(st)

    # ------------------------------------------------------------------------------------------
    def run(self) -> EpisodeResult:
        t0 = time.monotonic()
        self.state = EpisodeState.running
        # The outcome is held back here and becomes self.state only with the final status: until then a
        # status query sees the episode running (its teardown may still ask the services for seconds).
        state, reason = EpisodeState.failed, ""
        try:
            self._setup()
            self._publish_status(self.status())
            self.setup_s = time.monotonic() - t0
            self._loop()
            self.loop_s = time.monotonic() - t0 - self.setup_s
            if self._stop.is_set():
                state, reason = EpisodeState.stopped, self._stop_reason
            else:
                state, reason = EpisodeState.completed, self._end_reason
        except EpisodeStopped:
            state, reason = EpisodeState.stopped, self._stop_reason
        except Exception as exc:
            log.exception("episode failed", extra={"episode": self.ep, "tick": self.tick})
            state, reason = EpisodeState.failed, _failure_reason(exc)
        finally:
            try:
                self._teardown()
            except Exception:  # the episode's end must still be reported
                log.exception("episode teardown failed", extra={"episode": self.ep})
        summary = {}
        if self.metrics is not None:
            summary = self.metrics.summary(wall_time_s=time.monotonic() - t0, loop_s=self.loop_s)
            summary["setup_s"] = self.setup_s
            summary["state"] = state.value
            summary["reason"] = reason
            summary["scenario"] = self.sc.name
            summary["seed"] = self.sc.seed
            summary["code_version"] = code_version().model_dump()  # the code that made these numbers
            summary.update(self._degraded(summary))
            summary["hold_fallback"] = {"uavs": sorted(self._hold_uavs), "uav_ticks": self._hold_uav_ticks}
            unwritable = self._write_outputs(summary)
            if unwritable:
                state, reason = EpisodeState.failed, unwritable
                summary["state"], summary["reason"] = state.value, reason
        final = EpisodeStatus(
            episode_id=self.ep,
            state=state,
            tick=self.tick,
            total_ticks=self.sc.n_ticks,
            reason=reason,
            metrics=summary,
            events=list(self.metrics.events) if self.metrics else [],
            **self._degraded(summary),
        )
        with self._final_lock:
            self._final_status, self.state, self._final_sent = final, state, True
        self._publish_status(final)
        log.info("episode ended", extra={"episode": self.ep, "state": self.state.value, "reason": reason})
        return EpisodeResult(self.ep, self.state, reason, summary, self.out_dir if self.metrics else None)

    def _prepare_output(self) -> None:
        """Create the output directory and write the exact scenario first: an unwritable directory fails the
        episode at its start with the reason, not after it has flown."""
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            (self.out_dir / "scenario.json").write_text(self.sc.model_dump_json(indent=2))
        except OSError as exc:
            raise RuntimeError(f"cannot write the episode's output directory {self.out_dir}: {exc}") from None

    def _write_outputs(self, summary: dict) -> str:
        """metrics.json and ticks.csv; the reason the episode fails when they cannot be written ('' if written)."""
        try:
            self.metrics.write(self.out_dir, summary)
        except OSError as exc:
            log.error("cannot write the episode's outputs", extra={"episode": self.ep, "error": str(exc)})
            return f"cannot write the episode's outputs to {self.out_dir}: {exc}"
        return ""

    # ------------------------------------------------------------------------------------------
    def _setup(self) -> None:
        sc = self.sc
        self._prepare_output()
        warm_up(sc.sim.backend, sc.sim.drone_model)
        self.world = World(sc.sim, sc.n_uavs, sc.seed)
        if sc.sim.missions is not None:
            self.world.reset(
                sc.seed,
                origins_m=np.array([m.origin_m for m in sc.sim.missions]),
                targets_m=np.array([m.target_m for m in sc.sim.missions]),
            )
        self.obs_rng = np.random.default_rng([sc.seed, 1])
        ch_timeout = 10.0
        self.info: ChannelInfo = self.bus.request(
            keys.channel(self.ep, "reset"),
            ChannelReset(episode_id=self.ep, tick=0, n_uavs=sc.n_uavs, seed=sc.seed, config=sc.episode_channel()),
            ChannelInfo,
            ch_timeout,
        )
        self.n_bs = len(self.info.bs_positions_m)
        self.q_step = self.bus.querier(keys.channel(self.ep, "step"), ch_timeout)
        self.q_meta = self.bus.querier(keys.channel(self.ep, "meta"), ch_timeout)
        self.q_apply = self.bus.querier(keys.channel(self.ep, "apply"), ch_timeout)
        if sc.haps.enabled:
            ack = self.bus.request(keys.haps(self.ep, "reset"), self.start, EpisodeAck, 10.0)
            if not ack.accepted:
                raise RuntimeError(f"haps-meta refused the episode: {ack.detail}")
        targets = [tuple(map(float, t)) for t in self.world.targets_m]
        self._targets = np.asarray(self.world.targets_m, dtype=float)  # fixed for the episode
        self.hosts = HostPool(self.bus, self.ep, sc, self.world.drone, targets, self.n_bs)
        if self.unanswering is not None:
            self.hosts.unanswering = self.unanswering
        self.hold = HoldLaw(self.world.drone, sc.sim, sc.n_uavs)
        self.hosts.start(self.live or host_live_set(self.bus), timeout_s=self.assign_timeout_s)
        self.metrics = EpisodeMetrics(
            sc.n_uavs, sc.sim.tick_s, self.info.haps_capacity_bps, close_distance_m=2.0 * sc.sim.d_safe_m
        )
        if sc.sim.record_uav_series:
            self.metrics.series = UavSeries(sc.n_uavs, sc.sim.tick_s, np.asarray(self.world.targets_m, dtype=float))
        self._mission_len = mission_lengths(self.world.origins_m, self.world.targets_m, sc.sim.target_radius_m)
        self.metrics.events = self.hosts.events  # one list: host events land in the metrics
        self.pub_world = self.bus.publisher(keys.world(self.ep)) if self.publish_world else None
        self.pub_net = self.bus.publisher(keys.net(self.ep)) if self.publish_world else None
        self._end_reason = "duration reached"
        # Everything alive now lives at least as long as the episode: keep it out of the collector's full
        # passes, each of which would stall the tick it lands in (bench/loop.py counts them).
        gc.freeze()

    def _teardown(self) -> None:
        gc.unfreeze()  # what the episode held may go now
        world = getattr(self, "world", None)
        if world is not None:
            world.close()  # its physics client (PyBullet's) goes with the episode, not with the collector
        try:
            self._end_services()
        finally:
            for q in (getattr(self, n, None) for n in ("q_step", "q_meta", "q_apply", "pub_world", "pub_net")):
                if q is not None:
                    q.undeclare()

    def _end_services(self) -> None:
        """Tell the hosts, haps-meta and the channel that the episode is over."""
        hosts = getattr(self, "hosts", None)
        if hosts is None:
            return
        hosts.close()
        stop = EpisodeStop(episode_id=self.ep, reason=self._stop_reason or "episode over")
        reqs = [(keys.host(self.ep, h, "end"), stop) for h in hosts.assignment]
        for r in self.bus.request_many(reqs, EpisodeAck, 10.0):
            if isinstance(r, BusError):
                log.warning("host did not acknowledge the end", extra={"episode": self.ep, "error": str(r)})
        if self.sc.haps.enabled:
            try:
                self.bus.request(keys.haps(self.ep, "end"), stop, EpisodeAck, 5.0)
            except BusError:
                pass  # older haps-meta without an end op: nothing to flush there
        try:
            self.bus.request(keys.channel(self.ep, "end"), stop, EpisodeAck, 5.0)
        except BusError:
            pass

    # ------------------------------------------------------------------------------------------
    def _loop(self) -> None:
        sc, world, m = self.sc, self.world, self.metrics
        assert m is not None
        n = sc.n_uavs
        hover = float(world.hover_rpm)
        self._last_rpm = np.full((n, 4), hover)
        self._misses = dict.fromkeys(self.hosts.assignment, 0)
        tele_prev: tuple[np.ndarray, np.ndarray] | None = None  # (kind, target) columns decided at k−1
        prev: _Pending | None = None  # tick k−1, waiting for the network state of k to complete its reward
        prev_reward: np.ndarray | None = None
        realtime = sc.mode is EpisodeMode.realtime
        self._wall0 = time.monotonic()
        for k in range(sc.n_ticks + 1):
            if self._stop.is_set():
                raise EpisodeStopped()
            self.tick = k
            st = world.state()
            active = np.asarray(st.active, dtype=bool)
            # 1. network state for k (associations decided at k−1); the UAVs' own sensing meanwhile
            t = time.perf_counter()
            # Built without validation: the positions are this process's own finite arrays and the tele
            # actions came validated from the hosts; the channel checks them against its airspace anyway.
            req = ChannelStepRequest.model_construct(
                schema_version=TICK_SCHEMA_VERSION,
                episode_id=self.ep,
                tick=k,
                positions_m=st.positions_m,
                tele_kind=tele_prev[0] if tele_prev is not None else None,
                tele_target=tele_prev[1] if tele_prev is not None else None,
                active=active,
            )
            pending_net = self.q_step.send(req, NetworkState)
            t_sent = time.perf_counter()
            sensed = world.observe(self.obs_rng)
            t_sensed = time.perf_counter()
            net_k = pending_net.one()
            m.add_latency("channel", (t_sent - t) + (time.perf_counter() - t_sensed))
            m.add_latency("observe", t_sensed - t_sent)
            m.on_network_state(k, st, net_k)
            # the reward of k−1 completes now: its WR and handover flags are those of k
            if prev is not None:
                prev_reward = self._rewards(prev.terms, prev.step, net_k)
            # UAVs that stopped flying after k−1 get that tick's reward all the same (a crash's penalty
            # included): in their host's next batch, or in a last one when the episode ends now
            stopped = prev.active & ~active if prev is not None else np.zeros(n, dtype=bool)
            if k == sc.n_ticks or not active.any():
                if prev is not None:
                    self._record(prev, prev_reward, net_k)
                    last = TickObservations(sensed, self._targets, self.ep, k, net_k, prev_reward, None, False)
                    self._send_finals(last, prev.active)
                if not active.any():
                    self._end_reason = "every UAV finished or left the airspace"
                break
            # 2. HAPS tick: directive applied before any UAV decides
            directive: HapsDirective | None = None
            net = net_k
            haps_tick = sc.haps.enabled and k % sc.haps.period_ticks == 0
            if haps_tick:
                directive, net = self._haps_tick(k, net_k)
            # 3. agents decide on their own partial observations; the sim books tick k−1 while they think
            t = time.perf_counter()
            llm_tick = k % sc.agents.llm_period_ticks == 0
            obs = TickObservations(sensed, self._targets, self.ep, k, net, prev_reward, directive, llm_tick, haps_tick)
            m.add_latency("observe", time.perf_counter() - t, accumulate=True)
            t = time.perf_counter()
            hosts, pending = self._ask_hosts(k, obs, active, stopped, llm_tick or haps_tick, realtime)
            t_asked = time.perf_counter()
            if prev is not None:
                self._record(prev, prev_reward, net_k)
                if k % sc.sim.decision_hz == 0:
                    self._publish_status(self.status())
            self._publish(k, net)
            t_booked = time.perf_counter()
            rpm, tele, fallbacks, n_miss = self._collect_actions(k, hosts, pending, active, hover, realtime)
            m.add_latency("agents", (t_asked - t) + (time.perf_counter() - t_booked))
            # 4. physics for one slot
            t = time.perf_counter()
            step = world.step(rpm)
            prev = _Pending(k, active, step, world.transport_terms(), fallbacks, n_miss, directive)
            m.add_latency("physics", time.perf_counter() - t)
            tele_prev = tele
            if realtime:
                sleep = self._wall0 + (k + 1) * sc.sim.tick_s / sc.speed_factor - time.monotonic()
                if sleep > 0:
                    self._stop.wait(sleep)
        m.rpm_clips = int(getattr(world, "clip_count", 0))

    def _ask_hosts(
        self, k: int, obs: TickObservations, active: np.ndarray, stopped: np.ndarray, slow_tick: bool, realtime: bool
    ):
        """Send every live host its UAVs' observation batch (with the last rewards of its UAVs in ``stopped``);
        (hosts with their flying UAVs, replies in flight)."""
        sc = self.sc
        lost = self.hosts.take_lost()
        if lost or self.hosts.orphans:
            self.hosts.handle_loss(lost, k)
            self._misses = {h: self._misses.get(h, 0) for h in self.hosts.assignment}
        if realtime:
            deadline = max(0.001, self._wall0 + (k + 1) * sc.sim.tick_s / sc.speed_factor - time.monotonic())
        elif slow_tick:
            deadline = sc.agents.llm_decision_deadline_s
        else:
            deadline = sc.agents.decision_deadline_s
        act, stop = active.tolist(), stopped.tolist()
        plan = [(h, [i for i in u if act[i]], [i for i in u if stop[i]]) for h, u in self.hosts.assignment.items()]
        plan = [(h, u, f) for h, u, f in plan if u or f]
        reqs = [(keys.host(self.ep, h, "act"), obs.batch(u, f)) for h, u, f in plan]
        return [(h, u) for h, u, _ in plan], self.bus.send_many(reqs, ActionBatch, deadline)

    def _send_finals(self, obs: TickObservations, stopped: np.ndarray) -> None:
        """At the episode's end: every host gets the last rewards of its UAVs that flew the last tick."""
        plan = [(h, [i for i in u if stopped[i]]) for h, u in self.hosts.assignment.items()]
        reqs = [(keys.host(self.ep, h, "act"), obs.batch([], f)) for h, f in plan if f]
        replies = self.bus.request_many(reqs, ActionBatch, self.sc.agents.decision_deadline_s)
        for (key, _), r in zip(reqs, replies, strict=True):
            if isinstance(r, BusError):
                log.warning("a host missed the last rewards", extra={"episode": self.ep, "key": key, "error": str(r)})
            else:  # no actions in it; its reflections and exchanges count like any other
                self._take_reports(r)

    def _collect_actions(self, k: int, hosts, pending, active: np.ndarray, hover: float, realtime: bool):
        """The hosts' answers as (rpm (M, 4), tele actions, UAVs flown on the fallback, hosts that missed)."""
        m, n = self.metrics, self.sc.n_uavs
        rpm = self._last_rpm.copy() if realtime else np.full((n, 4), hover)
        tele = (np.full(n, TELE_STAY, dtype=np.int8), np.full(n, NO_NODE, dtype=np.int64))  # stay, unless answered
        answered = np.zeros(n, dtype=bool)
        n_miss = 0
        replies = pending.collect()
        # The hosts' own time on the batch (the slowest, as they run in parallel): agents − this = transport.
        m.add_latency(
            "agents_compute", max((r.decision_latency_s for r in replies if not isinstance(r, BusError)), default=0.0)
        )
        uncontrolled = list(self.hosts.orphans)
        for (h, u), rep in zip(hosts, replies, strict=True):
            if isinstance(rep, BusError):
                if isinstance(rep, InvalidReply):
                    m.rejected_replies += 1
                    m.events.append(f"tick {k}: malformed actions from host {h} rejected: {str(rep)[:200]}")
                n_miss += 1
                self._misses[h] = self._misses.get(h, 0) + 1
                log.warning("host missed its deadline", extra={"episode": self.ep, "tick": k, "host": h})
                if self._misses[h] >= HOLD_AFTER_MISSES:
                    uncontrolled += u
                if self._misses[h] >= (MAX_MISSES_REALTIME if realtime else MAX_MISSES):
                    self.hosts.fail_host(h, k, str(rep))
                continue
            self._misses[h] = 0
            self._take_actions(rep, set(u), rpm, tele, answered)
        self._fly_hold(uncontrolled, rpm, answered, active)
        self._last_rpm = rpm
        return rpm, tele, int((~answered & active).sum()), n_miss

    def _fly_hold(self, uncontrolled: list[int], rpm: np.ndarray, answered: np.ndarray, active: np.ndarray) -> None:
        """UAVs without a controller this tick fly the hold-position law (:mod:`.hold`); the ones a host
        answered for again are released from it."""
        hold = self.hold
        if hold.holding().size:
            hold.release([u for u in hold.holding().tolist() if answered[u]])
        ids = [u for u in uncontrolled if active[u] and not answered[u]]
        if not ids:
            return
        rpm[ids] = hold.rpm(ids, self.world.state())
        self._hold_uavs.update(ids)
        self._hold_uav_ticks += len(ids)

    def _live_counts(self) -> dict:
        """What :func:`.degraded.degraded_reasons` reads from a summary, taken from the running metrics."""
        m = self.metrics
        if m is None:
            return {}
        return {
            "haps_fallbacks": m.haps_fallbacks,
            "memory_unavailable": getattr(m, "memory_unavailable", 0),
            "decision_outcomes": {tier: dict(c) for tier, c in m.outcomes.items()},
        }

    def _degraded(self, summary: dict) -> dict:
        """``degraded`` and ``degraded_reasons`` from what was counted so far (:mod:`.degraded`)."""
        hosts = getattr(self, "hosts", None)
        reasons = degraded_reasons(
            summary,
            hosts_lost=hosts.lost if hosts is not None else (),
            hold_uavs=self._hold_uavs,
            hold_uav_ticks=self._hold_uav_ticks,
            max_fallback_share=self.sc.agents.max_fallback_share,
        )
        return {"degraded": bool(reasons), "degraded_reasons": reasons[:50]}

    def _record(self, prev: _Pending, reward: np.ndarray, net: NetworkState) -> None:
        """Tick ``prev.tick`` into the metrics, with the network state that completed its reward."""
        s = prev.step
        self.metrics.record_tick(
            tick=prev.tick,
            rewards=reward,
            active=prev.active,
            rate_bps=net.rate_bps,
            wr_bps=net.weighted_rate_bps,
            handover=net.handover,
            pairs=s.collisions,
            haps_users=int(net.loads[-1]) if len(net.loads) else 0,
            haps_load_bps=net.haps_load_bps,
            outage=len(net.outage),
            denials=net.denials,
            no_fly=s.no_fly_entries,
            out_of_airspace=s.out_of_airspace,
            ground=s.ground_contacts,
            completed=s.completed,
            fallback_actions=prev.fallbacks,
            deadline_misses=prev.misses,
            haps_action=prev.directive.action.value if prev.directive is not None else "",
            serving=net.serving_node,
            positions_m=self.world.state().positions_m,  # x(k+1): the world steps after this is booked
        )

    def _publish(self, k: int, net: NetworkState) -> None:
        if self.pub_world is None:
            return
        t = time.perf_counter()
        if self.pub_world.matching:  # nobody watching (a sweep): skip building it
            self.pub_world.put(self.world.world_state(self.ep, k))
        self.pub_net.put(net)
        self.metrics.add_latency("publish", time.perf_counter() - t)

    # ------------------------------------------------------------------------------------------
    def _haps_tick(self, k: int, net: NetworkState) -> tuple[HapsDirective, NetworkState]:
        m = self.metrics
        t = time.perf_counter()
        meta = self.q_meta.request(TickRequest(episode_id=self.ep, tick=k), HapsMetaObservation)
        try:
            try:
                directive = self.bus.request(
                    keys.haps(self.ep, "decide"), meta, HapsDirective, self.sc.haps.decision_deadline_s
                )
            except RemoteError as exc:
                if "was not reset" not in exc.detail:
                    raise
                directive = self._haps_again(k, meta)
        except BusError as exc:
            m.haps_fallbacks += 1
            m.events.append(f"tick {k}: HAPS directive missing ({exc}); Idle")
            directive = HapsDirective(
                episode_id=self.ep, tick=k, action=HapsActionKind.idle, source="fallback", rationale=str(exc)[:300]
            )
        m.add_latency("haps", time.perf_counter() - t)
        m.haps_actions[directive.action.value] += 1
        m.add_outcomes("haps", {directive.source: 1})
        if directive.memory_unavailable:
            m.memory_unavailable["haps"] += 1
        self.bus.publish(keys.events(self.ep, "haps"), directive)
        if directive.action is not HapsActionKind.idle:
            net = self.q_apply.request(directive, NetworkState)
        return directive, net

    def _haps_again(self, k: int, meta: HapsMetaObservation) -> HapsDirective:
        """haps-meta restarted and lost the episode: reset it there (its policy starts afresh) and ask again."""
        ack = self.bus.request(keys.haps(self.ep, "reset"), self.start, EpisodeAck, 10.0)
        if not ack.accepted:
            raise RemoteError(keys.haps(self.ep, "reset"), "refused", ack.detail)
        self.metrics.events.append(f"tick {k}: haps-meta had lost the episode (restarted?); reset it again")
        return self.bus.request(keys.haps(self.ep, "decide"), meta, HapsDirective, self.sc.haps.decision_deadline_s)

    def _take_actions(
        self, batch: ActionBatch, allowed: set[int], rpm: np.ndarray, tele: tuple, answered: np.ndarray
    ) -> None:
        ids = batch.uav_ids
        keep = slice(None)
        if not allowed.issuperset(ids):  # the usual answer is its own UAVs only, taken whole
            mask = np.array([u in allowed for u in ids], dtype=bool)
            for u in np.asarray(ids)[~mask].tolist():
                self.metrics.events.append(f"tick {batch.tick}: host answered for UAV {u} it does not fly; ignored")
            ids, keep = [u for u, ok in zip(ids, mask.tolist(), strict=True) if ok], mask
        if ids:
            rpm[ids] = batch.rpm[keep]
            answered[ids] = True
            tele[0][ids] = batch.tele_kind[keep]
            tele[1][ids] = batch.tele_target[keep]
        self._take_reports(batch)

    def _take_reports(self, batch: ActionBatch) -> None:
        """What a host reports besides its actions: directive outcomes, reflections, LLM exchanges."""
        m = self.metrics
        m.add_outcomes("uav", batch.outcomes)
        if batch.memory_unavailable:
            m.memory_unavailable["uav"] += batch.memory_unavailable
        for r in batch.reflections:
            m.reflections[r.tier] += 1
            self.bus.publish(keys.events(self.ep, "reflection"), r)
        for x in batch.exchanges:
            self.bus.publish(keys.events(self.ep, "llm"), x)

    def _rewards(self, terms, step, net: NetworkState) -> np.ndarray:
        dist, rpm, euler = terms
        collided = collided_mask(self.sc.n_uavs, step.collisions)
        return uav_rewards(
            dist,
            rpm,
            euler,
            net.weighted_rate_bps,
            collided,
            net.handover,
            self.sc.rewards,
            self._mission_len,
        )
