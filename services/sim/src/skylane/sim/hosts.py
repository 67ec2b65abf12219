"""Agent hosts of one episode: discovery by liveliness, assignment of UAVs, reassignment when one dies."""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field

from skylane.bus import Bus, BusError, LiveSet
from skylane.schemas import AgentAssignment, DroneModel, EpisodeAck, ScenarioConfig, keys

log = logging.getLogger("skylane.sim.hosts")

HOST_SERVICE = "uav-agent"


def host_ids(live: LiveSet) -> list[str]:
    """Instance ids of the uav-agent hosts whose liveliness tokens are visible now."""
    return sorted(keys.parse_alive(k)[1] for k in live.snapshot())


def host_live_set(bus: Bus) -> LiveSet:
    return LiveSet(bus, keys.alive_all(HOST_SERVICE)).start()


def split_evenly(uav_ids: list[int], hosts: list[str]) -> dict[str, list[int]]:
    """Contiguous, balanced blocks in host order: deterministic for a given host list."""
    n, h = len(uav_ids), len(hosts)
    out: dict[str, list[int]] = {}
    start = 0
    for i, host in enumerate(hosts):
        size = n // h + (1 if i < n % h else 0)
        out[host] = uav_ids[start : start + size]
        start += size
    return out


@dataclass
class HostPool:
    """Which host flies which UAV, kept current as hosts come and go."""

    bus: Bus
    episode_id: str
    scenario: ScenarioConfig
    drone: DroneModel
    targets_m: list[tuple[float, float, float]]
    n_bs: int
    assignment: dict[str, list[int]] = field(default_factory=dict)
    orphans: list[int] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    _lost: set[str] = field(default_factory=set)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def start(self, live: LiveSet, timeout_s: float = 30.0, wait_s: float = 10.0) -> None:
        self.live = live
        live.wait_for(bool, wait_s)  # a session that has just joined may not have heard of the hosts yet
        hosts = host_ids(live)
        if not hosts:
            raise RuntimeError("no uav-agent host is alive: start one (skylane up, or python -m skylane.uav_agent)")
        plan = split_evenly(list(range(self.scenario.n_uavs)), hosts)
        for host, uavs in plan.items():
            if uavs:
                self._assign(host, uavs, tick=0, timeout_s=timeout_s)
        self.assignment = {h: u for h, u in plan.items() if u}
        live.on_leave(self._on_leave)

    def _assign(self, host: str, uavs: list[int], tick: int, timeout_s: float) -> None:
        msg = AgentAssignment(
            episode_id=self.episode_id,
            tick=tick,
            host_id=host,
            uav_ids=uavs,
            drone=self.drone,
            targets_m=[self.targets_m[i] for i in uavs],
            n_bs=self.n_bs,
            scenario=self.scenario,
        )
        ack = self.bus.request(keys.host(self.episode_id, host, "assign"), msg, EpisodeAck, timeout_s)
        if not ack.accepted:
            raise RuntimeError(f"host {host} refused its UAVs: {ack.detail}")

    def close(self) -> None:
        live = getattr(self, "live", None)
        if live is not None:
            live.remove_on_leave(self._on_leave)

    def _on_leave(self, key: str) -> None:
        _svc, host = keys.parse_alive(key)
        with self._lock:
            if host in self.assignment:
                self._lost.add(host)

    def take_lost(self) -> set[str]:
        with self._lock:
            lost, self._lost = self._lost, set()
        return lost

    def handle_loss(self, hosts_lost: set[str], tick: int) -> None:
        """Move the UAVs of dead hosts to live ones; UAVs nobody can take fly the safe fallback."""
        moved: list[int] = []
        for host in sorted(hosts_lost):
            moved += self.assignment.pop(host, [])
            self.events.append(f"tick {tick}: host {host} lost (liveliness) with UAVs {moved}")
            log.warning("agent host lost", extra={"episode": self.episode_id, "tick": tick, "host": host})
        moved += self.orphans
        self.orphans = []
        candidates = [h for h in host_ids(self.live) if h not in hosts_lost]
        if not moved:
            return
        if not candidates:
            self.orphans = sorted(moved)
            self.events.append(f"tick {tick}: no live host; UAVs {self.orphans} fly the safe fallback")
            return
        plan = split_evenly(sorted(moved), candidates)
        for host, uavs in plan.items():
            if not uavs:
                continue
            try:
                self._assign(host, uavs, tick=tick, timeout_s=10.0)
            except (BusError, RuntimeError) as exc:
                self.orphans += uavs
                self.events.append(f"tick {tick}: reassigning {uavs} to {host} failed: {exc}")
                continue
            self.assignment.setdefault(host, []).extend(uavs)
            self.assignment[host].sort()
            self.events.append(f"tick {tick}: UAVs {uavs} reassigned to host {host}")

    def fail_host(self, host: str, tick: int, why: str) -> None:
        """A host that stopped answering is treated like one whose liveliness vanished."""
        self.events.append(f"tick {tick}: host {host} unresponsive ({why})")
        self.handle_loss({host}, tick)
