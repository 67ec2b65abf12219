"""The lifecycle every Skylane service shares.

``run_service`` is what each ``python -m skylane.<service>`` calls: load settings (file + environment),
configure JSON logs, open the bus, start the service (which declares its liveliness token
``skylane/alive/<service>/<instance>`` and answers ``skylane/health/<service>/<instance>``), wait for
SIGTERM/SIGINT (or for the parent launcher to die), and stop within ``stop_timeout_s``.

A :class:`Service` never opens its own Zenoh session: it is handed a :class:`~skylane.bus.Bus`, so the
same class runs as its own process, or beside other services on one shared session (the in-process
deployment used for fast sweeps and benchmarks).
"""

from __future__ import annotations

import argparse
import gc
import logging
import os
import re
import signal
import socket
import threading
import time
from collections.abc import Callable
from typing import ClassVar, TypeVar

from pydantic import AliasChoices, Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from skylane.bus import Bus, BusSettings
from skylane.schemas import HealthQuery, HealthReport, HealthStatus, keys

from .config import load_settings
from .logs import configure_logging
from .threads import limit_blas_threads
from .version import code_version

log = logging.getLogger("skylane.runtime")

VERSION = "0.1.0"


def default_instance() -> str:
    host = re.sub(r"[^A-Za-z0-9_-]", "-", socket.gethostname())[:40] or "host"
    return f"{host}-{os.getpid()}"


class ServiceSettings(BaseSettings):
    """Settings every service has. Subclass per service with its own ``env_prefix``."""

    model_config = SettingsConfigDict(env_prefix="SKYLANE_", extra="forbid", env_nested_delimiter="__")

    # Common knobs keep one environment name across services (SKYLANE_INSTANCE, ...), whatever
    # env_prefix a service's own settings use.
    instance: str = Field(
        default_factory=default_instance,
        pattern=r"^[A-Za-z0-9_-]{1,64}$",
        validation_alias=AliasChoices("instance", "SKYLANE_INSTANCE"),
        description="Instance id in liveliness and health keys; default <hostname>-<pid>.",
    )
    log_level: str = Field(
        default="INFO",
        pattern=r"^(DEBUG|INFO|WARNING|ERROR|debug|info|warning|error)$",
        validation_alias=AliasChoices("log_level", "SKYLANE_LOG_LEVEL"),
    )
    stop_timeout_s: float = Field(
        default=2.0,
        gt=0,
        validation_alias=AliasChoices("stop_timeout_s", "SKYLANE_STOP_TIMEOUT_S"),
        description="Hard limit for a clean stop, seconds.",
    )
    blas_threads: int = Field(
        default=1,
        ge=0,
        validation_alias=AliasChoices("blas_threads", "SKYLANE_BLAS_THREADS"),
        description="Threads of numpy's BLAS in this process, set when the service starts (0: the library's "
        "default, one per core). One: the products here are small (skylane.runtime.threads).",
    )
    bus: BusSettings = Field(default_factory=BusSettings)


class Service:
    """Base class: liveliness token, health queryable, counters. Subclasses override the hooks."""

    name: ClassVar[str] = "service"

    def __init__(self, bus: Bus, settings: ServiceSettings) -> None:
        self.bus = bus
        self.settings = settings
        self.instance = settings.instance
        self.started_at = time.monotonic()
        self.status = HealthStatus.ok
        self.version = code_version().label  # once a process (git is asked at the first call)
        self._stopping = threading.Event()
        self._janitor = None

    # hooks ---------------------------------------------------------------------------------------
    def on_start(self) -> None:
        """Declare subscribers/queryables. Called once the bus is open."""

    def on_stop(self) -> None:
        """Release resources. Must return quickly (the whole stop has ``stop_timeout_s``)."""

    def health_detail(self) -> dict:
        """Service-specific counters for the health report."""
        return {}

    # lifecycle -----------------------------------------------------------------------------------
    def start(self) -> None:
        limit_blas_threads(self.settings.blas_threads)
        self.bus.queryable(keys.health(self.name, self.instance), HealthQuery, lambda _q, _k: self.health())
        self.on_start()
        # The token goes last: whoever sees it can rely on the service answering.
        self.bus.declare_token(keys.alive(self.name, self.instance))
        log.info("service started", extra={"instance": self.instance, "pid": os.getpid()})

    def stop(self) -> None:
        if self._stopping.is_set():
            return
        self._stopping.set()
        self.status = HealthStatus.stopping
        if self._janitor is not None:
            self._janitor.close()
        try:
            self.on_stop()
        except Exception:
            log.exception("on_stop failed")

    def drop_orphaned_episodes(self, episodes: Callable[[], list[str]], end: Callable[[str, str], None]) -> None:
        """Drop the state of held episodes whose sim is gone (:class:`~skylane.runtime.janitor.EpisodeJanitor`):
        ``episodes()`` lists them, ``end(episode_id, reason)`` drops one. Call from ``on_start``."""
        from .janitor import EpisodeJanitor

        self._janitor = EpisodeJanitor(self.bus, episodes, end).start()

    @property
    def stopping(self) -> bool:
        return self._stopping.is_set()

    def health(self) -> HealthReport:
        s = self.bus.stats.snapshot()
        try:
            detail = self.health_detail()
        except Exception as exc:  # health must answer even when the service is in trouble
            detail = {"health_detail_error": repr(exc)}
        return HealthReport(
            service=self.name,
            instance=self.instance,
            status=self.status,
            version=self.version,
            uptime_s=time.monotonic() - self.started_at,
            pid=os.getpid(),
            messages_in=s["messages_in"],
            messages_out=s["messages_out"],
            rejected=s["rejected"],
            errors=s["errors"],
            last_error=s["last_error"],
            detail={**detail, "rejected_by_key": s["rejected_by_key"]},
        )


S = TypeVar("S", bound=ServiceSettings)


def episode_scoped(fn: Callable):
    """Wrap ``fn(msg)`` as a queryable handler that refuses a message whose ``episode_id`` is not the
    episode named in the key it arrived on (a misrouted or forged request)."""

    def handler(msg, key: str):
        ep = keys.episode_of(key)
        if ep != msg.episode_id:
            raise ValueError(f"message for episode {msg.episode_id!r} sent on the key of episode {ep!r}")
        return fn(msg)

    return handler


def _watch_parent(stop: threading.Event) -> None:
    """Stop when the launcher that started us dies (no orphans, even after its kill -9)."""
    want = os.environ.get("SKYLANE_PARENT_PID")
    if not want:
        return

    def loop() -> None:
        while not stop.wait(0.25):
            if os.getppid() != int(want):
                log.warning("parent launcher is gone; stopping")
                stop.set()

    threading.Thread(target=loop, name="parent-watch", daemon=True).start()


def run_service(
    service_cls: type[Service],
    settings_cls: type[S],
    argv: list[str] | None = None,
    *,
    build: Callable[[Bus, S], Service] | None = None,
) -> int:
    """The whole life of one service process. Returns the exit code."""
    ap = argparse.ArgumentParser(prog=f"python -m skylane.{service_cls.name.replace('-', '_')}")
    ap.add_argument("--config", help="YAML settings file (environment variables win over it)")
    args = ap.parse_args(argv)
    settings = load_settings(settings_cls, args.config)
    configure_logging(service_cls.name, settings.instance, settings.log_level)

    stop = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        log.info("signal received", extra={"signal": signal.Signals(signum).name})
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    _watch_parent(stop)

    bus = Bus(settings.bus, name=service_cls.name)
    svc: Service | None = None
    try:
        svc = build(bus, settings) if build else service_cls(bus, settings)
        svc.start()
        # What exists now (the libraries' objects above all) lives as long as the process: keep it out of
        # the collector's full passes, each of which would otherwise stall whatever tick it lands in.
        gc.freeze()
        while not stop.wait(0.5):
            pass
    finally:
        # A hard deadline on the whole stop: a wedged handler must not keep the process alive.
        deadline = threading.Timer(settings.stop_timeout_s, lambda: os._exit(3))
        deadline.daemon = True
        deadline.start()
        if svc is not None:
            svc.stop()
        bus.close()
        log.info("service stopped")
        deadline.cancel()
    return 0
