"""Shared fixtures: free loopback endpoints and buses that are always closed."""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator

import pytest

from skylane.bus import Bus, BusMode, BusSettings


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
