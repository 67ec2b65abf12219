"""Training throughput per method: how fast `skylane lab train METHOD` goes through episodes, so the cost
of the paper's 2000+ episodes is known; and the joint-space RL environment's step rate for outside learners.

    .venv/bin/python bench/train.py [--episodes 3] [--duration-s 10] [--n-uavs 10] [--physics vectorized]

Each method trains ``--episodes`` episodes with learning on from the first transition (learning_starts =
one batch, ε held at its end value so exploration does not change the flight), so the gradient steps of a
steady training run are in the time. Prints JSON per method: UAV steps (UAV-ticks) per wall second,
learner transitions and gradient steps per second, wall seconds per episode, and the hours 2000 episodes
of that length would take; and ``env``: SkylaneParallelEnv(action_space='joint') step() calls per second
with random actions over the mask, and UAV steps per second.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from skylane.lab.env import EnvConfig, SkylaneParallelEnv
from skylane.lab.train import METHODS, _load_base, make_learner, train

STEADY = {"learning_starts": 0, "eps_start": 0.05, "eps_end": 0.05}


def bench_method(method: str, base, episodes: int, duration_s: float, runs: Path) -> dict:
    hp = {**STEADY, "learning_starts": 32 if method == "envelope-morl" else 64}
    learner = make_learner(method, base.channel.n_bs, seed=0, overrides=hp)
    _, res = train(
        method, base, episodes=episodes, seed=0, duration_s=duration_s, runs_dir=runs, eval_episodes=0, learner=learner
    )
    rows = res.episodes[1:] or res.episodes  # the first episode compiles and warms caches
    wall = sum(r["wall_s"] for r in rows)
    ticks = len(rows) * duration_s / base.sim.tick_s
    trans = sum(r["transitions"] for r in rows)
    grads = rows[-1]["grad_steps"] - (res.episodes[0]["grad_steps"] if len(res.episodes) > 1 else 0)
    per_ep = statistics.median(r["wall_s"] for r in rows)
    return {
        "method": method,
        "episodes_timed": len(rows),
        "uav_steps_per_s": round(ticks * base.n_uavs / wall, 1),
        "ticks_per_s": round(ticks / wall, 1),
        "transitions_per_s": round(trans / wall, 1),
        "grad_steps_per_s": round(grads / wall, 1),
        "wall_s_per_episode": round(per_ep, 2),
        "hours_for_2000_episodes": round(2000 * per_ep / 3600, 2),
    }


def bench_env(base, duration_s: float, runs: Path) -> dict:
    env = SkylaneParallelEnv(
        base, overrides={"duration_s": duration_s}, config=EnvConfig(action_space="joint", runs_dir=runs)
    )
    rng = np.random.default_rng(0)
    try:
        _, infos = env.reset(seed=1)
        steps, uav_steps, t0 = 0, 0, time.perf_counter()
        while env.agents:
            acts = {a: int(rng.choice(np.flatnonzero(infos[a]["action_mask"]))) for a in env.agents}
            uav_steps += len(acts)
            _, _, _, _, infos = env.step(acts)
            steps += 1
        wall = time.perf_counter() - t0
    finally:
        env.close()
    return {"steps_per_s": round(steps / wall, 1), "uav_steps_per_s": round(uav_steps / wall, 1), "steps": steps}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--duration-s", type=float, default=10.0)
    ap.add_argument("--n-uavs", type=int, default=10)
    ap.add_argument("--physics", default="vectorized")
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    args = ap.parse_args()
    base = _load_base("default", args.n_uavs, args.physics)
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        results = [bench_method(m, base, args.episodes, args.duration_s, Path(tmp) / m) for m in args.methods]
        env = bench_env(base, args.duration_s, Path(tmp) / "env")
    out = {
        "bench": "train",
        "cpus": os.cpu_count(),
        "load_avg_1m": [load0, os.getloadavg()[0]],
        "n_uavs": args.n_uavs,
        "duration_s": args.duration_s,
        "physics": args.physics,
        "results": results,
        "env_joint": env,
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
