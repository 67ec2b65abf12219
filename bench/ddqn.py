"""DDQN cost per call: action selection for a host's UAVs and one gradient step, with 1 vs N torch threads,
and the acting forward pass in torch vs numpy (what ``q_values`` uses) side by side.

Prints JSON. ``python bench/ddqn.py [--n-uav 30] [--steps 200]``. Threads are compared side by side in
one run (torch.set_num_threads is process-wide, so each setting runs in turn on the same learner).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import torch

from skylane.uav_agent.ddqn import DdqnConfig, DdqnLearner
from skylane.uav_agent.tele_state import n_tele_actions, tele_state_dim


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n-uav", type=int, default=30)
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args()
    n_bs = 4
    cfg = DdqnConfig(obs_dim=tele_state_dim(n_bs), n_actions=n_tele_actions(n_bs), learning_starts=0, torch_threads=0)
    ln = DdqnLearner(cfg)
    ln.train_mode = True
    rng = np.random.default_rng(0)
    x = rng.random((4096, cfg.obs_dim), dtype=np.float32)
    ln.replay.add(x, rng.integers(0, cfg.n_actions, 4096), rng.random(4096, dtype=np.float32), x, np.zeros(4096))
    states = x[: args.n_uav]
    mask = np.ones((args.n_uav, cfg.n_actions), dtype=bool)
    out = {"n_uav": args.n_uav, "steps": args.steps, "cpu_count": os.cpu_count(), "by_threads": {}}
    for threads in sorted({1, os.cpu_count() or 1}):
        torch.set_num_threads(threads)
        ln.update()  # warm-up
        t = time.perf_counter()
        for _ in range(args.steps):
            ln.update()
        upd = (time.perf_counter() - t) / args.steps
        t = time.perf_counter()
        for _ in range(args.steps):
            ln.act(states, mask)
        act = (time.perf_counter() - t) / args.steps
        t = time.perf_counter()
        for _ in range(args.steps):
            ln.q_values_torch(states)
        fwd_torch = (time.perf_counter() - t) / args.steps
        t = time.perf_counter()
        for _ in range(args.steps):
            ln.q_values(states)
        fwd_numpy = (time.perf_counter() - t) / args.steps
        out["by_threads"][str(threads)] = {
            "update_ms": upd * 1e3,
            "act_ms": act * 1e3,
            "forward_torch_ms": fwd_torch * 1e3,
            "forward_numpy_ms": fwd_numpy * 1e3,
            "forward_ratio_torch_over_numpy": fwd_torch / fwd_numpy,
        }
    one, many = out["by_threads"]["1"], out["by_threads"][str(max(1, os.cpu_count() or 1))]
    out["update_ratio_many_over_one"] = many["update_ms"] / one["update_ms"]
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
