"""One owner per weight vector, in the scenario (schemas RewardConfig): reflection's w (rewards.weights) and the
tele DDQN's w_tele (rewards.tele_weights). Everything else takes its default from there, and a scenario's
value reaches the learner and the reasoner that use it."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from skylane.cognition.memory import InProcessMemory
from skylane.cognition.rule import RuleUavParams
from skylane.schemas import AgentConfig, RewardConfig, ScenarioConfig, TeleSelector
from skylane.uav_agent.ddqn import DdqnConfig

ROOT = Path(__file__).resolve().parents[2]


def test_the_defaults_come_from_the_scenario_config():
    assert DdqnConfig(obs_dim=3, n_actions=2).reward_weights == RewardConfig().tele_weights == (0.0, 1.0, 0.0, 1.0)
    assert RuleUavParams().reward_weights == RewardConfig().weights
    assert RewardConfig().weights != RewardConfig().tele_weights  # two purposes, two vectors


def test_a_scenarios_weights_reach_the_host(assign_two):
    sc = ScenarioConfig(
        n_uavs=2,
        seed=1,
        rewards={"weights": (1.0, 0.5, 1.0, 1.0), "tele_weights": (0.0, 1.0, 0.0, 2.0)},
        agents=AgentConfig(tele_selector=TeleSelector.ddqn, ddqn_checkpoint=None),
    )
    host, _ = assign_two(InProcessMemory(), sc, "ep1")
    ep = host._episodes["ep1"]
    assert ep.ddqn.cfg.reward_weights == (0.0, 1.0, 0.0, 2.0)  # a DDQN created for the episode learns with it
    assert np.array_equal(ep.w_tele, [0.0, 1.0, 0.0, 2.0]) and np.array_equal(ep.w, [1.0, 0.5, 1.0, 1.0])
    assert ep.policy.p.reward_weights == (1.0, 0.5, 1.0, 1.0)  # the rule reasoner ranks cases by reflection's w


def test_no_other_module_writes_the_vectors_out():
    """The default vectors appear as literals only in their owner (schemas agent_config.py)."""
    literals = {str(RewardConfig().tele_weights), str(RewardConfig().weights)}
    pattern = re.compile("|".join(re.escape(s) for s in literals))
    owner = ROOT / "schemas" / "src" / "skylane" / "schemas" / "agent_config.py"
    found = [
        str(p.relative_to(ROOT))
        for top in ("schemas", "libs", "services")
        for p in (ROOT / top).rglob("*.py")
        if p != owner and pattern.search(p.read_text())
    ]
    assert found == []
