"""One episode of a sweep, in a worker process: the function a process pool and Ray tasks both run.

A worker keeps ONE in-process stack (channel, haps-meta, uav-agent on a lone bus session, memory in
process) for all its episodes — starting one costs seconds — per distinct ``stack_settings`` of the
methods it runs, and runs each episode with :class:`skylane.sim.episode.EpisodeRunner` directly, with no
world publishing. The kernels compile (or load from numba's cache) on the worker's first episode only.
Before each episode the stack gets new memory pools (:mod:`skylane.lab.memory_state`) and the method's
``prepare`` hook runs; after it the hook is undone. Everything an episode depends on is in its
:class:`EpisodeTask` (the full scenario, seed included), so the result does not depend on the worker or
on what ran before.

Tasks and results cross the process boundary as JSON strings (one format for the pool and for Ray).
"""

from __future__ import annotations

import logging
import os
import socket
import time
import traceback
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from skylane.cognition import usage
from skylane.runtime.version import code_version
from skylane.schemas import EpisodeStart, ScenarioConfig

from . import methods as mth
from .learning import LearningInfo, LearningMode
from .memory_state import EpisodeMemory, Snapshot, install, load_snapshot
from .records import EpisodeKey, EpisodeRecord

log = logging.getLogger("skylane.lab.worker")

#: The services an episode needs besides its runner (the agents keep their memory in process).
SERVICES = ("channel", "haps-meta", "uav-agent")
BASE_SETTINGS: dict[str, dict] = {"uav-agent": {"memory": "inprocess"}, "haps-meta": {"memory": "inprocess"}}


class EpisodeTask(BaseModel):
    """Everything one episode (or one warm-up chain) needs; built by the sweep's parent."""

    model_config = ConfigDict(extra="forbid")

    kind: str = Field(default="episode", pattern="^(episode|warmup|chain)$")
    experiment: str
    method: str
    n_uavs: int
    seed_index: int = 0
    scenarios: list[ScenarioConfig] = Field(
        description="One scenario; a warm-up or a carried-learning chain (skylane.lab.chain): its chain, in order."
    )
    scenario_hash: str = ""
    memory: str | None = Field(default=None, description="Snapshot file to start from; None: fresh pools.")
    memory_sha: str | None = None
    results_dir: str = Field(description="Absolute; artifacts go under <results>/episodes/ or memory/.")
    attempt: int = 1
    meta: dict = Field(default_factory=dict, description="Warm-up: the snapshot's meta line.")


# --- per-process state ------------------------------------------------------------------------------
_STACKS: dict[str, object] = {}
#: Memory snapshots loaded by this worker, oldest first: one per density of the sweep (the grid's tasks
#: cycle through the densities for every seed, so keeping only the last would reload one almost every task).
_SNAPSHOTS: dict[tuple[str, str], Snapshot] = {}
SNAPSHOTS_KEPT = 8
_PRIMED: set[tuple[str, str]] = set()
_WORKER = f"{socket.gethostname()}:{os.getpid()}"


def pin_code_version(commit: str | None, dirty: bool | None) -> None:
    """Make this process report the driver's code version (the version source reads these variables first):
    a local worker runs the driver's checkout, and a commit made in it while the sweep runs must not split
    the sweep's records into two versions. The label is the one taken when the sweep started."""
    if commit is None:
        return
    os.environ["SKYLANE_GIT_COMMIT"] = commit
    if dirty is None:
        os.environ.pop("SKYLANE_GIT_DIRTY", None)
    else:
        os.environ["SKYLANE_GIT_DIRTY"] = "1" if dirty else "0"
    code_version.cache_clear()


def init_worker(log_level: str = "WARNING", commit: str | None = None, dirty: bool | None = None) -> None:
    """Process-pool initializer: JSON logs at ``log_level`` (the services log every episode at INFO) and the
    driver's code version (:func:`pin_code_version`)."""
    from multiprocessing import util

    from skylane.runtime.logs import configure_logging

    global _WORKER
    _WORKER = f"{socket.gethostname()}:{os.getpid()}"
    configure_logging("lab-sweep", f"worker-{os.getpid()}", log_level)
    pin_code_version(commit, dirty)
    # A pool worker joins its non-daemon threads before it exits (the stack's Zenoh session, the host's
    # thread pool): stop the stacks first, in multiprocessing's exit hook, or the process never ends.
    util.Finalize(None, close_worker, exitpriority=100)


def _stack(settings: dict[str, dict]):
    import json

    from skylane.schemas.overrides import merge

    from .stack import InProcessStack

    key = json.dumps(settings, sort_keys=True)
    st = _STACKS.get(key)
    if st is None:
        over = {s: merge(BASE_SETTINGS.get(s, {}), settings.get(s, {})) for s in {*BASE_SETTINGS, *settings}}
        st = InProcessStack(services=SERVICES, settings_overrides=over)
        st.start()
        _STACKS[key] = st
    return st, key


def _drop_stack(key: str) -> None:
    for k in [k for k in _PRIMED if k[0] == key]:
        _PRIMED.discard(k)
    st = _STACKS.pop(key, None)
    if st is not None:
        try:
            st.stop()
        except Exception:  # a broken stack is dropped either way
            log.warning("stopping a broken stack failed", exc_info=True)


def close_worker() -> None:
    for key in list(_STACKS):
        _drop_stack(key)


def _snapshot(path: str, sha: str | None) -> Snapshot:
    snap = _SNAPSHOTS.get((path, sha or ""))
    if snap is None:
        snap = load_snapshot(Path(path))
        if sha and snap.sha != sha:
            raise RuntimeError(f"memory snapshot {path} changed since the sweep started (sha {snap.sha}, not {sha})")
        while len(_SNAPSHOTS) >= SNAPSHOTS_KEPT:
            _SNAPSHOTS.pop(next(iter(_SNAPSHOTS)))
        _SNAPSHOTS[(path, sha or "")] = snap
    return snap


def _prime(stack, key: str, sc: ScenarioConfig, method: mth.Method) -> None:
    """Once per stack and method: a one-tick episode of ``sc`` (artifacts and memory thrown away), so that
    lazy imports, checkpoint formats and kernels load outside a real episode's deadlines (a fresh worker's
    first host assignment can otherwise miss the runner's assignment timeout on a loaded machine)."""
    import tempfile

    if (key, method.name) in _PRIMED:
        return
    _PRIMED.add((key, method.name))
    one = sc.model_copy(update={"duration_s": sc.sim.tick_s, "seed": 0})
    install(stack, EpisodeMemory())
    with tempfile.TemporaryDirectory(prefix="skylane-prime-") as tmp:
        res = _run(stack, one, "prime", Path(tmp), method)
    if res.state.value != "completed":
        log.warning("priming episode did not complete", extra={"method": method.name, "reason": res.reason})


def _run(stack, sc: ScenarioConfig, episode_id: str, runs_dir: Path, method: mth.Method):
    from skylane.sim.episode import EpisodeRunner

    undo = method.prepare(stack, sc) if method.prepare is not None else None
    try:
        start = EpisodeStart(episode_id=episode_id, scenario=sc, runs_dir=str(runs_dir))
        return EpisodeRunner(stack.bus, start, publish_world=False).run()
    finally:
        if undo is not None:
            undo()


def run_episode(task: EpisodeTask) -> EpisodeRecord:
    """Fly ``task``'s episode and return its record (a failure is a record with status 'failed')."""
    t0, c0 = time.monotonic(), time.process_time()
    sc = task.scenarios[0]
    rel = Path("episodes") / task.method / f"M{task.n_uavs}"
    rec = dict(
        experiment=task.experiment,
        key=EpisodeKey(
            method=task.method,
            n_uavs=task.n_uavs,
            seed=sc.seed,
            scenario_hash=task.scenario_hash,
            code=code_version().label,
        ),
        seed_index=task.seed_index,
        code_version=code_version(),
        attempt=task.attempt,
        worker=_WORKER,
    )
    key = None
    try:
        method = mth.get(task.method)
        if method.learning is not LearningMode.off:
            rec["learning"] = LearningInfo(mode=method.learning)  # a chain (skylane.lab.chain) adds its place
        t_once = time.monotonic()
        stack, key = _stack(method.stack_settings)
        _prime(stack, key, sc, method)
        snap = _snapshot(task.memory, task.memory_sha) if task.memory is not None else None
        rec["first_use_s"] = time.monotonic() - t_once
        if snap is None:
            mem, rec["memory"] = EpisodeMemory(), "fresh"
        else:
            mem, rec["memory"] = snap.memory(), snap.label
        install(stack, mem)
        used = usage.snapshot()  # the episode's LLM calls and tokens (one episode at a time per worker)
        try:
            res = _run(stack, sc, f"seed{sc.seed}", Path(task.results_dir) / rel, method)
        finally:
            install(stack, EpisodeMemory())  # what the episode wrote goes with it
            rec["llm"] = usage.since(used)
        rec["metrics"] = res.metrics
        rec["artifacts"] = str(rel / f"seed{sc.seed}") if res.out_dir is not None else None
        if res.state.value == "completed":
            rec["status"] = "ok"
        else:
            rec["status"], rec["error"] = "failed", f"episode {res.state.value}: {res.reason}"
            _drop_stack(key)  # whatever failed (a host that missed its assignment, …) does not outlive it
    except Exception as exc:
        rec["status"] = "failed"
        rec["error"] = f"{type(exc).__name__}: {exc}".strip()[:2000]
        log.warning("episode failed", extra={"method": task.method, "seed": sc.seed, "tb": traceback.format_exc()})
        if key is not None:
            _drop_stack(key)  # the next episode gets a clean stack
    rec["wall_s"], rec["cpu_s"] = time.monotonic() - t0, time.process_time() - c0
    return EpisodeRecord.model_validate(rec)


def run_warmup(task: EpisodeTask) -> dict:
    """Fly the warm-up chain from empty pools and save the snapshot to ``task.memory``; returns
    ``{"sha", "records", "wall_s"}``. A failed warm-up episode is an error (the memory state would not be the
    defined one)."""
    t0 = time.monotonic()
    assert task.memory is not None
    method = mth.get(task.method)
    stack, key = _stack(method.stack_settings)
    _prime(stack, key, task.scenarios[0], method)
    mem = EpisodeMemory()
    runs = Path(task.results_dir) / "memory" / "episodes" / f"M{task.n_uavs}"
    try:
        for sc in task.scenarios:
            install(stack, mem)
            res = _run(stack, sc, f"seed{sc.seed}", runs, method)
            if res.state.value != "completed":
                raise RuntimeError(
                    f"warm-up episode seed {sc.seed} (M = {task.n_uavs}) {res.state.value}: {res.reason}"
                )
    except BaseException:
        _drop_stack(key)
        raise
    finally:
        if key in _STACKS:
            install(stack, EpisodeMemory())
    snap = Snapshot(meta=task.meta, pools=mem.written)
    snap.save(Path(task.memory))
    return {"sha": snap.sha, "records": sum(len(v) for v in snap.pools.values()), "wall_s": time.monotonic() - t0}


def run_task_json(task_json: str) -> str:
    """The entry point of both executors: an :class:`EpisodeTask` as JSON in, JSON out (a record, or the
    warm-up's result)."""
    import json

    task = EpisodeTask.model_validate_json(task_json)
    if task.kind == "warmup":
        return json.dumps(run_warmup(task))
    if task.kind == "chain":
        from .chain import run_chain

        return json.dumps([r.model_dump(mode="json") for r in run_chain(task)])
    return run_episode(task).model_dump_json()
