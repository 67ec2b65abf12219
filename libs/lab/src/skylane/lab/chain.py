"""Carried-across-episodes learning in a sweep: one cell's episodes as one serial chain in seed order.

A method with ``learning: carried`` (:mod:`skylane.lab.learning`) carries its learner from one episode to the
next, so an episode depends on all before it. The sweep therefore plans one *chain* task per (method, M)
holding the cell's scenarios in seed-index order (:func:`chain_task`), and one worker flies them one after
the other with one learner attached to its agent host (:func:`run_chain`). Each episode still gets its own
record (with ``learning`` saying mode, position and the learner's transitions so far). The stack is primed
before the learner is attached, so the priming tick teaches it nothing.

A failed episode breaks the chain: the episodes after it are recorded as failed ('chain broken at …') and
the sweep retries the whole chain once. A chain rerun (a retry, or a resumed sweep whose chain was cut)
flies again from its first episode: it is deterministic, so the episodes already recorded come out the same
and only the missing records are appended (:func:`skylane.lab.sweep.run_sweep`).
"""

from __future__ import annotations

from .learning import LearningInfo, LearningMode, carried_learner
from .records import EpisodeKey, EpisodeRecord, scenario_hash
from .worker import EpisodeTask


def chain_task(tasks: list[EpisodeTask]) -> EpisodeTask:
    """The chain of one cell's episode tasks (same method and M), in seed-index order."""
    tasks = sorted(tasks, key=lambda t: t.seed_index)
    first = tasks[0]
    if {(t.method, t.n_uavs) for t in tasks} != {(first.method, first.n_uavs)}:
        raise ValueError("a chain holds the episodes of one (method, M) cell")
    return first.model_copy(
        update={
            "kind": "chain",
            "seed_index": first.seed_index,
            "scenarios": [t.scenarios[0] for t in tasks],
            "scenario_hash": "",
        }
    )


def episode_keys(task: EpisodeTask, code: str) -> list[EpisodeKey]:
    """The record key of every episode of a chain task."""
    return [
        EpisodeKey(
            method=task.method,
            n_uavs=task.n_uavs,
            seed=sc.seed,
            scenario_hash=scenario_hash(sc.model_dump(mode="json")),
            code=code,
        )
        for sc in task.scenarios
    ]


def run_chain(task: EpisodeTask) -> list[EpisodeRecord]:
    """Fly a chain task's episodes in order with one carried learner; one record per episode."""
    from . import methods as mth
    from .worker import _prime, _stack, run_episode

    method = mth.get(task.method)
    stack, key = _stack(method.stack_settings)
    _prime(stack, key, task.scenarios[0], method)
    host = stack["uav-agent"].host
    steps, detach = carried_learner(host, task.scenarios[0])
    start = task.scenarios[0].seed
    records: list[EpisodeRecord] = []
    try:
        for i, sc in enumerate(task.scenarios):
            sub = task.model_copy(
                update={
                    "kind": "episode",
                    "seed_index": task.seed_index + i,
                    "scenarios": [sc],
                    "scenario_hash": scenario_hash(sc.model_dump(mode="json")),
                }
            )
            rec = run_episode(sub)
            rec.learning = LearningInfo(
                mode=LearningMode.carried, chain_index=i, chain_start_seed=start, learner_env_steps=steps()
            )
            records.append(rec)
            if rec.status != "ok":
                break
    finally:
        detach()
    broken = records[-1] if records and records[-1].status != "ok" else None
    for i in range(len(records), len(task.scenarios)):
        sc = task.scenarios[i]
        records.append(
            EpisodeRecord(
                experiment=task.experiment,
                key=episode_keys(task.model_copy(update={"scenarios": [sc]}), records[0].key.code)[0],
                seed_index=task.seed_index + i,
                code_version=records[0].code_version,
                status="failed",
                attempt=task.attempt,
                error=f"chain broken at seed {broken.key.seed if broken else '?'}: not flown",
                wall_s=0.0,
                learning=LearningInfo(mode=LearningMode.carried, chain_index=i, chain_start_seed=start),
            )
        )
    return records
