"""One tick's exchange with the agent hosts: observation batches out, action batches in.

Every live host gets its flying UAVs' rows of the tick's observations (and the last rewards of its UAVs that
stopped flying); the replies are merged over the safe fallback (:mod:`.tick`); a host that misses its
deadline is counted, its UAVs fly the hold-position law (:mod:`.hold`) after HOLD_AFTER_MISSES misses, and
it is dropped after MAX_MISSES (its UAVs go to the other hosts, :class:`.hosts.HostPool`). What a host
reports besides its actions (directive outcomes, reflections, LLM exchanges) lands in the metrics and on the
episode's event keys.
"""

from __future__ import annotations

import logging

import numpy as np

from skylane.bus import Bus, BusError, InvalidReply
from skylane.schemas import ActionBatch, EpisodeAck, EpisodeStop, ScenarioConfig, keys

from .hold import HoldLaw
from .hosts import HostPool
from .metrics import EpisodeMetrics
from .obs_messages import TickObservations
from .reporting import HoldRecord, report_tiers
from .tick import Actions, host_plan, merge_reply, miss_verdict

log = logging.getLogger("skylane.sim.episode")


class HostRound:
    """The hosts' side of every tick of one episode (the runner's thread only)."""

    def __init__(
        self, bus: Bus, sc: ScenarioConfig, hosts: HostPool, hold: HoldLaw, metrics: EpisodeMetrics, held: HoldRecord
    ) -> None:
        self.bus, self.sc, self.ep, self.hosts, self.hold, self.m = bus, sc, hosts.episode_id, hosts, hold, metrics
        self.misses = dict.fromkeys(hosts.assignment, 0)
        self.held = held  # UAVs flown on the hold law (the degraded flag's record)
        self._act_keys: dict[str, str] = {}

    def deadline_s(self, slot_left_s: float | None, slow_tick: bool) -> float:
        """A reply's deadline: what is left of the wall-clock slot (real time), else the agents' deadline."""
        if slot_left_s is not None:
            return max(0.001, slot_left_s)
        a = self.sc.agents
        return a.llm_decision_deadline_s if slow_tick else a.decision_deadline_s

    def ask(self, k: int, obs: TickObservations, active: np.ndarray, stopped: np.ndarray, deadline_s: float):
        """Send every live host its batch; (hosts with their flying UAVs, replies in flight)."""
        lost = self.hosts.take_lost()
        if lost or self.hosts.orphans:
            self.hosts.handle_loss(lost, k)
            self.misses = {h: self.misses.get(h, 0) for h in self.hosts.assignment}
        plan = host_plan(self.hosts.assignment, active, stopped)
        reqs = [(self._act_key(h), obs.batch(u, f)) for h, u, f in plan]
        return [(h, u) for h, u, _ in plan], self.bus.send_many(reqs, ActionBatch, deadline_s)

    def _act_key(self, host: str) -> str:
        """The key of ``host``'s act op in this episode (built once per host)."""
        key = self._act_keys.get(host)
        if key is None:
            key = self._act_keys[host] = keys.host(self.ep, host, "act")
        return key

    def collect(self, k: int, asked, pending, active: np.ndarray, fallback: Actions, state, realtime: bool) -> int:
        """The replies merged into ``fallback`` (in place); UAVs without a controller fly the hold law
        (``state()``: the world's KinematicState, asked for only then). Returns how many hosts missed."""
        m, n_miss = self.m, 0
        replies = pending.collect()
        # The hosts' own time on the batch (the slowest, as they run in parallel): agents − this = transport.
        m.add_latency(
            "agents_compute", max((r.decision_latency_s for r in replies if not isinstance(r, BusError)), default=0.0)
        )
        uncontrolled = list(self.hosts.orphans)
        for (h, u), rep in zip(asked, replies, strict=True):
            if isinstance(rep, BusError):
                if isinstance(rep, InvalidReply):
                    m.rejected_replies += 1
                    m.events.append(f"tick {k}: malformed actions from host {h} rejected: {str(rep)[:200]}")
                n_miss += 1
                self.misses[h] = self.misses.get(h, 0) + 1
                log.warning("host missed its deadline", extra={"episode": self.ep, "tick": k, "host": h})
                hold, drop = miss_verdict(self.misses[h], realtime)
                if hold:
                    uncontrolled += u
                if drop:
                    self.hosts.fail_host(h, k, str(rep))
                continue
            self.misses[h] = 0
            for f in merge_reply(fallback, rep.uav_ids, rep.rpm, rep.tele_kind, rep.tele_target, u):
                m.events.append(f"tick {rep.tick}: host answered for UAV {f} it does not fly; ignored")
            self.take_reports(rep)
        self._fly_hold(uncontrolled, fallback, active, state)
        return n_miss

    def _fly_hold(self, uncontrolled: list[int], acts: Actions, active: np.ndarray, state) -> None:
        """UAVs without a controller this tick fly the hold-position law; the ones a host answered for again
        are released from it."""
        hold = self.hold
        if hold.any_holding:
            hold.release([u for u in hold.holding().tolist() if acts.answered[u]])
        if not uncontrolled:  # the usual tick: every UAV has its host
            return
        ids = [u for u in uncontrolled if active[u] and not acts.answered[u]]
        if ids:
            acts.rpm[ids] = hold.rpm(ids, state())
            self.held.add(ids)

    def send_finals(self, obs: TickObservations, stopped: np.ndarray) -> None:
        """At the episode's end: every host gets the last rewards of its UAVs that flew the last tick."""
        plan = host_plan(self.hosts.assignment, np.zeros_like(stopped), stopped)
        reqs = [(keys.host(self.ep, h, "act"), obs.batch([], f)) for h, _, f in plan]
        replies = self.bus.request_many(reqs, ActionBatch, self.sc.agents.decision_deadline_s)
        for (key, _), r in zip(reqs, replies, strict=True):
            if isinstance(r, BusError):
                log.warning("a host missed the last rewards", extra={"episode": self.ep, "key": key, "error": str(r)})
            else:  # no actions in it; its reflections and exchanges count like any other
                self.take_reports(r)

    def take_reports(self, batch: ActionBatch) -> None:
        """What a host reports besides its actions: directive outcomes, reflections, LLM exchanges."""
        m = self.m
        m.add_outcomes("uav", batch.outcomes)
        if batch.memory_unavailable:
            m.memory_unavailable["uav"] += batch.memory_unavailable
        report_tiers(self.bus, self.ep, m, batch.reflections, batch.exchanges)


def end_hosts(bus: Bus, hosts: HostPool, stop: EpisodeStop) -> None:
    """Tell every host of the episode that it is over (a host that does not acknowledge it is logged)."""
    hosts.close()
    reqs = [(keys.host(hosts.episode_id, h, "end"), stop) for h in hosts.assignment]
    for r in bus.request_many(reqs, EpisodeAck, 10.0):
        if isinstance(r, BusError):
            log.warning("host did not acknowledge the end", extra={"episode": hosts.episode_id, "error": str(r)})
