"""The registered learned baselines (ddqn-joint, envelope-morl): their shipped checkpoints load and fly an
episode as the method catalogue configures it; online learning within an episode (agents.ddqn_train) starts
from the checkpoint every time, so an episode's result does not depend on what ran before; each shipped
checkpoint has its training record beside it."""

from __future__ import annotations

import json

import pytest

from skylane.lab import methods
from skylane.lab.stack import InProcessStack
from skylane.lab.train import IN_PROCESS_MEMORY, SERVICES, run_one
from skylane.schemas import ScenarioConfig, scenarios
from skylane.schemas import overrides as ov
from skylane.schemas.joint_config import JointAlgorithm
from skylane.uav_agent.checkpoints import DEFAULT_CHECKPOINTS
from skylane.uav_agent.host import DEFAULT_CHECKPOINT

BASELINES = {"ddqn-joint": JointAlgorithm.ddqn, "envelope-morl": JointAlgorithm.envelope}
SMALL = {"n_uavs": 4, "duration_s": 3.0, "sim": {"backend": "vectorized"}}


def base() -> ScenarioConfig:
    return ov.apply(ScenarioConfig, scenarios.load("default"), SMALL)


@pytest.mark.parametrize("name", BASELINES)
def test_baselines_are_registered_truthfully(name):
    m = methods.get(name)
    assert m.kind is methods.MethodKind.baseline and "learned" in m.label and "LLM" not in m.label
    sc = m.scenario(base())
    assert sc.agents.motion_selector.value == "joint" and sc.agents.joint.algorithm is BASELINES[name]
    assert sc.agents.joint.checkpoint == "default" and m.memory is methods.MemoryMode.fresh


@pytest.mark.parametrize("path", [*DEFAULT_CHECKPOINTS.values(), DEFAULT_CHECKPOINT])
def test_every_shipped_checkpoint_has_its_training_record(path):
    rec = json.loads(path.with_suffix(".json").read_text())
    # the tele DDQN's predates 'skylane lab train' and names the command of its time
    assert rec["command"].startswith(("skylane lab train ", "skylane train ddqn ")) and rec["n_bs"] == 4
    b = rec["budget"]
    assert b["episodes"] > 0 and b["simulated_s"] > 0 and b["wall_s"] > 0 and b["training_seeds"]
    assert isinstance(rec["converged"], bool) and rec["action_space"] in ("tele", "joint")


@pytest.mark.slow
@pytest.mark.parametrize("name", BASELINES)
def test_shipped_checkpoint_flies_an_episode_and_online_learning_is_order_free(name, tmp_path):
    m = methods.get(name)
    sc = m.scenario(base())
    learn = ov.apply(ScenarioConfig, sc, {"agents": {"ddqn_train": True}})
    with InProcessStack(services=SERVICES, settings_overrides=IN_PROCESS_MEMORY) as stack:
        greedy = run_one(stack, sc, f"g-{name}", tmp_path)
        a1 = run_one(stack, learn.model_copy(update={"seed": 11}), f"a1-{name}", tmp_path)
        run_one(stack, learn.model_copy(update={"seed": 12}), f"b-{name}", tmp_path)
        a2 = run_one(stack, learn.model_copy(update={"seed": 11}), f"a2-{name}", tmp_path)
    label = name
    # 4 UAVs decide at ticks 0, 20 and 40 of the 60-tick episode, from the shipped checkpoint
    assert greedy["decision_outcomes"]["uav"] == {label: 12}
    assert greedy["fallback_actions"] == 0 and greedy["deadline_misses"] == 0
    keys = ("transport_reward", "telecom_reward", "handover_probability", "episode_return_mean")
    assert {k: a1[k] for k in keys} == {k: a2[k] for k in keys}  # the episode between changed nothing


@pytest.mark.slow
def test_the_sweep_harness_flies_the_baselines_from_their_checkpoints(tmp_path):
    """The smoke experiment's baseline tasks, as `skylane lab sweep` plans them, run by its worker."""
    from skylane.lab import experiments as xp
    from skylane.lab.sweep import plan
    from skylane.lab.worker import close_worker, run_episode

    tasks = [t for t in plan(xp.load("smoke"), tmp_path) if t.method in BASELINES and t.n_uavs == 2]
    assert sorted({t.method for t in tasks}) == sorted(BASELINES) and all(t.memory is None for t in tasks)
    try:
        recs = [run_episode(tasks[0]), run_episode(next(t for t in tasks if t.method != tasks[0].method))]
    finally:
        close_worker()
    for rec in recs:
        assert rec.status == "ok", rec.error
        m = rec.metrics
        # 2 UAVs decide at ticks 0 and 20 of the 40-tick (2 s) episode, from the shipped checkpoint
        assert m["decision_outcomes"]["uav"] == {rec.key.method: 4} and m["deadline_misses"] == 0
