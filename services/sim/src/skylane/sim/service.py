"""The sim service: the episode clock. Starts, runs, stops and reports episodes over the bus.

Control plane (see skylane.schemas.keys): ``skylane/ctl/episode/start`` (EpisodeStart → EpisodeAck),
``.../stop`` (EpisodeStop → EpisodeAck), ``.../status`` (EpisodeQuery → EpisodeStatus). Each episode
runs in its own thread; several can run at once, isolated by their key prefix.
"""

from __future__ import annotations

import ctypes
import logging
import queue
import threading
import time
from pathlib import Path

from pydantic import Field
from pydantic_settings import SettingsConfigDict

from skylane.bus import Bus
from skylane.runtime import Service, ServiceSettings, run_service
from skylane.schemas import (
    EpisodeAck,
    EpisodeQuery,
    EpisodeStart,
    EpisodeState,
    EpisodeStatus,
    EpisodeStop,
    PhysicsBackend,
    keys,
)

from .episode import EpisodeResult, EpisodeRunner
from .hosts import ASSIGN_TIMEOUT_S, Unanswering, host_live_set
from .world import warm_up

log = logging.getLogger("skylane.sim.service")

#: Finished episodes whose final status this sim still answers on ctl/status (the gateway's reconciler asks).
MAX_RESULTS = 1000


class _Workers:
    """``n`` daemon threads that run episodes (admission is bounded by max_concurrent_episodes, so one is always
    free). An episode goes to the idle worker that finished last (a stack), so episodes one after the other run
    on one thread and reuse its malloc arena. A thread per episode left each episode's allocations in a fresh
    arena (the sim grew 16–20 MB an episode); a shared queue handed consecutive episodes to the four workers in
    turn, filling four arenas over the first four episodes (+11 MB each, then falling back: 229 → 281 → 251 MB
    over 10 episodes; with the stack 229 → 248 MB after the second, then flat; issue 18, item 8)."""

    def __init__(self, n: int) -> None:
        self._idle_changed = threading.Condition()
        self._inboxes = [queue.SimpleQueue() for _ in range(n)]
        self._idle = list(reversed(self._inboxes))  # worker 0 on top
        self._threads = [
            threading.Thread(target=self._loop, args=(q,), name=f"episode-worker-{i}", daemon=True)
            for i, q in enumerate(self._inboxes)
        ]
        for t in self._threads:
            t.start()

    def submit(self, fn, *args) -> None:
        # A slot is freed (the runner dropped) just before its worker is idle again: wait for that moment.
        with self._idle_changed:
            self._idle_changed.wait_for(lambda: bool(self._idle))
            inbox = self._idle.pop()
        inbox.put((fn, args))

    def close(self, timeout_s: float = 2.0) -> None:
        """Let each thread finish its episode and exit (a service stops its runners first); a stopped sim
        leaves no thread behind in the process that hosted it (the in-process stack, the RL env)."""
        for inbox in self._inboxes:
            inbox.put(None)
        deadline = time.monotonic() + timeout_s
        for t in self._threads:
            t.join(max(0.0, deadline - time.monotonic()))

    def _loop(self, inbox: queue.SimpleQueue) -> None:
        while True:
            item = inbox.get()
            if item is None:
                return
            fn, args = item
            try:
                fn(*args)
            except Exception:  # _run reports its own failures; the worker must survive anything
                log.exception("episode worker")
            finally:
                with self._idle_changed:
                    self._idle.append(inbox)
                    self._idle_changed.notify()


def _release_freed_memory() -> None:
    """Give the memory an episode freed back to the system (glibc keeps it in its arenas otherwise)."""
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc: nothing to do
        pass


class SimSettings(ServiceSettings):
    model_config = SettingsConfigDict(env_prefix="SKYLANE_SIM_", extra="forbid", env_nested_delimiter="__")

    max_concurrent_episodes: int = Field(default=4, ge=1, description="Episodes this process runs at once.")
    runs_dir: Path = Field(
        default=Path("runs"),
        description="Where episodes write: <runs_dir>/<episode_id>/ (a container's mounted volume). The start "
        "request names only the episode: no file-system path comes from the bus.",
    )
    runs_dir_from_request: bool = Field(
        default=False,
        description="Honour EpisodeStart.runs_dir instead: only where every client of the bus is trusted (the "
        "in-process stack, one process, sets it).",
    )
    publish_world: bool = Field(default=True, description="Publish WorldState/NetworkState every tick.")
    assign_timeout_s: float = Field(
        default=ASSIGN_TIMEOUT_S,
        gt=0,
        description="Seconds an agent host has to accept its UAVs at an episode's start; one that does not answer "
        "is dropped and its UAVs go to the others (skipped at later starts while its token stays).",
    )


class SimService(Service):
    name = "sim"

    def __init__(self, bus: Bus, settings: SimSettings) -> None:
        super().__init__(bus, settings)
        self.settings: SimSettings = settings
        self.runners: dict[str, EpisodeRunner] = {}
        self.results: dict[str, EpisodeResult] = {}
        self._workers = _Workers(settings.max_concurrent_episodes)
        self._lock = threading.Lock()

    def on_start(self) -> None:
        # The kernels compile (empty numba cache, as on a fresh clone) or load now, before the service
        # announces itself, rather than in the first episode's set-up. Both backends: which one an episode
        # uses arrives with its start request.
        for backend in PhysicsBackend:
            warm_up(backend, "default")
        self.hosts_live = host_live_set(self.bus)
        self.unanswering = Unanswering().watch(self.hosts_live)  # shared by this sim's episodes
        self.bus.queryable(keys.ctl("start"), EpisodeStart, self._start)
        self.bus.queryable(keys.ctl("stop"), EpisodeStop, self._stop)
        self.bus.queryable(keys.ctl("status"), EpisodeQuery, self._status)

    def on_stop(self) -> None:
        for r in list(self.runners.values()):
            r.stop("sim service stopping")
        deadline = time.monotonic() + 1.0
        while self.runners and time.monotonic() < deadline:
            time.sleep(0.02)
        self._workers.close()

    def health_detail(self) -> dict:
        with self._lock:
            return {
                "running": sorted(self.runners),
                "finished": len(self.results),
                "ignored_liveliness_keys": getattr(getattr(self, "hosts_live", None), "ignored", 0),
            }

    # ------------------------------------------------------------------------------------------
    def _start(self, req: EpisodeStart, _key: str) -> EpisodeAck:
        with self._lock:
            if req.episode_id in self.runners or req.episode_id in self.results:
                return EpisodeAck(episode_id=req.episode_id, accepted=False, detail="episode id already used")
            if len(self.runners) >= self.settings.max_concurrent_episodes:
                return EpisodeAck(
                    episode_id=req.episode_id,
                    accepted=False,
                    detail=f"max_concurrent_episodes={self.settings.max_concurrent_episodes} reached",
                )
            if not self.settings.runs_dir_from_request:
                req = req.model_copy(update={"runs_dir": str(self.settings.runs_dir)})
            runner = EpisodeRunner(
                self.bus,
                req,
                publish_world=self.settings.publish_world,
                live=self.hosts_live,
                unanswering=self.unanswering,
                assign_timeout_s=self.settings.assign_timeout_s,
            )
            self.runners[req.episode_id] = runner
        self._workers.submit(self._run, runner)
        return EpisodeAck(episode_id=req.episode_id, accepted=True, detail=f"{req.scenario.n_ticks} ticks")

    def _run(self, runner: EpisodeRunner) -> None:
        result = EpisodeResult(runner.ep, EpisodeState.failed, "the episode's thread ended without a result", {}, None)
        try:
            result = runner.run()
        finally:  # whatever happened, the slot is freed and the outcome can be asked for
            with self._lock:
                self.results[runner.ep] = result
                while len(self.results) > MAX_RESULTS:  # oldest first: a sim that runs for months stays bounded
                    self.results.pop(next(iter(self.results)))
                self.runners.pop(runner.ep, None)
            _release_freed_memory()

    def _stop(self, req: EpisodeStop, _key: str) -> EpisodeAck:
        with self._lock:
            runner = self.runners.get(req.episode_id)
            done = req.episode_id in self.results
        if runner is None:
            detail = "episode already finished" if done else "unknown episode"
            return EpisodeAck(episode_id=req.episode_id, accepted=False, detail=detail)
        runner.stop(req.reason)
        return EpisodeAck(episode_id=req.episode_id, accepted=True, detail="stopping")

    def _status(self, req: EpisodeQuery, _key: str) -> EpisodeStatus:
        with self._lock:
            runner = self.runners.get(req.episode_id)
            result = self.results.get(req.episode_id)
        if runner is not None:
            return runner.status()
        if result is not None:
            return EpisodeStatus(
                episode_id=result.episode_id,
                state=result.state,
                tick=result.metrics.get("ticks", 0),
                total_ticks=result.metrics.get("ticks", 0),
                reason=result.reason,
                metrics=result.metrics,
            )
        raise ValueError(f"unknown episode {req.episode_id!r}")


def main(argv: list[str] | None = None) -> int:
    return run_service(SimService, SimSettings, argv)


__all__ = ["EpisodeState", "SimService", "SimSettings", "main"]
