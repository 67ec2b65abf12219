"""Learning while evaluated as a per-method switch (skylane.lab.learning): the derived variants
``<method>-learn`` (within each episode, from the checkpoint) and ``<method>-carried`` (a serial chain in
seed order that carries one learner across the cell's episodes), how a sweep plans and records them, and that
a cut chain resumes to the same records."""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterator

import pytest

from skylane.lab import experiments as xp
from skylane.lab import methods as mth
from skylane.lab.learning import LearningMode
from skylane.lab.records import EPISODES_FILE, read_records
from skylane.lab.sweep import Executor, plan, run_sweep
from skylane.schemas import ScenarioConfig
from skylane.schemas import overrides as ov

WALL = {"wall_time_s", "real_time_factor", "setup_s", "latency_s"}


def experiment(methods: list[str], episodes: int = 2, densities=(2, 3)) -> xp.Experiment:
    exp = xp.Experiment.model_validate(
        {
            "name": "learning-modes",
            "base_scenario": "paper-m5",
            "methods": methods,
            "densities": list(densities),
            "episodes": episodes,
            "duration_s": 2.0,
            "warmup": {"episodes": 0},
        }
    )
    xp.check(exp)
    return exp


def test_learning_variants_are_derived_by_name_labelled_and_switch_learning_on():
    carried, learn = mth.get("ddqn-joint-carried"), mth.get("proposed-learn")
    assert carried.learning is LearningMode.carried and learn.learning is LearningMode.episode
    assert "carried across episodes" in carried.label and "within each episode" in learn.label
    assert carried.kind is mth.MethodKind.baseline and carried.memory is mth.MemoryMode.fresh
    sc = carried.scenario(ScenarioConfig())
    assert (
        sc.agents.ddqn_train and sc.agents.motion_selector.value == "joint" and sc.agents.joint.checkpoint == "default"
    )
    assert learn.scenario(ScenarioConfig()).agents.ddqn_train and "learning:" in learn.changes()
    assert mth.get("ddqn-joint").learning is LearningMode.off  # every shipped method acts from its checkpoint
    with pytest.raises(mth.UnknownMethod):
        mth.get("nope-carried")
    no_learner = mth.Method(
        name="stay-learn", label="x", kind=mth.MethodKind.ablation, description="x",
        overrides={"agents": {"tele_selector": "stay"}}, learning=LearningMode.episode,
    )  # fmt: skip
    with pytest.raises(ov.OverrideError, match="runs no learner"):
        no_learner.scenario(ScenarioConfig())


def test_a_sweep_plans_one_chain_per_cell_in_seed_order(tmp_path):
    exp = experiment(["proposed", "ddqn-joint-carried"], episodes=3)
    tasks = plan(exp, tmp_path)
    chains = [t for t in tasks if t.kind == "chain"]
    assert [(t.method, t.n_uavs) for t in chains] == [("ddqn-joint-carried", 2), ("ddqn-joint-carried", 3)]
    assert tasks[:2] == chains  # planned first: they run longest
    for c in chains:
        assert [sc.seed for sc in c.scenarios] == [xp.episode_seed(0, c.n_uavs, i) for i in range(3)]
    assert sorted((t.method, t.n_uavs, t.seed_index) for t in tasks[2:]) == [
        ("proposed", n, i) for n in (2, 3) for i in range(3)
    ]


class InlineExecutor(Executor):
    """Runs each task in this process when submitted (one slot): the worker's code, no pool."""

    slots = 1

    def __init__(self) -> None:
        self.done: dict[int, str | BaseException] = {}

    def submit(self, task_json: str) -> object:
        from skylane.lab.worker import run_task_json

        h = len(self.done)
        try:
            self.done[h] = run_task_json(task_json)
        except Exception as exc:  # as a pool reports a lost worker
            self.done[h] = exc
        return h

    def wait(self, handles: list) -> Iterator[tuple[object, str | BaseException]]:
        for h in handles:
            yield h, self.done.pop(h)


def metrics(rec) -> dict:
    return {k: v for k, v in rec.metrics.items() if k not in WALL}


@pytest.mark.slow
def test_a_carried_chain_flies_in_seed_order_carries_its_learner_is_flagged_and_resumes_identically(tmp_path):
    from skylane.lab.worker import close_worker

    exp = experiment(["ddqn-joint-learn", "ddqn-joint-carried"], episodes=3, densities=(2,))
    try:
        res = run_sweep(exp, results=tmp_path, executor=InlineExecutor(), progress=False)
        assert res.ok == res.total == 6 and res.failed_attempts == 0
        recs = list(read_records(tmp_path))
        learn = sorted((r for r in recs if r.key.method == "ddqn-joint-learn"), key=lambda r: r.seed_index)
        chain = [r for r in recs if r.key.method == "ddqn-joint-carried"]
        assert all(r.status == "ok" for r in recs)
        assert all(r.learning is not None and r.learning.mode is LearningMode.episode for r in learn)
        assert [(r.seed_index, r.key.seed, r.learning.chain_index) for r in chain] == [
            (i, xp.episode_seed(0, 2, i), i) for i in range(3)
        ]  # recorded in seed order, each with its place in the chain
        assert {r.learning.chain_start_seed for r in chain} == {xp.episode_seed(0, 2, 0)}
        steps = [r.learning.learner_env_steps for r in chain]
        gain = [b - a for a, b in itertools.pairwise(steps)]
        assert gain[0] > 0 and gain == [gain[0]] * 2  # one learner, carried: each episode adds its transitions
        # the chain's first episode starts where a within-episode learner does: the shipped checkpoint
        assert metrics(chain[0]) == metrics(learn[0])
        # cut the chain's last record (a killed sweep): the resumed sweep flies the chain again from its start
        # and appends only the missing record, equal to the one cut
        path = tmp_path / EPISODES_FILE
        lines = path.read_text().splitlines()
        cut = next(i for i, line in enumerate(lines) if json.loads(line)["key"]["seed"] == chain[2].key.seed)
        path.write_text("\n".join(lines[:cut] + lines[cut + 1 :]) + "\n")
        res2 = run_sweep(exp, results=tmp_path, executor=InlineExecutor(), progress=False)
        assert res2.skipped == 5 and res2.ok == 1
        again = [r for r in read_records(tmp_path) if r.key.method == "ddqn-joint-carried"]
        assert len(again) == 3 and metrics(again[-1]) == metrics(chain[2])
        assert again[-1].learning == chain[2].learning
    finally:
        close_worker()
