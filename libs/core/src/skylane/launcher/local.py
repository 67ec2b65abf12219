"""The local launcher: every service as its own OS process on loopback, around one router session.

It is the local twin of ``compose.yaml``: both start services the same way (``python -m
skylane.<service>``), so there is one way to start a service.

Under ``skylane up`` the launcher supervises (:meth:`Launcher.supervise`, as compose's restart policies do):
a service that exits is logged with its exit code and the last line of its log, and started again after a
backoff (:class:`RestartPolicy`: 1 s, doubling to 30 s, back to 1 s once it has stayed up 60 s); the others
keep running. What a running episode does meanwhile is each service's own fault handling
(docs/reliability.md): it carries on degraded, or ends with a reason naming the service.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from skylane.bus import Bus, BusMode, BusSettings, LiveSet
from skylane.schemas import HealthQuery, HealthReport, keys

log = logging.getLogger("skylane.launcher")

#: Start order: what others call first. The sim (the episode clock) and the gateway come last.
SERVICES: tuple[str, ...] = ("memory-store", "channel", "haps-meta", "uav-agent", "sim", "gateway")
#: What an episode needs, in start order; the gateway is the human-facing front and is left out.
EPISODE_SERVICES: tuple[str, ...] = SERVICES[:-1]


def module_of(service: str) -> str:
    return f"skylane.{service.replace('-', '_')}"


def stop_process(proc: subprocess.Popen, grace_s: float = 10.0) -> None:
    """SIGTERM, wait up to ``grace_s``, then SIGKILL: a child that ignores the polite request still ends."""
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(grace_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


@dataclass
class Child:
    service: str
    instance: str
    proc: subprocess.Popen
    log_path: Path
    started_at: float = field(default_factory=time.monotonic)
    restarts: int = 0  # how often this instance was started again after exiting
    restart_at: float | None = None  # when a supervised restart is due (None: running, or not yet noticed)
    extra_env: dict[str, str] | None = None


@dataclass(frozen=True)
class RestartPolicy:
    """Backoff of supervised restarts, seconds: ``initial_s`` doubling per restart up to ``max_s``; a child that
    stayed up ``reset_after_s`` starts from ``initial_s`` again."""

    initial_s: float = 1.0
    max_s: float = 30.0
    reset_after_s: float = 60.0

    def delay_s(self, restarts: int) -> float:
        return min(self.max_s, self.initial_s * 2.0**restarts)


class ServiceStartError(RuntimeError):
    """A child exited while the stack was starting. ``str()`` is two lines: the instance, its exit code and the
    last line of its log (a service that refuses its settings says why there), then the log's path; ``tail``
    holds the log's last 2000 characters."""

    def __init__(self, child: Child) -> None:
        self.child = child
        self.tail = child.log_path.read_text(errors="replace")[-2000:]
        lines = [ln for ln in self.tail.splitlines() if ln.strip()]
        last = lines[-1].strip() if lines else "(empty log)"
        super().__init__(
            f"{child.instance} exited with code {child.proc.returncode} at start: {last}\n  log: {child.log_path}"
        )


@dataclass
class Launcher:
    """Start, watch and stop a local stack. Use as a context manager.

    ``data_dir``: the stack's own state (the memory database, ``DATA_DIR/memory.sqlite3``); None leaves it to
    the services' settings (``SKYLANE_MEMORY_STORE_DB_PATH``, default ``runs/memory/memory.sqlite3``). ``env``
    wins over both. One memory-store per database: a stack started on a data directory that another stack
    holds stops at start, naming it."""

    services: tuple[str, ...] = SERVICES
    router_endpoint: str = "tcp/127.0.0.1:7447"
    log_dir: Path = Path("runs/logs")
    data_dir: Path | None = None
    runs_dir: Path | None = None
    env: dict[str, str] = field(default_factory=dict)
    replicas: dict[str, int] = field(default_factory=dict)
    children: list[Child] = field(default_factory=list)
    bus: Bus | None = None
    restart: RestartPolicy = field(default_factory=RestartPolicy)
    _live: LiveSet | None = None
    _supervisor: threading.Thread | None = None
    _stopping: threading.Event = field(default_factory=threading.Event)

    def __enter__(self) -> Launcher:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------------------------------
    def start(self, ready_timeout_s: float = 60.0) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.bus = Bus(BusSettings(mode=BusMode.router, listen=[self.router_endpoint], connect=[]), name="launcher")
        try:
            for svc in self.services:
                for i in range(self.replicas.get(svc, 1)):
                    self.spawn(svc, f"{svc}-{i}")
            self.wait_ready(ready_timeout_s)
        except BaseException:
            self.stop()
            raise

    def spawn(self, service: str, instance: str, extra_env: dict[str, str] | None = None) -> Child:
        env = {
            **os.environ,
            **self.data_env(),
            **self.env,
            **(extra_env or {}),
            "SKYLANE_INSTANCE": instance,
            "SKYLANE_BUS_MODE": "peer",
            "SKYLANE_BUS_CONNECT": json.dumps([self.router_endpoint]),
            "SKYLANE_PARENT_PID": str(os.getpid()),
            "SKYLANE_LOG_FORMAT": "json",  # log files are for tools (SKYLANE_LOG_FORMAT=text: a service by hand)
            "PYTHONUNBUFFERED": "1",
        }
        log_path = self.log_dir / f"{instance}.log"
        fh = open(log_path, "ab")  # noqa: SIM115 - the child owns it for its whole life
        proc = subprocess.Popen(
            [sys.executable, "-m", module_of(service)],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=fh,
            stderr=subprocess.STDOUT,
        )
        fh.close()
        child = Child(service, instance, proc, log_path, extra_env=extra_env)
        self.children.append(child)
        return child

    # --- supervision ---------------------------------------------------------------------------
    def supervise(self, now: float | None = None) -> list[Child]:
        """One supervision pass: note children that exited, restart those whose backoff has passed; the
        children started again. Call it periodically (``run_until_signal`` does, every 0.5 s), or let
        :meth:`start_supervisor` do it on a thread."""
        now = time.monotonic() if now is None else now
        restarted = []
        for i, c in enumerate(list(self.children)):
            if self._stopping.is_set() or c.proc.poll() is None:
                continue
            if c.restart_at is None:
                n = 0 if now - c.started_at >= self.restart.reset_after_s else c.restarts
                delay = self.restart.delay_s(n)
                c.restarts, c.restart_at = n, now + delay
                log.error(
                    "service exited; restarting it",
                    extra={
                        "instance": c.instance,
                        "code": c.proc.returncode,
                        "restart_in_s": delay,
                        "restarts": n,
                        "last_log_line": _last_line(c.log_path),
                    },
                )
                continue
            if now < c.restart_at:
                continue
            new = self.spawn(c.service, c.instance, c.extra_env)
            self.children.remove(new)
            new.restarts = c.restarts + 1
            self.children[i] = new
            restarted.append(new)
            log.warning(
                "service restarted", extra={"instance": c.instance, "pid": new.proc.pid, "restarts": new.restarts}
            )
        return restarted

    def start_supervisor(self, period_s: float = 0.5) -> None:
        """Supervise on a daemon thread until :meth:`stop`."""

        def loop() -> None:
            while not self._stopping.wait(period_s):
                try:
                    self.supervise()
                except Exception:  # keep supervising whatever one pass ran into
                    log.exception("supervision pass failed")

        self._supervisor = threading.Thread(target=loop, name="launcher-supervisor", daemon=True)
        self._supervisor.start()

    def data_env(self) -> dict[str, str]:
        """The services' settings that put their state into ``data_dir`` and the episodes into ``runs_dir``
        (the sim writes there, the gateway reads there; the start request names only the episode)."""
        env = {}
        if self.data_dir is not None:
            env["SKYLANE_MEMORY_STORE_DB_PATH"] = str(self.data_dir / "memory.sqlite3")
        if self.runs_dir is not None:
            env["SKYLANE_SIM_RUNS_DIR"] = env["SKYLANE_GATEWAY_RUNS_DIR"] = str(self.runs_dir)
        return env

    def expected_tokens(self) -> set[str]:
        return {keys.alive(c.service, c.instance) for c in self.children if c.proc.poll() is None}

    def wait_ready(self, timeout_s: float) -> None:
        """Block until every child's liveliness token is visible; fail fast if a child exits."""
        assert self.bus is not None
        if self._live is None:
            self._live = LiveSet(self.bus).start()
        deadline = time.monotonic() + timeout_s
        while True:
            for c in self.children:
                if c.proc.poll() is not None:
                    raise ServiceStartError(c)
            missing = self.expected_tokens() - set(self._live.snapshot())
            if not missing:
                return
            if time.monotonic() > deadline:
                raise TimeoutError(f"services not live after {timeout_s} s: {sorted(missing)}")
            self._live.wait_for(lambda ks: not (self.expected_tokens() - ks), 0.2)

    def health(self, timeout_s: float = 2.0) -> list[HealthReport]:
        assert self.bus is not None
        out = []
        for _key, rep in self.bus.request_all(keys.health_all(), HealthQuery(), HealthReport, timeout_s):
            if isinstance(rep, HealthReport):
                out.append(rep)
        return sorted(out, key=lambda r: (r.service, r.instance))

    def stop(self, grace_s: float = 5.0) -> None:
        self._stopping.set()
        if self._supervisor is not None:
            self._supervisor.join(2.0)
            self._supervisor = None
        for c in self.children:
            if c.proc.poll() is None:
                c.proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for c in self.children:
            try:
                c.proc.wait(timeout=max(0.05, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("child did not stop in time; killing", extra={"instance": c.instance})
                c.proc.kill()
                c.proc.wait()
        self.children.clear()
        if self.bus is not None:
            self.bus.close()
            self.bus = None
            self._live = None
        self._stopping.clear()


def _last_line(path: Path) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace")[-2000:].splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1].strip()[:500] if lines else ""


def run_until_signal(launcher: Launcher, on_ready=None) -> int:
    """Start the stack, call ``on_ready``, supervise it (a service that exits is restarted with backoff, the
    others keep running) until Ctrl-C / SIGTERM, then stop everything."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with launcher:
        if on_ready:
            on_ready(launcher)
        while not stop.wait(0.5):
            launcher.supervise()
    return 0
