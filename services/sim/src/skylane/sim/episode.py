"""The episode runner: the sim is the clock (../shared/design.md, "The tick"). For tick k (lockstep):

1. channel: the network state for k from x(k) and the tele columns decided at k−1; it completes the reward
   and metrics row of tick k−1 (:mod:`.tick`);
2. on HAPS ticks: haps-meta's directive, applied before any UAV decides (:mod:`.haps_round`);
3. every host gets its own UAVs' partial observations and answers with RPMs and tele columns
   (:mod:`.host_round`: the fallback, missed deadlines, the hold-position law);
4. physics integrates one slot.

Real-time mode paces the same loop on the wall clock (× speed factor). This module holds the set-up, the
tick's bus calls and pacing; the bookkeeping between them is pure (:mod:`.tick`), and what an episode
reports (its status, world and network state on the bus, its outputs) is :mod:`.reporting`'s. Every tier
is reached through the bus only, whatever the deployment.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from skylane.bus import Bus, BusError, LiveSet
from skylane.schemas import (
    ChannelInfo,
    ChannelReset,
    ChannelStepRequest,
    EpisodeAck,
    EpisodeMode,
    EpisodeStart,
    EpisodeState,
    EpisodeStatus,
    EpisodeStop,
    NetworkState,
    keys,
)
from skylane.schemas.base import TICK_SCHEMA_VERSION

from . import collector
from . import reporting as rep
from .haps_round import HapsRound
from .hold import HoldLaw
from .host_round import HostRound, end_hosts
from .hosts import ASSIGN_TIMEOUT_S, HostPool, Unanswering, host_live_set
from .metrics import EpisodeMetrics, UavSeries
from .obs_messages import TickObservations
from .reporting import EpisodeResult
from .rewards import mission_lengths
from .tick import Flown, complete_reward, fallback_actions, fallback_count, stopped_uavs, tick_record
from .world import World, warm_up

__all__ = ["EpisodeResult", "EpisodeRunner", "EpisodeStopped"]
log = logging.getLogger("skylane.sim.episode")


class EpisodeStopped(Exception):
    pass


class EpisodeRunner(rep.StatusReports):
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
        self.bus, self.start, self.sc, self.ep = bus, start, start.scenario, start.episode_id
        self.on_status, self.publish_world, self.live, self.unanswering = on_status, publish_world, live, unanswering
        self.assign_timeout_s = assign_timeout_s
        self._stop, self._stop_reason = threading.Event(), ""
        self.state, self.tick = EpisodeState.queued, 0
        self.metrics: EpisodeMetrics | None = None
        self.out_dir = Path(start.runs_dir) / self.ep
        self.setup_s, self.loop_s = 0.0, None
        self.held = rep.HoldRecord(set())  # UAVs that flew the hold-position law
        self._final_lock = threading.Lock()
        self._final_status: EpisodeStatus | None = None  # set once: the ended (or reported stopped) status

    def run(self) -> EpisodeResult:
        t0 = time.monotonic()
        self.state = EpisodeState.running
        # The outcome becomes self.state only with the final status: until then a status query sees the
        # episode running (its teardown may still ask the services for seconds).
        state, reason = EpisodeState.failed, ""
        try:
            self._setup()
            self._publish_status(self.status())
            self.setup_s = time.monotonic() - t0
            self._loop()
            self.loop_s = time.monotonic() - t0 - self.setup_s
            done = (EpisodeState.stopped, self._stop_reason) if self._stop.is_set() else None
            state, reason = done or (EpisodeState.completed, self._end)
        except EpisodeStopped:
            state, reason = EpisodeState.stopped, self._stop_reason
        except Exception as exc:
            log.exception("episode failed", extra={"episode": self.ep, "tick": self.tick})
            state, reason = EpisodeState.failed, rep.failure_reason(exc)
        finally:
            try:
                self._teardown()
            except Exception:  # the episode's end must still be reported
                log.exception("episode teardown failed", extra={"episode": self.ep})
        return self._finish(time.monotonic() - t0, state, reason)

    def _setup(self) -> None:
        sc, ep = self.sc, self.ep
        rep.prepare_output(self.out_dir, sc)
        warm_up(sc.sim.backend, sc.sim.drone_model)
        self.world = w = World(sc.sim, sc.n_uavs, sc.seed)
        if sc.sim.missions is not None:
            origins, targets = (np.array([getattr(m, f) for m in sc.sim.missions]) for f in ("origin_m", "target_m"))
            w.reset(sc.seed, origins_m=origins, targets_m=targets)
        self.obs_rng = np.random.default_rng([sc.seed, 1])
        reset = ChannelReset(episode_id=ep, tick=0, n_uavs=sc.n_uavs, seed=sc.seed, config=sc.episode_channel())
        self.info: ChannelInfo = self.bus.request(keys.channel(ep, "reset"), reset, ChannelInfo, 10.0)
        self.q_step, self.q_meta, self.q_apply = (self.bus.querier(keys.channel(ep, op), 10.0) for op in
                                                  ("step", "meta", "apply"))  # fmt: skip
        m = EpisodeMetrics(sc.n_uavs, sc.sim.tick_s, self.info.haps_capacity_bps,
                           close_distance_m=2.0 * sc.sim.d_safe_m)  # self.metrics once the hosts fly  # fmt: skip
        self.haps = HapsRound(self.bus, self.start, m, self.q_meta, self.q_apply)
        if sc.haps.enabled and not (ack := self.haps.reset()).accepted:
            raise RuntimeError(f"haps-meta refused the episode: {ack.detail}")
        self._targets = np.asarray(w.targets_m, dtype=float)  # fixed for the episode
        targets = [tuple(t) for t in self._targets.tolist()]
        self.hosts = HostPool(self.bus, ep, sc, w.drone, targets, len(self.info.bs_positions_m))
        if self.unanswering is not None:
            self.hosts.unanswering = self.unanswering
        self.hosts.start(self.live or host_live_set(self.bus), timeout_s=self.assign_timeout_s)
        self.metrics = m
        if sc.sim.record_uav_series:
            m.series = UavSeries(sc.n_uavs, sc.sim.tick_s, self._targets)
        self._mission_len = mission_lengths(w.origins_m, w.targets_m, sc.sim.target_radius_m)
        m.events = self.hosts.events  # one list: host events land in the metrics
        self.round = HostRound(self.bus, sc, self.hosts, HoldLaw(w.drone, sc.sim, sc.n_uavs), m, self.held)
        self.pub_world = self.bus.publisher(keys.world(ep)) if self.publish_world else None
        self.pub_net = self.bus.publisher(keys.net(ep)) if self.publish_world else None
        self._end = "duration reached"
        collector.hold()  # no full garbage-collection pass inside the tick loop (:mod:`.collector`)
        self._holding_gc = True

    def _teardown(self) -> None:
        if getattr(self, "_holding_gc", False):
            collector.release()
        if hasattr(self, "world"):
            self.world.close()  # its physics client (PyBullet's) goes with the episode, not with the collector
        try:
            if hasattr(self, "hosts"):
                self._end_services()
        finally:
            for q in (getattr(self, n, None) for n in ("q_step", "q_meta", "q_apply", "pub_world", "pub_net")):
                if q is not None:
                    q.undeclare()

    def _end_services(self) -> None:
        """Tell the hosts, haps-meta and the channel that the episode is over."""
        stop = EpisodeStop(episode_id=self.ep, reason=self._stop_reason or "episode over")
        end_hosts(self.bus, self.hosts, stop)
        for key in ([keys.haps(self.ep, "end")] if self.sc.haps.enabled else []) + [keys.channel(self.ep, "end")]:
            try:
                self.bus.request(key, stop, EpisodeAck, 5.0)
            except BusError:
                pass  # a service without an end op (older haps-meta), or gone: nothing to flush there

    def _loop(self) -> None:
        sc, world, m, ep = self.sc, self.world, self.metrics, self.ep
        n, hover, realtime = sc.n_uavs, float(world.hover_rpm), sc.mode is EpisodeMode.realtime
        n_ticks, decision_hz, llm_period = sc.n_ticks, sc.sim.decision_hz, sc.agents.llm_period_ticks
        haps_period = sc.haps.period_ticks if sc.haps.enabled else 0
        rewards_cfg, mission_len, targets = sc.rewards, self._mission_len, self._targets
        # the tiers' timers, one per tier and mode (``accumulate``: the second part of the tier's call)
        t_channel, t_channel_more = m.timed("channel"), m.timed("channel", accumulate=True)
        t_observe, t_observe_more = m.timed("observe"), m.timed("observe", accumulate=True)
        t_agents, t_agents_more, t_physics = m.timed("agents"), m.timed("agents", accumulate=True), m.timed("physics")
        acts = fallback_actions(n, hover)
        tele_prev: tuple[np.ndarray, np.ndarray] | None = None  # the (kind, target) columns decided at k−1
        prev: Flown | None = None  # tick k−1, waiting for the network state of k to complete its reward
        reward: np.ndarray | None = None
        slot_end = (lambda k: self._wall0 + (k + 1) * sc.sim.tick_s / sc.speed_factor) if realtime else None
        self._wall0 = time.monotonic()
        for k in range(n_ticks + 1):
            if self._stop.is_set():
                raise EpisodeStopped()
            self.tick = k
            st = world.state()  # x(k): the state after tick k−1's physics (also where tick k−1 ended)
            active = st.active
            # 1. network state for k (associations decided at k−1); the UAVs' own sensing meanwhile. Built
            # without validation: this process's own arrays (the channel checks them against its airspace).
            kind, target = tele_prev if tele_prev is not None else (None, None)
            req = ChannelStepRequest.build(schema_version=TICK_SCHEMA_VERSION, episode_id=ep, tick=k,
                positions_m=st.positions_m, tele_kind=kind, tele_target=target, active=active)  # fmt: skip
            with t_channel:
                pending_net = self.q_step.send(req, NetworkState)
            with t_observe:
                sensed = world.observe(self.obs_rng)
            with t_channel_more:
                net_k = pending_net.one()
            m.on_network_state(k, st, net_k)
            if prev is not None:  # the reward of k−1 completes now
                reward = complete_reward(prev, net_k, rewards_cfg, mission_len)
            # UAVs that stopped flying after k−1 get that tick's reward all the same (a crash's penalty
            # included): in their host's next batch, or in a last one when the episode ends now
            stopped = stopped_uavs(prev.active if prev else None, active)
            if k == n_ticks or not np.count_nonzero(active):
                if prev is not None:
                    m.record_tick(**tick_record(prev, reward, net_k, st.positions_m))
                    last = TickObservations(sensed, targets, ep, k, net_k, reward, None, False)
                    self.round.send_finals(last, prev.active)
                if not np.count_nonzero(active):
                    self._end = "every UAV finished or left the airspace"
                break
            # 2. HAPS tick: directive applied before any UAV decides
            haps_tick = haps_period > 0 and k % haps_period == 0
            directive, net = self.haps.decide(k, net_k) if haps_tick else (None, net_k)
            # 3. agents decide on their own partial observations; the sim books tick k−1 while they think
            llm_tick = k % llm_period == 0
            with t_observe_more:
                obs = TickObservations(sensed, targets, ep, k, net, reward, directive, llm_tick, haps_tick)
            with t_agents:
                slot_left = slot_end(k) - time.monotonic() if slot_end else None
                asked, pending = self.round.ask(
                    k, obs, active, stopped, self.round.deadline_s(slot_left, llm_tick or haps_tick)
                )
            if prev is not None:
                m.record_tick(**tick_record(prev, reward, net_k, st.positions_m))  # x(k+1) is not yet
                if k % decision_hz == 0 and self._live_status_due(realtime):
                    self._publish_status(self.status())
            if self.pub_world is not None:
                self._publish(k, net)
            with t_agents_more:
                acts = fallback_actions(n, hover, acts.rpm if realtime else None)
                n_miss = self.round.collect(k, asked, pending, active, acts, world.state, realtime)
            # 4. physics for one slot
            with t_physics:
                step = world.step(acts.rpm)
                prev = Flown(k, active, step, world.transport_terms(), fallback_count(acts, active), n_miss,
                             directive.action.value if directive is not None else "")  # fmt: skip
            tele_prev = acts.tele
            if slot_end and (sleep := slot_end(k) - time.monotonic()) > 0:
                self._stop.wait(sleep)
        m.rpm_clips = int(getattr(world, "clip_count", 0))
