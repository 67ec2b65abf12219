"""Recorder benchmark: what logging one tick of an episode into Rerun costs, by fleet size.

    .venv/bin/python bench/recorder.py [--ticks 1000]

Feeds WorldState + NetworkState per tick (and an EpisodeStatus every 20 ticks) straight into the
recorder's worker, the way its bus callbacks do, with a file sink; optionally also a live gRPC server
sink. Prints JSON: ms per tick and .rrd bytes per tick for M = 10, 30, 100 side by side, and the ratio
of each to the per-tick budget T_fast = 50 ms (a recorder below 1.0 keeps up with a real-time episode).
"""

from __future__ import annotations

import argparse
import json
import socket
import tempfile
import time
from pathlib import Path

import numpy as np

from skylane.gateway.recorder import EpisodeRecorder
from skylane.schemas import (
    ChannelInfo,
    EpisodeState,
    EpisodeStatus,
    NetworkState,
    ScenarioConfig,
    UavKinematics,
    WorldState,
)

TICK_S = 0.05


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def messages(n: int, ticks: int, seed: int = 0) -> list[tuple[str, object]]:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, 1000, (n, 3)) * [1, 1, 0.3]
    out: list[tuple[str, object]] = []
    for k in range(ticks):
        pos = pos + rng.normal(0, 0.5, pos.shape)
        serving = [int(s) for s in rng.integers(-1, 4, n)]
        out.append(
            (
                "world",
                WorldState(
                    episode_id="bench",
                    tick=k,
                    sim_time_s=k * TICK_S,
                    uavs=[
                        UavKinematics(
                            position_m=tuple(p), velocity_mps=(0, 0, 0), euler_rad=(0, 0, 0),
                            angular_velocity_radps=(0, 0, 0), rpm=(1, 1, 1, 1),
                        )
                        for p in pos
                    ],
                    targets_m=[(0.0, 0.0, 0.0)] * n,
                    active=[True] * n,
                ),
            )
        )  # fmt: skip
        out.append(
            (
                "net",
                NetworkState(
                    episode_id="bench", tick=k, serving_node=serving, serving_distance_m=[1.0] * n,
                    sinr_db=[5.0] * n, rate_bps=[1e6] * n, weighted_rate_bps=[1e6] * n, handover=[False] * n,
                    handover_count=[0] * n, loads=[0] * 5, haps_load_bps=1e6, haps_capacity_bps=1e8,
                ),
            )
        )  # fmt: skip
        if k % 20 == 0:
            out.append(
                ("status", EpisodeStatus(episode_id="bench", state=EpisodeState.running, tick=k, metrics={"r": 1.0}))
            )
    return out


def run(n: int, ticks: int, live: bool) -> dict:
    sc = ScenarioConfig(n_uavs=n, duration_s=ticks * TICK_S)
    msgs = messages(n, ticks)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "bench.rrd"
        rec = EpisodeRecorder(None, "bench", path, grpc_port=free_port() if live else None, scenario=sc)  # type: ignore[arg-type]
        rec._info_tried = True  # geometry without a bus
        rec._info = ChannelInfo(
            episode_id="bench", tick=0, bs_positions_m=[(0, 0, 25)] * 4, bs_sector_azimuth_deg=[[0.0]] * 4,
            haps_position_m=(500, 500, 20000), haps_capacity_bps=1e8, quota_per_node=5,
        )  # fmt: skip
        rec.rrd_path.parent.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        rec.start_sinks()
        for kind, msg in msgs:
            rec.handle(kind, msg)
        rec.close()
        dt = time.perf_counter() - t0
        size = path.stat().st_size
    ms = 1e3 * dt / ticks
    return {"n_uavs": n, "live_grpc": live, "ms_per_tick": round(ms, 3), "bytes_per_tick": size // ticks,
            "ratio_to_t_fast": round(ms / (1e3 * TICK_S), 3)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ticks", type=int, default=1000)
    a = ap.parse_args()
    rows = [run(n, a.ticks, live=False) for n in (10, 30, 100)] + [run(30, a.ticks, live=True)]
    base = rows[0]["ms_per_tick"]
    for r in rows:
        r["ratio_to_m10"] = round(r["ms_per_tick"] / base, 2)
    print(json.dumps({"bench": "recorder", "ticks": a.ticks, "results": rows}, indent=2))


if __name__ == "__main__":
    main()
