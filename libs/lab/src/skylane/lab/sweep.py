"""``skylane lab sweep``: every episode of an experiment, on a local process pool or as Ray tasks.

The grid is (seed index, M, method) — seed-major, so a sweep stopped half-way has every cell filled to
about the same depth and every (M, seed) flown by every method (paired comparisons). The parent alone
writes ``<results>/episodes.jsonl`` (:func:`skylane.lab.records.append_record`, one fsynced line per
finished episode); a rerun skips the keys already there, so a killed sweep (kill -9 included) resumes
where it stopped. A failed episode is recorded with its error and retried once; it never stops the sweep.
Before the episodes, the warm-up memory of each density that a ``warm`` method needs is built (or reused
if its snapshot is already under ``<results>/memory/``).

Both executors run :func:`skylane.lab.worker.run_task_json`; an episode's scenario, seed included, is
fixed by the parent (:func:`skylane.lab.experiments.episode_scenario`), never by a worker or the order.
A method that carries its learner across episodes (``learning: carried``) has each of its cells planned as
one chain task, its episodes in seed order in one worker (:mod:`skylane.lab.chain`); its records are still
one per episode.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor
from concurrent.futures import wait as futures_wait
from dataclasses import dataclass, field
from pathlib import Path

from skylane.runtime.version import code_version

from . import experiments as xp
from . import methods as mth
from .memory_state import load_snapshot, snapshot_path
from .records import EPISODES_FILE, EpisodeRecord, append_record, read_records, scenario_hash
from .worker import EpisodeTask

#: Results land in results/<experiment>/ unless --results names a folder.
RESULTS_ROOT = Path("results")


class SweepError(RuntimeError):
    """A sweep that cannot start or go on (mixed code versions, a bad warm-up, …): one or two lines."""


# --- the grid ----------------------------------------------------------------------------------------
def cell_key(method: str, n_uavs: int, seed: int, shash: str) -> tuple[str, int, int, str]:
    return (method, n_uavs, seed, shash)


def plan(exp: xp.Experiment, results_dir: Path) -> list[EpisodeTask]:
    """Every episode of ``exp`` (its methods must be registered), seed-major; the cells of a method with
    carried learning as one chain task each (seed order), planned first (they run longest)."""
    exp.registered_methods()
    results_dir = Path(results_dir).resolve()
    warm = {m.name for m in exp.registered_methods() if m.memory is mth.MemoryMode.warm and exp.warmup.episodes}
    tasks = []
    for i in range(exp.episodes):
        for n in exp.densities:
            for name in exp.methods:
                sc = xp.episode_scenario(exp, name, n, i)
                tasks.append(
                    EpisodeTask(
                        experiment=exp.name,
                        method=name,
                        n_uavs=n,
                        seed_index=i,
                        scenarios=[sc],
                        scenario_hash=scenario_hash(sc.model_dump(mode="json")),
                        memory=str(snapshot_path(results_dir, n)) if name in warm else None,
                        results_dir=str(results_dir),
                    )
                )
    _check_checkpoints(tasks)
    carried = {m.name for m in exp.registered_methods() if m.learning is mth.LearningMode.carried}
    if not carried:
        return tasks
    from .chain import chain_task

    chains = [
        chain_task([t for t in tasks if t.method == name and t.n_uavs == n]) for name in carried for n in exp.densities
    ]
    return [
        *sorted(chains, key=lambda c: (exp.methods.index(c.method), c.n_uavs)),
        *(t for t in tasks if t.method not in carried),
    ]


def _check_checkpoints(tasks: list[EpisodeTask]) -> None:
    """Every method's joint checkpoint exists before anything runs (a missing training-seed slot would fail
    every episode of the method): an :class:`~skylane.lab.experiments.ExperimentError` naming the method."""
    from skylane.schemas.joint_config import JointAlgorithm, MotionSelector
    from skylane.uav_agent.checkpoints import resolve_joint_checkpoint

    seen: set[str] = set()
    for t in tasks:
        if t.method in seen:
            continue
        seen.add(t.method)
        a = t.scenarios[0].agents
        if a.motion_selector is MotionSelector.joint and a.joint.algorithm is not JointAlgorithm.external:
            try:
                resolve_joint_checkpoint(a.joint)
            except ValueError as exc:
                raise xp.ExperimentError(f"method {t.method!r}: {exc}") from None


def task_keys(t: EpisodeTask, code: str = "") -> list[tuple[str, int, int, str]]:
    """The cell keys of a task's episodes: one, or a chain's, in order."""
    if t.kind == "chain":
        from .chain import episode_keys

        return [cell_key(k.method, k.n_uavs, k.seed, k.scenario_hash) for k in episode_keys(t, code)]
    return [cell_key(t.method, t.n_uavs, t.scenarios[0].seed, t.scenario_hash)]


def warmup_tasks(exp: xp.Experiment, results_dir: Path, densities: Sequence[int]) -> list[EpisodeTask]:
    results_dir = Path(results_dir).resolve()
    out = []
    for n in densities:
        chain = [xp.warmup_scenario(exp, n, j) for j in range(exp.warmup.episodes)]
        meta = {
            "experiment": exp.name,
            "n_uavs": n,
            "method": exp.warmup.method,
            "seeds": [sc.seed for sc in chain],
            "scenario_hashes": [scenario_hash(sc.model_dump(mode="json")) for sc in chain],
        }
        out.append(
            EpisodeTask(
                kind="warmup",
                experiment=exp.name,
                method=exp.warmup.method,
                n_uavs=n,
                scenarios=chain,
                memory=str(snapshot_path(results_dir, n)),
                results_dir=str(results_dir),
                meta=meta,
            )
        )
    return out


# --- executors ---------------------------------------------------------------------------------------
class Executor:
    """Runs task JSON strings somewhere; ``submit`` returns a handle, ``wait`` yields (handle, result JSON or
    the exception that lost it)."""

    slots: int

    def submit(self, task_json: str) -> object: ...

    def wait(self, handles: list) -> Iterator[tuple[object, str | BaseException]]: ...

    def close(self) -> None: ...


class PoolExecutor(Executor):
    """A local pool of spawned worker processes (each keeps one stack for many episodes)."""

    def __init__(self, workers: int, log_level: str = "WARNING") -> None:
        import multiprocessing as mp

        from .worker import init_worker

        cv = code_version()
        self.workers = self.slots = workers
        self._args = (log_level, cv.commit, cv.dirty)
        self._init = init_worker
        self._ctx = mp.get_context("spawn")  # no fork of a process that holds Zenoh sessions and threads
        self._pool = self._new()

    def _new(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(self.workers, mp_context=self._ctx, initializer=self._init, initargs=self._args)

    def submit(self, task_json: str) -> Future:
        from .worker import run_task_json

        try:
            return self._pool.submit(run_task_json, task_json)
        except RuntimeError:  # a broken pool (a worker died): start a new one
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new()
            return self._pool.submit(run_task_json, task_json)

    def wait(self, handles: list) -> Iterator[tuple[object, str | BaseException]]:
        done, _ = futures_wait(handles, return_when=FIRST_COMPLETED)
        for f in done:
            exc = f.exception()
            yield f, (exc if exc is not None else f.result())

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor(Executor):
    """The same task function as Ray tasks: a local cluster of ``workers`` CPUs when ``address`` is None,
    else the existing cluster at ``address`` ('auto', 'ray://host:10001', 'host:6379')."""

    def __init__(self, workers: int, address: str | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise SweepError("--ray needs Ray: pip install 'skylane-lab[ray]' (ray==2.60.0)") from None
        from .worker import run_task_json

        self.ray = ray
        self._own = not ray.is_initialized()
        if self._own:
            if address is None:  # a local cluster runs this checkout: its workers report the driver's version
                cv = code_version()
                env = {"SKYLANE_GIT_COMMIT": cv.commit} if cv.commit else {}
                if cv.commit and cv.dirty is not None:
                    env["SKYLANE_GIT_DIRTY"] = "1" if cv.dirty else "0"
                ray.init(
                    num_cpus=workers,
                    include_dashboard=False,
                    log_to_driver=False,
                    logging_level="WARNING",
                    runtime_env={"env_vars": env} if env else None,
                )
            else:
                ray.init(address=address, log_to_driver=False, logging_level="WARNING")
        self.slots = max(1, int(ray.cluster_resources().get("CPU", workers)))
        # one CPU each; a task that dies with its worker is not retried by Ray (the sweep retries it once)
        self._remote = ray.remote(num_cpus=1, max_retries=0)(run_task_json)

    def submit(self, task_json: str):
        return self._remote.remote(task_json)

    def wait(self, handles: list) -> Iterator[tuple[object, str | BaseException]]:
        done, _ = self.ray.wait(handles, num_returns=1)
        for ref in done:
            try:
                yield ref, self.ray.get(ref)
            except Exception as exc:  # RayTaskError, WorkerCrashedError, …
                yield ref, exc

    def close(self) -> None:
        if self._own:
            self.ray.shutdown()


# --- progress ----------------------------------------------------------------------------------------
class Progress:
    """Episodes done / total, failures and ETA on stderr: a rich bar on a terminal, else a line every
    ~10 % or 30 s."""

    def __init__(self, name: str, total: int, done: int, enabled: bool = True) -> None:
        self.total, self.done, self.failed, self.start_done = total, done, 0, done
        self.t0 = time.monotonic()
        self.enabled = enabled
        self._bar = None
        self._last = 0.0
        self._t_first: float | None = None
        if enabled and sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
            from rich.progress import Progress as RichProgress

            self._bar = RichProgress(
                TextColumn(f"[bold]sweep {name}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("episodes  failed {task.fields[failed]}"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=Console(stderr=True),
            )
            self._task = self._bar.add_task("sweep", total=total, completed=done, failed=0)
            self._bar.start()
        elif enabled:
            print(f"sweep {name}: {done}/{total} episodes done before this run", file=sys.stderr, flush=True)

    def eta_s(self) -> float | None:
        """From the pace since this run's first finished episode (worker start and warm-up excluded)."""
        ran = self.done - self.start_done - 1
        if ran <= 0 or self._t_first is None:
            return None
        return (time.monotonic() - self._t_first) / ran * (self.total - self.done)

    def advance(self, failed: bool) -> None:
        if self._t_first is None:
            self._t_first = time.monotonic()
        self.done += 1
        self.failed += failed
        if self._bar is not None:
            self._bar.update(self._task, completed=self.done, failed=self.failed)
        elif self.enabled:
            now = time.monotonic()
            step = max(1, self.total // 10)
            if self.done == self.total or self.done % step == 0 or now - self._last > 30:
                self._last = now
                eta = self.eta_s()
                print(
                    f"sweep: {self.done}/{self.total} episodes, {self.failed} failed, "
                    f"elapsed {now - self.t0:.0f} s, ETA {'?' if eta is None else f'{eta:.0f} s'}",
                    file=sys.stderr,
                    flush=True,
                )

    def note(self, text: str) -> None:
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.console.print(text)
        else:
            print(text, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


# --- the sweep ---------------------------------------------------------------------------------------
@dataclass
class SweepResult:
    results_dir: Path
    total: int
    skipped: int = 0
    ran: int = 0
    ok: int = 0
    failed_attempts: int = 0
    failed_episodes: int = 0
    warmups: dict[int, dict] = field(default_factory=dict)
    warmup_wall_s: float = 0.0  # from the start until the warm-up memory was ready (worker start included)
    wall_s: float = 0.0
    code: str = ""

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["results_dir"] = str(self.results_dir)
        d["episodes_per_hour"] = 3600 * self.ran / self.wall_s if self.wall_s > 0 else None
        return d


def results_dir_for(exp: xp.Experiment, results: Path | None) -> Path:
    return Path(results) if results is not None else RESULTS_ROOT / exp.name


def repair_tail(results_dir: Path) -> bool:
    """Cut an unterminated last line of episodes.jsonl (a write that a kill cut short: never acknowledged),
    so that the next append starts on a line of its own. True if something was cut."""
    path = Path(results_dir) / EPISODES_FILE
    if not path.exists() or path.stat().st_size == 0:
        return False
    with open(path, "rb+") as fh:
        fh.seek(-1, os.SEEK_END)
        if fh.read(1) == b"\n":
            return False
        data = path.read_bytes()
        fh.truncate(data.rfind(b"\n") + 1)
        fh.flush()
        os.fsync(fh.fileno())
    return True


def _resume_state(
    results_dir: Path, current: str, allow_mixed: bool
) -> tuple[set[tuple], dict[tuple, int], list[EpisodeRecord]]:
    """(keys finished, next attempt of keys with a failed first try, the records)."""
    try:
        records = list(read_records(results_dir))
    except ValueError as exc:
        raise SweepError(str(exc)) from None
    others = sorted({r.key.code for r in records} - {current})
    if others and not allow_mixed:
        raise SweepError(
            f"{results_dir}/episodes.jsonl holds episodes of code {', '.join(others)}; this code is {current}. "
            "Resume with --allow-mixed-versions (the report shows the versions it mixes) or use another --results."
        )
    done: set[tuple] = set()
    tries: dict[tuple, int] = {}
    for r in records:
        k = cell_key(r.key.method, r.key.n_uavs, r.key.seed, r.key.scenario_hash)
        if r.status == "ok" or r.attempt >= 2:
            done.add(k)
        else:
            tries[k] = max(tries.get(k, 0), r.attempt)
    return done, {k: a + 1 for k, a in tries.items() if k not in done}, records


def _warm_up(
    exp: xp.Experiment, results_dir: Path, tasks: list[EpisodeTask], ex: Executor, prog: Progress
) -> dict[int, dict]:
    """Build (or check) the warm-up snapshot of every density the tasks need; set each task's memory_sha."""
    need = sorted({t.n_uavs for t in tasks if t.memory is not None})
    specs = {t.n_uavs: t for t in warmup_tasks(exp, results_dir, need)}
    out: dict[int, dict] = {}
    build = []
    for n, wt in specs.items():
        path = Path(wt.memory or "")
        if path.exists():
            snap = load_snapshot(path)
            if {k: snap.meta.get(k) for k in wt.meta} != wt.meta:
                raise SweepError(
                    f"{path} was built for another warm-up ({snap.meta.get('seeds')} of {snap.meta.get('method')}); "
                    "delete it to rebuild it, or use another --results"
                )
            out[n] = {"sha": snap.sha, "records": sum(len(v) for v in snap.pools.values()), "reused": True}
        else:
            wt.meta["code"] = code_version().label
            build.append(wt)
    if build:
        prog.note(
            f"warm-up memory: {len(build)} densities × {exp.warmup.episodes} episodes (seeds ≥ {xp.WARMUP_SEED_BASE})"
        )
        handles = {ex.submit(wt.model_dump_json()): wt for wt in build}
        while handles:
            for h, res in ex.wait(list(handles)):
                wt = handles.pop(h)
                if isinstance(res, BaseException):
                    first = str(res).strip().splitlines()[-1] if str(res).strip() else ""
                    if wt.attempt < 2:  # retried once, as an episode is
                        prog.note(f"warm-up memory for M = {wt.n_uavs} failed ({type(res).__name__}); retrying once")
                        wt = wt.model_copy(update={"attempt": 2})
                        handles[ex.submit(wt.model_dump_json())] = wt
                        continue
                    raise SweepError(f"warm-up memory for M = {wt.n_uavs} failed twice: {type(res).__name__}: {first}")
                out[wt.n_uavs] = {**json.loads(res), "reused": False}
    for t in tasks:
        if t.memory is not None:
            t.memory_sha = out[t.n_uavs]["sha"]
    return out


def run_sweep(
    exp: xp.Experiment,
    *,
    results: Path | None = None,
    workers: int = 2,
    ray: bool = False,
    ray_address: str | None = None,
    allow_mixed_versions: bool = False,
    order: Callable[[list[EpisodeTask]], list[EpisodeTask]] | None = None,
    progress: bool = True,
    executor: Executor | None = None,
) -> SweepResult:
    """Run every episode of ``exp`` not yet in ``results`` (default results/<name>/). ``order`` may permute
    the task list (tests: the results do not depend on it)."""
    t0 = time.monotonic()
    results_dir = results_dir_for(exp, results)
    results_dir.mkdir(parents=True, exist_ok=True)
    current = code_version().label
    try:
        tasks = plan(exp, results_dir)
    except xp.ExperimentError as exc:
        raise SweepError(str(exc)) from None
    repair_tail(results_dir)
    done, retry, _ = _resume_state(results_dir, current, allow_mixed_versions)
    keys = {id(t): task_keys(t, current) for t in tasks}
    todo = [t for t in tasks if any(k not in done for k in keys[id(t)])]
    for t in todo:
        t.attempt = max(retry.get(k, 1) for k in keys[id(t)] if k not in done)
    if order is not None:
        todo = order(todo)
    total = sum(len(k) for k in keys.values())
    left = sum(sum(k not in done for k in keys[id(t)]) for t in todo)
    res = SweepResult(results_dir=results_dir, total=total, skipped=total - left, code=current)
    (results_dir / "experiment.json").write_text(exp.model_dump_json(indent=2) + "\n")
    prog = Progress(exp.name, total, res.skipped, enabled=progress)
    own = executor is None and bool(todo)  # nothing to run: no workers to start
    ex = executor
    if own:
        ex = RayExecutor(workers, ray_address) if ray else PoolExecutor(workers)
    try:
        if todo:
            assert ex is not None
            res.warmups = _warm_up(exp, results_dir, todo, ex, prog)
        res.warmup_wall_s = time.monotonic() - t0
        queue = list(reversed(todo))  # pop() from the end: the planned order
        inflight: dict[object, EpisodeTask] = {}
        window = 2 * ex.slots if ex is not None else 0
        while queue or inflight:
            while queue and len(inflight) < window:
                t = queue.pop()
                inflight[ex.submit(t.model_dump_json())] = t
            for h, out in ex.wait(list(inflight)):
                t = inflight.pop(h)
                if t.kind == "chain":
                    _chain_records(t, out, current, allow_mixed_versions, results_dir, done, res, prog, queue)
                    continue
                rec = _record(t, out, current, allow_mixed_versions)
                append_record(results_dir, rec)
                res.ran += 1
                if rec.status == "ok":
                    res.ok += 1
                    prog.advance(failed=False)
                else:
                    res.failed_attempts += 1
                    if t.attempt < 2:
                        what = f"{t.method} M={t.n_uavs} seed={t.scenarios[0].seed}"
                        prog.note(f"episode {what} failed ({rec.error}); retrying once")
                        queue.append(t.model_copy(update={"attempt": t.attempt + 1}))
                    else:
                        res.failed_episodes += 1
                        prog.advance(failed=True)
    finally:
        prog.close()
        if own and ex is not None:
            ex.close()
    res.wall_s = time.monotonic() - t0
    return res


def _chain_records(
    t: EpisodeTask,
    out: str | BaseException,
    current: str,
    allow_mixed: bool,
    results_dir: Path,
    done: set[tuple],
    res: SweepResult,
    prog: Progress,
    queue: list[EpisodeTask],
) -> None:
    """Append a finished chain's records that are not recorded yet (a rerun chain flies its recorded episodes
    again, identically); a chain with a failed episode is retried once from its start."""
    if isinstance(out, BaseException):
        recs = [_record(t.model_copy(update={"kind": "episode", "scenarios": [sc]}), out, current, allow_mixed)
                for sc in t.scenarios]  # fmt: skip
        for r, k in zip(recs, task_keys(t, current), strict=True):
            r.key = r.key.model_copy(update={"scenario_hash": k[3]})
    else:
        recs = [_record(t, json.dumps(r), current, allow_mixed) for r in json.loads(out)]
    failed = False
    for rec in recs:
        k = cell_key(rec.key.method, rec.key.n_uavs, rec.key.seed, rec.key.scenario_hash)
        if k in done:
            continue
        if rec.status == "ok":
            append_record(results_dir, rec)
            done.add(k)
            res.ran += 1
            res.ok += 1
            prog.advance(failed=False)
            continue
        failed = True
        res.failed_attempts += 1
        if t.attempt >= 2:
            append_record(results_dir, rec)
            res.ran += 1
            res.failed_episodes += 1
            prog.advance(failed=True)
        elif rec.error and not rec.error.startswith("chain broken"):
            append_record(results_dir, rec)  # the first try's failure is on record, as for an episode
            res.ran += 1
    if failed and t.attempt < 2:
        prog.note(f"chain {t.method} M={t.n_uavs} broke; retrying it once from its first episode")
        queue.append(t.model_copy(update={"attempt": t.attempt + 1}))


def _record(t: EpisodeTask, out: str | BaseException, current: str, allow_mixed: bool) -> EpisodeRecord:
    if isinstance(out, BaseException):  # the worker died under the episode (or another episode in flight)
        from .records import EpisodeKey

        return EpisodeRecord(
            experiment=t.experiment,
            key=EpisodeKey(
                method=t.method, n_uavs=t.n_uavs, seed=t.scenarios[0].seed, scenario_hash=t.scenario_hash, code=current
            ),
            seed_index=t.seed_index,
            code_version=code_version(),
            status="failed",
            attempt=t.attempt,
            error=f"worker lost: {type(out).__name__}: {str(out).splitlines()[0] if str(out) else ''}"[:2000],
        )
    rec = EpisodeRecord.model_validate_json(out)
    if rec.key.code != current and not allow_mixed:
        raise SweepError(
            f"worker {rec.worker} runs code {rec.key.code}, this driver {current}: install the same Skylane on every "
            "node (docs/lab.md, 'Ray') or pass --allow-mixed-versions"
        )
    return rec


def default_workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))
