"""A test double of the sim's episode control plane, speaking the real wire protocol over a real bus.

It answers keys.ctl('start'|'stop'|'status') and keys.channel(ep, 'info'), and while an episode runs it
publishes WorldState, NetworkState (every tick), EpisodeStatus (every simulated second and a final one),
HapsDirective / Reflection / LlmExchange events, and writes metrics.json and ticks.csv, as the real
runner does. UAVs fly straight lines; every UAV switches serving node at fixed ticks, so tests know
exactly how many association changes the recording must hold.
"""

from __future__ import annotations

import csv
import json
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from skylane.bus import Bus
from skylane.schemas import (
    ChannelInfo,
    EpisodeAck,
    EpisodeQuery,
    EpisodeStart,
    EpisodeState,
    EpisodeStatus,
    EpisodeStop,
    HapsActionKind,
    HapsDirective,
    LlmExchange,
    NetworkState,
    Reflection,
    TickRequest,
    UavKinematics,
    WorldState,
    keys,
)

#: Every UAV changes serving node at these ticks (BS m%B → HAPS → BS (m+1)%B).
SWITCH_TICKS = (10, 30)


@dataclass
class _Run:
    start: EpisodeStart
    stop: threading.Event = field(default_factory=threading.Event)
    status: EpisodeStatus | None = None
    thread: threading.Thread | None = None


class SimDouble:
    """``SimDouble(bus, tick_wall_s=0.002).start()``; ``close()`` stops every run."""

    def __init__(self, bus: Bus, tick_wall_s: float = 0.002, max_running: int = 8) -> None:
        self.bus, self.tick_wall_s, self.max_running = bus, tick_wall_s, max_running
        self.runs: dict[str, _Run] = {}
        self._lock = threading.Lock()
        self._ents: list = []

    def start(self) -> SimDouble:
        self._ents = [
            self.bus.queryable(keys.ctl("start"), EpisodeStart, self._on_start),
            self.bus.queryable(keys.ctl("stop"), EpisodeStop, self._on_stop),
            self.bus.queryable(keys.ctl("status"), EpisodeQuery, self._on_status),
            self.bus.queryable(keys.channel_any("info"), TickRequest, self._on_info),
        ]
        return self

    def close(self) -> None:
        for run in list(self.runs.values()):
            run.stop.set()
            if run.thread:
                run.thread.join(5)
        for e in self._ents:
            try:
                e.undeclare()
            except Exception:
                pass

    # --- control plane ----------------------------------------------------------------------------
    def _on_start(self, req: EpisodeStart, _k: str) -> EpisodeAck:
        with self._lock:
            if req.episode_id in self.runs:
                return EpisodeAck(episode_id=req.episode_id, accepted=False, detail="episode id already used")
            busy = sum(1 for r in self.runs.values() if r.thread and r.thread.is_alive())
            if busy >= self.max_running:
                return EpisodeAck(episode_id=req.episode_id, accepted=False, detail="sim busy")
            run = _Run(req)
            # Known from acceptance on, as a real sim's runner is: the gateway's reconciler asks at once.
            run.status = EpisodeStatus(
                episode_id=req.episode_id, state=EpisodeState.running, tick=0, total_ticks=req.scenario.n_ticks
            )
            self.runs[req.episode_id] = run
        run.thread = threading.Thread(target=self._run, args=(run,), daemon=True)
        run.thread.start()
        return EpisodeAck(episode_id=req.episode_id, accepted=True)

    def _on_stop(self, req: EpisodeStop, _k: str) -> EpisodeAck:
        run = self.runs.get(req.episode_id)
        if run is None:
            raise ValueError(f"unknown episode {req.episode_id!r}")
        run.stop.set()
        return EpisodeAck(episode_id=req.episode_id, accepted=True, detail=req.reason)

    def _on_status(self, req: EpisodeQuery, _k: str) -> EpisodeStatus:
        run = self.runs.get(req.episode_id)
        if run is None or run.status is None:
            raise ValueError(f"unknown episode {req.episode_id!r}")
        return run.status

    def _on_info(self, req: TickRequest, _k: str) -> ChannelInfo:
        run = self.runs.get(req.episode_id)
        if run is None:
            raise ValueError(f"unknown episode {req.episode_id!r}")
        ch = run.start.scenario.channel
        b = np.arange(ch.n_bs)
        return ChannelInfo(
            episode_id=req.episode_id,
            tick=req.tick,
            bs_positions_m=[(float(200 + 600 * (i % 2)), float(200 + 600 * (i // 2 % 2)), ch.bs_height_m) for i in b],
            bs_sector_azimuth_deg=[[0.0, 120.0, 240.0] for _ in b],
            haps_position_m=(500.0, 500.0, ch.haps_altitude_m),
            haps_capacity_bps=ch.haps_capacity_bps,
            quota_per_node=ch.quota_per_node,
        )

    # --- the episode ------------------------------------------------------------------------------
    def _run(self, run: _Run) -> None:
        sc, ep = run.start.scenario, run.start.episode_id
        n, total, n_bs = sc.n_uavs, sc.n_ticks, sc.channel.n_bs
        rng = np.random.default_rng(sc.seed)
        start = rng.uniform(50, 950, (n, 3)) * [1, 1, 0] + [0, 0, 150]
        target = rng.uniform(50, 950, (n, 3)) * [1, 1, 0] + [0, 0, 150]
        out_dir = Path(run.start.runs_dir) / ep
        out_dir.mkdir(parents=True, exist_ok=True)
        rows: list[dict] = []
        world_pub, net_pub, status_pub = (
            self.bus.publisher(keys.world(ep)),
            self.bus.publisher(keys.net(ep)),
            self.bus.publisher(keys.status(ep)),
        )
        state, reason, tick = EpisodeState.completed, "all ticks done", 0
        handovers = np.zeros(n, dtype=int)
        for tick in range(total):
            if run.stop.wait(self.tick_wall_s):
                state, reason = EpisodeState.stopped, "stopped by request"
                break
            frac = tick / max(total - 1, 1)
            pos = start + (target - start) * frac
            serving = [self._serving(m, tick, n_bs) for m in range(n)]
            ho = [tick in SWITCH_TICKS for _ in range(n)]
            handovers += np.array(ho, dtype=int)
            world_pub.put(
                WorldState(
                    episode_id=ep,
                    tick=tick,
                    sim_time_s=tick * sc.sim.tick_s,
                    uavs=[
                        UavKinematics(
                            position_m=tuple(p),
                            velocity_mps=(1.0, 0.0, 0.0),
                            euler_rad=(0, 0, 0),
                            angular_velocity_radps=(0, 0, 0),
                            rpm=(1e4, 1e4, 1e4, 1e4),
                        )
                        for p in pos
                    ],
                    targets_m=[tuple(t) for t in target],
                    active=[True] * n,
                )
            )
            rates = [5e6 + 1e5 * m for m in range(n)]
            net_pub.put(
                NetworkState(
                    episode_id=ep,
                    tick=tick,
                    serving_node=serving,
                    serving_distance_m=[100.0] * n,
                    sinr_db=[10.0 - m for m in range(n)],
                    rate_bps=rates,
                    weighted_rate_bps=rates,
                    handover=ho,
                    handover_count=handovers.tolist(),
                    loads=[0] * n_bs + [sum(1 for s in serving if s == -1)],
                    haps_load_bps=float(sum(r for r, s in zip(rates, serving, strict=True) if s == -1)),
                    haps_capacity_bps=sc.channel.haps_capacity_bps,
                )
            )
            rows.append({"tick": tick, "mean_rate_bps": float(np.mean(rates)), "handovers": int(handovers.sum())})
            if tick == SWITCH_TICKS[0]:
                self.bus.publish(
                    keys.events(ep, "haps"),
                    HapsDirective(
                        episode_id=ep, tick=tick, action=HapsActionKind.offload, uav_ids=[0], rationale="load"
                    ),
                )
                self.bus.publish(
                    keys.events(ep, "reflection"),
                    Reflection(
                        episode_id=ep,
                        tick=tick,
                        tier="uav",
                        agent_id="uav-0",
                        scalar_reward=-1.5,
                        note="too close to uav 1; climb earlier",
                    ),
                )
                self.bus.publish(
                    keys.events(ep, "llm"),
                    LlmExchange(
                        episode_id=ep,
                        tick=tick,
                        tier="uav",
                        agent_id="uav-0",
                        backend="rule",
                        model="rule",
                        prompt="P_stat ⊕ p_dyn ⊕ P_mem",
                        answer='{"maneuver": "cruise"}',
                        outcome="valid",
                        latency_s=0.0,
                    ),
                )
            if tick % sc.sim.decision_hz == 0:
                run.status = self._status(ep, EpisodeState.running, tick, total, rows)
                status_pub.put(run.status)
        metrics = {"ticks": len(rows), "handovers": int(handovers.sum()), "mean_rate_bps": 5e6}
        (out_dir / "metrics.json").write_text(json.dumps(metrics))
        with open(out_dir / "ticks.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=["tick", "mean_rate_bps", "handovers"])
            w.writeheader()
            w.writerows(rows)
        run.status = self._status(ep, state, len(rows), total, rows, reason, metrics)
        status_pub.put(run.status)

    @staticmethod
    def _serving(m: int, tick: int, n_bs: int) -> int:
        if tick < SWITCH_TICKS[0]:
            return m % n_bs
        if tick < SWITCH_TICKS[1]:
            return -1
        return (m + 1) % n_bs

    @staticmethod
    def _status(ep, state, tick, total, rows, reason="", metrics=None) -> EpisodeStatus:
        live = metrics or {
            "mean_rate_bps": rows[-1]["mean_rate_bps"],
            "r_tran": 0.5,
            "handovers": rows[-1]["handovers"],
        }
        return EpisodeStatus(episode_id=ep, state=state, tick=tick, total_ticks=total, reason=reason, metrics=live)
