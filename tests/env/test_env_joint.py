"""SkylaneParallelEnv with the joint action space (intent × tele, EnvConfig.action_space = 'joint') and the
multi-objective reward (EnvConfig.vector_reward): PettingZoo's API test, determinism, the chosen intent
flying the UAV, and MOMAland's reward contract checked by hand (momaland itself is not installed: it pulls
wandb, pygame and PyOpenGL)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from env_helpers import open_env, rollout, same
from gymnasium import spaces
from pettingzoo.test import parallel_api_test

from skylane.cognition.discretize import UAV_EMBED_NAMES
from skylane.lab.env import EnvConfig
from skylane.schemas.intents import N_INTENTS, intent_index, joint_action
from skylane.uav_agent.joint import JOINT_REWARD_WEIGHTS
from skylane.uav_agent.joint_state import joint_state_dim
from skylane.uav_agent.tele_state import tele_state_dim

JOINT = EnvConfig(action_space="joint")


@pytest.fixture(scope="module")
def env():
    with open_env(config=JOINT) as e:
        yield e


def test_parallel_api_test_joint_space(env):
    with warnings.catch_warnings():
        warnings.filterwarnings("error", module=r"pettingzoo\.")
        parallel_api_test(env, num_cycles=100)


def test_joint_spaces_mask_and_scalar_reward(env):
    obs, infos = env.reset(seed=2)
    n_act = N_INTENTS * (env.n_bs + 2)
    assert env.metadata["name"] == "skylane_joint_v0"
    for a in env.agents:
        assert env.action_space(a) is env.action_space(a) and env.action_space(a).n == n_act
        assert obs[a].shape == (joint_state_dim(env.n_bs),) and env.observation_space(a).contains(obs[a])
        assert infos[a]["action_mask"].shape == (n_act,)
    _, rew, _, _, infos = env.step(dict.fromkeys(env.agents, joint_action(intent_index("cruise"), 0, env.n_bs)))
    w = np.asarray(JOINT_REWARD_WEIGHTS)
    for a in env.agents:  # the scalar is w·R with ddqn-joint's w
        assert rew[a] == pytest.approx(float(infos[a]["reward_vector"].astype(np.float64) @ w), rel=1e-5)
    with pytest.raises(ValueError, match=r"expected an integer in \[0, 59\] \(intent · 6 \+ tele"):
        env.step(dict.fromkeys(env.agents, n_act))


def test_same_seed_same_joint_episode(env):
    a = rollout(env, seed=11, n_steps=30)
    b = rollout(env, seed=11, n_steps=30)
    with open_env(config=JOINT) as other:  # a second env with its own stack
        c = rollout(other, seed=11, n_steps=30)
    for x in (b, c):
        assert same(a[0], x[0]) and same(a[2], x[2]) and a[1] == x[1]
    d = rollout(env, seed=11, n_steps=30, action_seed=6)  # other actions: the policy does fly the UAVs
    assert not same(a[0], d[0])


def test_the_chosen_intent_flies_the_uav(env):
    """Climbing 20 m vs descending 20 m from the same start: after 2 s the altitudes have parted (the decoder
    starts a climb gently: ~5 m apart by then)."""
    alt = tele_state_dim(env.n_bs) + UAV_EMBED_NAMES.index("altitude")

    def altitude_after(name: str) -> float:
        obs, _ = env.reset(seed=3)
        for _ in range(40):
            obs, *_ = env.step(dict.fromkeys(env.agents, joint_action(intent_index(name), 0, env.n_bs)))
        return float(obs["uav-0"][alt])

    up, down = altitude_after("climb_20"), altitude_after("descend_20")
    band = env.scenario.sim.altitude_band_m
    assert (up - down) * (band[1] - band[0]) > 3.0  # metres apart


def test_vector_reward_meets_momaland_contract():
    """MOMAland's MOParallelEnv: reward_space(agent) a Box returned as the same object; each step's reward
    a finite numeric numpy array of that space's shape (momaland/test/api_test.py, test_reward)."""
    with open_env(config=EnvConfig(action_space="joint", vector_reward=True)) as env:
        with warnings.catch_warnings():
            warnings.filterwarnings("error", module=r"pettingzoo\.")
            parallel_api_test(env, num_cycles=30)
        env.reset(seed=4)
        rng = np.random.default_rng(0)
        while env.agents:
            _, rew, _, _, infos = env.step({a: int(rng.integers(env.action_space(a).n)) for a in env.agents})
            for a, r in rew.items():
                space = env.reward_space(a)
                assert space is env.reward_space(a) and isinstance(space, spaces.Box)
                assert isinstance(r, np.ndarray) and r.shape == space.shape == (4,) and r.dtype == np.float32
                assert np.isfinite(r).all() and np.array_equal(r, infos[a]["reward_vector"])
