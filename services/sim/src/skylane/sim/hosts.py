"""Agent hosts of one episode: discovery by liveliness, assignment of UAVs, reassignment when one dies."""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field

from skylane.bus import Bus, BusError, LiveSet, RemoteError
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


#: Seconds a host has to accept its UAVs at an episode's start (its LLM preflight takes up to 5 s).
ASSIGN_TIMEOUT_S = 15.0
#: Seconds a live host has to take over UAVs mid-episode.
REASSIGN_TIMEOUT_S = 10.0


class Unanswering:
    """Hosts that did not answer an assignment, shared by the episodes of one sim (issue 18, fault 5).

    A token whose host never answers (a rogue client, a frozen process until its lease runs out) would cost
    every episode its assignment timeout: such a host is skipped at the next starts while its token stays,
    and forgotten when the token leaves (a restarted host announces itself again)."""

    def __init__(self) -> None:
        self._hosts: set[str] = set()
        self._lock = threading.Lock()

    def add(self, host: str) -> None:
        with self._lock:
            self._hosts.add(host)

    def forget(self, host: str) -> None:
        with self._lock:
            self._hosts.discard(host)

    def __contains__(self, host: str) -> bool:
        with self._lock:
            return host in self._hosts

    def watch(self, live: LiveSet) -> Unanswering:
        live.on_leave(lambda key: self.forget(keys.parse_alive(key)[1]))
        return self


@dataclass
class HostPool:
    """Which host flies which UAV, kept current as hosts come and go.

    ``lost`` lists (tick, host, why, UAVs) for every host the episode lost: the degraded flag's record."""

    bus: Bus
    episode_id: str
    scenario: ScenarioConfig
    drone: DroneModel
    targets_m: list[tuple[float, float, float]]
    n_bs: int
    assignment: dict[str, list[int]] = field(default_factory=dict)
    orphans: list[int] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    lost: list[tuple[int, str, str, list[int]]] = field(default_factory=list)
    unanswering: Unanswering = field(default_factory=Unanswering)
    _lost: set[str] = field(default_factory=set)
    _dropped: set[str] = field(default_factory=set)  # unresponsive this episode: never a candidate again
    _tried: frozenset[str] | None = None  # the candidates the orphans last failed to move to
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def start(self, live: LiveSet, timeout_s: float = ASSIGN_TIMEOUT_S, wait_s: float = 10.0) -> None:
        """Assign every UAV at tick 0, in parallel; a host that does not answer is dropped and its UAVs go to
        the others (a host that refuses fails the episode with its reason: a configuration error)."""
        self.live = live
        live.wait_for(bool, wait_s)  # a session that has just joined may not have heard of the hosts yet
        hosts = host_ids(live)
        if not hosts:
            raise RuntimeError("no uav-agent host is alive: start one (skylane up, or python -m skylane.uav_agent)")
        fresh = [h for h in hosts if h not in self.unanswering]
        hosts = fresh or hosts  # every host failed before: ask them all again rather than give up
        live.on_leave(self._on_leave)
        uavs = list(range(self.scenario.n_uavs))
        while True:
            plan = {h: u for h, u in split_evenly(uavs, hosts).items() if u}
            failed = self._assign_many(plan, tick=0, timeout_s=timeout_s)
            for h in plan:
                if h not in failed:
                    self.assignment.setdefault(h, []).extend(plan[h])
            if not failed:
                break
            uavs = sorted(u for h in failed for u in plan[h])
            hosts = [h for h in hosts if h not in failed and h in self.assignment]
            if not hosts:
                raise RuntimeError(
                    f"no uav-agent host answered the assignment ({'; '.join(f'{h}: {e}' for h, e in failed.items())})"
                )
            for h, why in failed.items():
                self._drop(h, 0, f"did not answer its assignment ({why})", plan[h])
        for h in self.assignment:
            self.assignment[h].sort()

    def _message(self, host: str, uavs: list[int], tick: int) -> AgentAssignment:
        return AgentAssignment(
            episode_id=self.episode_id,
            tick=tick,
            host_id=host,
            uav_ids=uavs,
            drone=self.drone,
            targets_m=[self.targets_m[i] for i in uavs],
            n_bs=self.n_bs,
            scenario=self.scenario,
        )

    def _assign_many(self, plan: dict[str, list[int]], tick: int, timeout_s: float) -> dict[str, str]:
        """Send the assignments at once; {host: why} for the hosts that did not answer. A refusal raises."""
        hosts = list(plan)
        reqs = [(keys.host(self.episode_id, h, "assign"), self._message(h, plan[h], tick)) for h in hosts]
        failed: dict[str, str] = {}
        for h, ack in zip(hosts, self.bus.request_many(reqs, EpisodeAck, timeout_s), strict=True):
            if isinstance(ack, RemoteError) and ack.code != "internal":
                raise RuntimeError(f"host {h} refused its UAVs: {ack.detail}")
            if isinstance(ack, BusError):
                failed[h] = str(ack)[:200]
                self.unanswering.add(h)
            elif not ack.accepted:
                raise RuntimeError(f"host {h} refused its UAVs: {ack.detail}")
        return failed

    def close(self) -> None:
        live = getattr(self, "live", None)
        if live is not None:
            live.remove_on_leave(self._on_leave)

    def _on_leave(self, key: str) -> None:
        _svc, host = keys.parse_alive(key)
        with self._lock:
            if host in self.assignment:
                self._lost.add(host)
            self._dropped.discard(host)  # gone: if it comes back it is a new process that may serve again

    def take_lost(self) -> set[str]:
        with self._lock:
            lost, self._lost = self._lost, set()
        return lost

    def _drop(self, host: str, tick: int, why: str, uavs: list[int]) -> None:
        self._dropped.add(host)
        self.lost.append((tick, host, why, sorted(uavs)))
        self.events.append(f"tick {tick}: host {host} {why}; its UAVs {sorted(uavs)} move to other hosts")
        log.warning("agent host dropped", extra={"episode": self.episode_id, "tick": tick, "host": host, "why": why})

    def candidates(self, exclude: set[str] = frozenset()) -> list[str]:
        """Live hosts that may take UAVs now."""
        return [h for h in host_ids(self.live) if h not in exclude and h not in self._dropped]

    def handle_loss(self, hosts_lost: set[str], tick: int, why: str = "lost (liveliness)") -> None:
        """Move the UAVs of dead hosts to live ones; UAVs nobody can take fly the sim's hold-position fallback
        (:mod:`.hold`) until a host can (tried again whenever the set of live hosts changes)."""
        moved: list[int] = []
        for host in sorted(hosts_lost):
            uavs = self.assignment.pop(host, [])
            if not uavs:
                continue
            moved += uavs
            self.lost.append((tick, host, why, sorted(uavs)))
            self.events.append(f"tick {tick}: host {host} {why} with UAVs {sorted(uavs)}")
            log.warning("agent host lost", extra={"episode": self.episode_id, "tick": tick, "host": host})
        candidates = self.candidates(hosts_lost)
        if not moved and (not self.orphans or frozenset(candidates) == self._tried):
            return
        moved += self.orphans
        self.orphans = []
        if not candidates:
            self.orphans = sorted(moved)
            self._tried = frozenset()
            self.events.append(f"tick {tick}: no live host; UAVs {self.orphans} fly the sim's hold-position fallback")
            return
        plan = {h: u for h, u in split_evenly(sorted(moved), candidates).items() if u}
        try:
            failed = self._assign_many(plan, tick, REASSIGN_TIMEOUT_S)
        except RuntimeError as exc:  # a refusal mid-episode: those UAVs hold, the episode goes on
            failed = dict.fromkeys(plan, str(exc))
        for host, uavs in plan.items():
            if host in failed:
                self.orphans += uavs
                self._dropped.add(host)
                self.events.append(f"tick {tick}: reassigning {uavs} to {host} failed: {failed[host]}")
                continue
            self.assignment.setdefault(host, []).extend(uavs)
            self.assignment[host].sort()
            self.events.append(f"tick {tick}: UAVs {uavs} reassigned to host {host}")
        self.orphans.sort()
        self._tried = frozenset(candidates) if self.orphans else None
        if self.orphans:
            self.events.append(f"tick {tick}: UAVs {self.orphans} fly the sim's hold-position fallback")

    def fail_host(self, host: str, tick: int, why: str) -> None:
        """A host that stopped answering is treated like one whose liveliness vanished, and is not asked again
        in this episode unless its token leaves and comes back."""
        self._dropped.add(host)
        self.handle_loss({host}, tick, why=f"unresponsive ({why[:200]})")
