"""The local launcher: every service as its own OS process on loopback, around one router session.

It is the local twin of ``compose.yaml``: both start services the same way (``python -m
skylane.<service>``), so there is one way to start a service.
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
    env: dict[str, str] = field(default_factory=dict)
    replicas: dict[str, int] = field(default_factory=dict)
    children: list[Child] = field(default_factory=list)
    bus: Bus | None = None
    _live: LiveSet | None = None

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
        child = Child(service, instance, proc, log_path)
        self.children.append(child)
        return child

    def data_env(self) -> dict[str, str]:
        """The services' settings that put their state into ``data_dir``."""
        if self.data_dir is None:
            return {}
        return {"SKYLANE_MEMORY_STORE_DB_PATH": str(self.data_dir / "memory.sqlite3")}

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


def run_until_signal(launcher: Launcher, on_ready=None) -> int:
    """Start the stack, call ``on_ready``, wait for Ctrl-C / SIGTERM or a dying child, stop everything."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with launcher:
        if on_ready:
            on_ready(launcher)
        while not stop.wait(0.5):
            dead = [c for c in launcher.children if c.proc.poll() is not None]
            if dead:
                log.error("a service exited", extra={"instance": dead[0].instance, "code": dead[0].proc.returncode})
                return 1
    return 0
