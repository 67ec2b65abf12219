"""RL environment overhead: the same episode through SkylaneParallelEnv ('stay' for every UAV) and run
plainly on the in-process stack with the 'stay' tele selector, side by side.

    .venv/bin/python bench/env.py [--n-uavs 4 10] [--duration-s 10] [--repeats 3]

Prints JSON: × real time of the tick loop for both (median of the repeats, with the range), their ratio, and
the environment's mean wall time per step() call. Both runs fly the same scenario and seed, so the metrics
other than timings must be equal (``identical_metrics``): the environment changes who decides, not what.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from skylane.cli.episodes import run_over_bus
from skylane.lab.env import SMALL_DEFAULT, EnvConfig, SkylaneParallelEnv
from skylane.lab.stack import InProcessStack
from skylane.schemas import EpisodeStart, ScenarioConfig, TeleSelector, scenarios

TIMING = ("wall_time_s", "setup_s", "real_time_factor", "latency_s", "events", "state", "reason", "scenario")


def through_env(sc: ScenarioConfig, seed: int, runs: Path) -> tuple[dict, float]:
    env = SkylaneParallelEnv(sc, config=EnvConfig(runs_dir=runs))
    try:
        env.reset(seed=seed)
        steps, t = 0, 0.0
        while env.agents:
            t0 = time.perf_counter()
            env.step(dict.fromkeys(env.agents, 0))
            t += time.perf_counter() - t0
            steps += 1
        return env.last_status.metrics, t / max(steps, 1)
    finally:
        env.close()


def plain(sc: ScenarioConfig, seed: int, runs: Path) -> dict:
    data = sc.model_dump()
    data.update(seed=seed)
    data["agents"] = {**data["agents"], "tele_selector": TeleSelector.stay.value, "memory_fresh": True}
    over = {"memory-store": {"db_path": str(runs / "mem.sqlite")}}
    with InProcessStack(settings_overrides=over) as stack:
        start = EpisodeStart(
            episode_id=f"plain-{seed}", scenario=ScenarioConfig.model_validate(data), runs_dir=str(runs)
        )
        return run_over_bus(stack.bus, start, False).metrics


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n-uavs", type=int, nargs="+", default=[4, 10])
    ap.add_argument("--duration-s", type=float, default=SMALL_DEFAULT["duration_s"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.n_uavs:
            data = scenarios.load("default").model_dump()
            data.update(n_uavs=n, duration_s=args.duration_s)
            sc = ScenarioConfig.model_validate(data)
            env_x, plain_x, step_ms, same = [], [], [], True
            for rep in range(args.repeats):
                m_env, per_step = through_env(sc, args.seed, Path(tmp) / f"env-{n}-{rep}")
                m_plain = plain(sc, args.seed, Path(tmp) / f"plain-{n}-{rep}")
                env_x.append(m_env["real_time_factor"])
                plain_x.append(m_plain["real_time_factor"])
                step_ms.append(per_step * 1e3)
                same &= {k: v for k, v in m_env.items() if k not in TIMING} == {
                    k: v for k, v in m_plain.items() if k not in TIMING
                }
            out.append(
                {
                    "n_uavs": n,
                    "duration_s": args.duration_s,
                    "env_x_real_time": round(statistics.median(env_x), 2),
                    "env_range": [round(min(env_x), 2), round(max(env_x), 2)],
                    "plain_x_real_time": round(statistics.median(plain_x), 2),
                    "plain_range": [round(min(plain_x), 2), round(max(plain_x), 2)],
                    "ratio_env_over_plain": round(statistics.median(env_x) / statistics.median(plain_x), 2),
                    "step_call_ms": round(statistics.median(step_ms), 3),
                    "identical_metrics": same,
                }
            )
    print(
        json.dumps(
            {"bench": "env", "cpus": os.cpu_count(), "load_avg_1m": os.getloadavg()[0], "results": out}, indent=2
        )
    )


if __name__ == "__main__":
    main()
