"""SkylaneParallelEnv over the real in-process stack: PettingZoo's own API test, determinism, a full
episode to its truncation (metrics written, no threads left), terminations, bad input, the step deadline."""

from __future__ import annotations

import json
import threading
import time
import warnings

import numpy as np
import pytest
from env_helpers import SHORT, open_env, rollout, same
from pettingzoo.test import parallel_api_test

from skylane.lab.env import EnvConfig, SkylaneParallelEnv
from skylane.uav_agent.tele_state import tele_state_dim


@pytest.fixture(scope="module")
def env():
    with open_env() as e:
        yield e


def test_parallel_api_test(env):
    with warnings.catch_warnings():
        # The checker reports a live agent missing from a dict (or a dead one present) only as a warning.
        warnings.filterwarnings("error", module=r"pettingzoo\.")
        parallel_api_test(env, num_cycles=100)


def test_spaces_and_first_observation(env):
    obs, infos = env.reset(seed=2)
    assert env.agents == env.possible_agents == ["uav-0", "uav-1", "uav-2"]
    dim = tele_state_dim(env.n_bs)
    for a in env.agents:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.observation_space(a).contains(obs[a]) and obs[a].shape == (dim,)
        assert env.action_space(a).n == env.n_bs + 2
        assert env.reward_space(a).shape == (4,)
        assert infos[a]["tick"] == 0 and infos[a]["action_mask"].shape == (env.n_bs + 2,)
    _, rew, _, _, infos = env.step(dict.fromkeys(env.agents, 0))
    for a in env.agents:  # the scalar is w·R with the tele DDQN's w = (0, 1, 0, 1)
        vec = infos[a]["reward_vector"]
        assert not infos[a]["reward_missing"]
        assert rew[a] == pytest.approx(float(vec[1]) + float(vec[3]), rel=1e-5)


def test_same_seed_same_episode(env):
    a = rollout(env, seed=11, n_steps=40)
    b = rollout(env, seed=11, n_steps=40)  # a reset of the same env
    with open_env() as other:  # and a second env with its own stack
        c = rollout(other, seed=11, n_steps=40)
    for x in (b, c):
        assert same(a[0], x[0]) and same(a[2], x[2])
        assert a[1] == x[1]
    d = rollout(env, seed=12, n_steps=40)
    assert not same(a[0], d[0])  # the seed is the scenario's: other missions and fading


def test_random_rollout_to_truncation_then_close(tmp_path):
    before = set(threading.enumerate())
    env = SkylaneParallelEnv(overrides=SHORT, config=EnvConfig(runs_dir=tmp_path))
    rng = np.random.default_rng(0)
    _, infos = env.reset(seed=3)
    steps, truncs, terms = 0, {}, {}
    while env.agents:  # a random policy over the allowed actions (the mask PettingZoo users expect in infos)
        actions = {a: int(rng.choice(np.flatnonzero(infos[a]["action_mask"]))) for a in env.agents}
        _, _, terms, truncs, infos = env.step(actions)
        steps += 1
    assert steps == env.scenario.n_ticks
    assert all(truncs.values()) and not any(terms.values())
    metrics = json.loads((env.episode_dir / "metrics.json").read_text())
    assert metrics["state"] == "completed" and metrics["ticks"] == env.scenario.n_ticks
    # the runner waited for every step: no host deadline missed, nothing flown on the fallback
    assert metrics["deadline_misses"] == 0 and metrics["fallback_actions"] == 0
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    env.close()
    env.close()
    deadline = time.monotonic() + 5.0
    while (left := [t for t in set(threading.enumerate()) - before if t.is_alive()]) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not left, f"threads left behind: {[t.name for t in left]}"


def test_completed_mission_terminates_once():
    missions = [
        {"origin_m": (200.0, 450.0, 150.0), "target_m": (225.0, 450.0, 150.0)},  # 25 m: done in a few seconds
        {"origin_m": (200.0, 550.0, 150.0), "target_m": (800.0, 550.0, 150.0)},
    ]
    env = SkylaneParallelEnv(overrides={"n_uavs": 2, "duration_s": 8.0, "sim": {"missions": missions}})
    try:
        env.reset(seed=1)
        ended: dict[str, int] = {}
        k = 0
        while env.agents:
            alive = list(env.agents)
            _, _, terms, truncs, infos = env.step(dict.fromkeys(alive, 0))
            k += 1
            assert set(terms) == set(alive)  # every live agent gets each dict, the finished ones once
            for a in alive:
                if terms[a] or truncs[a]:
                    ended[a] = k
                    # the last tick's reward arrives with the stop, mid-episode or at the end
                    assert not infos[a]["reward_missing"] and infos[a]["reward_vector"].shape == (4,)
            assert all(a not in env.agents for a in ended)
        assert terms == {"uav-1": False} and truncs == {"uav-1": True}
        assert 0 < ended["uav-0"] < env.scenario.n_ticks
    finally:
        env.close()


def test_bad_actions_are_refused_clearly(env):
    env.reset(seed=4)
    with pytest.raises(ValueError, match=r"missing \['uav-1'\]"):
        env.step({"uav-0": 0, "uav-2": 0})
    with pytest.raises(ValueError, match=r"'uav-2' is 6: expected an integer in \[0, 5\]"):
        env.step({"uav-0": 0, "uav-1": 0, "uav-2": 6})
    with pytest.raises(ValueError, match=r"'uav-0' is -1"):
        env.step({"uav-0": -1, "uav-1": 0, "uav-2": 0})
    with pytest.raises(ValueError, match=r"'uav-1' is 1.5"):
        env.step({"uav-0": 0, "uav-1": 1.5, "uav-2": 0})
    with pytest.raises(ValueError, match=r"not live: \['uav-9'\]"):
        env.step({"uav-0": 0, "uav-1": 0, "uav-2": 0, "uav-9": 0})
    obs, *_ = env.step({"uav-0": np.int64(1), "uav-1": 0, "uav-2": 5})  # still in step after the refusals
    assert set(obs) == {"uav-0", "uav-1", "uav-2"}


def test_constructor_refusals():
    with pytest.raises(ValueError, match="lockstep"):
        SkylaneParallelEnv(overrides={"mode": "realtime"})
    with pytest.raises(ValueError, match="render_mode"):
        SkylaneParallelEnv(render_mode="human")


def test_a_step_later_than_the_timeout_abandons_the_episode(tmp_path):
    env = SkylaneParallelEnv(
        overrides={"n_uavs": 2, "duration_s": 1.0}, config=EnvConfig(step_timeout_s=0.5, runs_dir=tmp_path)
    )
    try:
        env.reset(seed=5)
        time.sleep(0.8)
        with pytest.raises(RuntimeError, match="step_timeout_s"):
            env.step(dict.fromkeys(env.agents, 0))
        obs, _ = env.reset(seed=5)  # a new episode works
        assert set(obs) == {"uav-0", "uav-1"}
        first = env.episode_dir
        env.step(dict.fromkeys(env.agents, 0))
        env.reset(seed=6)
        stopped = json.loads((first / "metrics.json").read_text())
        assert stopped["state"] == "stopped" and stopped["deadline_misses"] == 0
    finally:
        env.close()
