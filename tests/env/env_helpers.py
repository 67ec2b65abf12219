"""What the RL-environment tests share: a short scenario, an environment that is always closed, a fixed-action
rollout and the comparison of two rollouts."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from skylane.lab.env import SkylaneParallelEnv

SHORT = {"n_uavs": 3, "duration_s": 3.0}  # 60 ticks: two LLM ticks, one HAPS tick


@contextmanager
def open_env(**kwargs) -> Iterator[SkylaneParallelEnv]:
    """A SkylaneParallelEnv on the short scenario (``overrides`` default SHORT), closed afterwards."""
    kwargs.setdefault("overrides", SHORT)
    env = SkylaneParallelEnv(**kwargs)
    try:
        yield env
    finally:
        env.close()


def rollout(env: SkylaneParallelEnv, seed: int, n_steps: int, action_seed: int = 5):
    """(observations, rewards, reward vectors) of ``n_steps`` steps under a fixed action sequence."""
    rng = np.random.default_rng(action_seed)
    obs, _ = env.reset(seed=seed)
    seen_obs, seen_r, seen_vec = [obs], [], []
    for _ in range(n_steps):
        actions = {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}
        obs, rew, _, _, infos = env.step(actions)
        seen_obs.append(obs)
        seen_r.append(rew)
        seen_vec.append({a: i["reward_vector"] for a, i in infos.items()})
    return seen_obs, seen_r, seen_vec


def same(a: list[dict], b: list[dict]) -> bool:
    """Two rollouts' per-step dicts of arrays are equal, key by key."""
    return all(x.keys() == y.keys() and all(np.array_equal(x[k], y[k]) for k in x) for x, y in zip(a, b, strict=True))
