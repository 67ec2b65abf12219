"""AgentHost cost per tick for M UAVs (no bus): act() on plain ticks and on LLM ticks, by tele selector.

Prints JSON. ``python bench/agent_host.py [--n-uav 30] [--ticks 400]``. All selectors run side by side
in one process on the same observations, so their ratios are comparable on a noisy machine. The
first 20 ticks (torch and decoder warm-up) are left out.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from skylane.cognition.memory import InProcessMemory
from skylane.schemas import AgentAssignment, AgentConfig, ObservationBatch, ScenarioConfig, UavObservation
from skylane.schemas.agent import TeleHints
from skylane.sim.drone import load_drone_model
from skylane.uav_agent.host import AgentHost


def batches(n: int, ticks: int, rng: np.random.Generator) -> list[ObservationBatch]:
    out = []
    pos = rng.uniform((0, 0, 120), (1000, 1000, 250), size=(n, 3))
    for k in range(ticks):
        obs = [
            UavObservation(
                episode_id="bench",
                tick=k,
                uav_id=i,
                position_m=tuple(pos[i] + (0.5 * k, 0, 0)),
                velocity_mps=(10.0, 0.0, 0.0),
                euler_rad=(0.0, 0.05, 0.0),
                angular_velocity_radps=(0.0, 0.0, 0.0),
                rpm=(5000.0,) * 4,
                target_m=(1000.0, float(pos[i, 1]), 150.0),
                serving_node=int(i % 4),
                sinr_db=3.0,
                rate_bps=2e7,
                weighted_rate_bps=5e6,
                last_reward=None if k == 0 else [0.0, 5.0, 0.0, 0.0],
                llm_tick=k % 20 == 0,
            )
            for i in range(n)
        ]
        hints = [TeleHints(best_sinr_db_per_bs=list(rng.normal(2, 4, 4)), node_loads=[8, 7, 8, 7, 0])] * n
        out.append(ObservationBatch.of(obs, hints, tick=k))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n-uav", type=int, default=30)
    ap.add_argument("--ticks", type=int, default=400)
    args = ap.parse_args()
    n, drone = args.n_uav, load_drone_model()
    data = batches(n, args.ticks, np.random.default_rng(0))
    raw = [b.model_dump_json().encode() for b in data]
    t = time.perf_counter()
    for r in raw:
        ObservationBatch.model_validate_json(r)
    decode_ms = (time.perf_counter() - t) / len(raw) * 1e3
    result = {"n_uav": n, "ticks": args.ticks, "decode_batch_ms": decode_ms, "selectors": {}}
    for selector in ("stay", "greedy", "ddqn"):
        sc = ScenarioConfig(n_uavs=n, agents=AgentConfig(tele_selector=selector))
        host = AgentHost("bench", InProcessMemory())
        host.assign(
            AgentAssignment(
                episode_id="bench",
                tick=0,
                host_id="bench",
                uav_ids=list(range(n)),
                drone=drone,
                targets_m=[o.target_m for o in data[0].observations],
                n_bs=4,
                scenario=sc,
            )
        )
        plain, llm = [], []
        for b in data:
            t = time.perf_counter()
            reply = host.act(b)
            dt = time.perf_counter() - t
            reply.model_dump_json()
            if b.tick >= 20:  # the first second warms up torch and the decoder
                (llm if b.tick % 20 == 0 else plain).append(dt)
        result["selectors"][selector] = {
            "plain_tick_ms_p50": float(np.median(plain) * 1e3),
            "llm_tick_ms_p50": float(np.median(llm) * 1e3),
            "mean_tick_ms": float(np.mean(plain + llm) * 1e3),
        }
    s = result["selectors"]
    result["ddqn_over_stay"] = s["ddqn"]["mean_tick_ms"] / s["stay"]["mean_tick_ms"]
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
