"""Shared fixtures: free loopback endpoints and buses that are always closed."""

from __future__ import annotations

import json
import os
import socket
import subprocess
from collections.abc import Iterator

import pytest

from skylane.bus import Bus, BusMode, BusSettings, LiveSet
from skylane.launcher import stop_process
from skylane.schemas import keys


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def router_endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def router(router_endpoint: str) -> Iterator[Bus]:
    """A router session on a free loopback port (what the launcher runs)."""
    bus = Bus(BusSettings(mode=BusMode.router, listen=[router_endpoint], connect=[]), name="test-router")
    try:
        yield bus
    finally:
        bus.close()


@pytest.fixture
def peer(router: Bus, router_endpoint: str) -> Iterator[Bus]:
    bus = Bus(BusSettings(mode=BusMode.peer, connect=[router_endpoint]), name="test-peer")
    try:
        yield bus
    finally:
        bus.close()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Under ``make test`` (SKYLANE_REQUIRE_LLM=1) a real-model test may not skip itself quietly."""
    outcome = yield
    rep = outcome.get_result()
    if rep.skipped and item.get_closest_marker("llm") and os.environ.get("SKYLANE_REQUIRE_LLM"):
        rep.outcome = "failed"
        rep.longrepr = (
            f"an `llm` test skipped although SKYLANE_REQUIRE_LLM is set (run `make install-llm`): {rep.longrepr}"
        )


@pytest.fixture
def spawn_service(router: Bus, router_endpoint: str):
    """Start a real service process on the test router and wait until its liveliness token is seen:
    ``spawn_service([sys.executable, "-m", "skylane.haps_meta"], "haps-meta", "meta-a", env={...})``.
    Every process it started is stopped (SIGTERM, then SIGKILL) at teardown."""
    procs: list[subprocess.Popen] = []

    def start(cmd: list[str], service: str, instance: str, env: dict[str, str] | None = None) -> subprocess.Popen:
        full_env = {
            **os.environ,
            "SKYLANE_BUS_CONNECT": json.dumps([router_endpoint]),
            "SKYLANE_INSTANCE": instance,
            "SKYLANE_LOG_LEVEL": "WARNING",
            **(env or {}),
        }
        proc = subprocess.Popen(cmd, env=full_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        procs.append(proc)
        live = LiveSet(router, keys.alive(service, instance)).start()
        if not live.wait_for(bool, 30.0):
            raise TimeoutError(f"{service}/{instance} never became live (exit code {proc.poll()})")
        return proc

    try:
        yield start
    finally:
        for p in procs:
            stop_process(p)


@pytest.fixture(autouse=True)
def _own_memory_database(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every test's stacks get their own memory database unless the test names one: one memory-store per
    database file (a second one refuses to start), so a test must not share the checkout's runs/memory with
    a `skylane up` left running, or with another test run in the same checkout."""
    if "SKYLANE_MEMORY_STORE_DB_PATH" not in os.environ:
        db = tmp_path_factory.mktemp("memory") / "memory.sqlite3"
        monkeypatch.setenv("SKYLANE_MEMORY_STORE_DB_PATH", str(db))
