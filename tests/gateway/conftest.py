"""Fixtures: real Zenoh sessions on free loopback ports, the sim double, scenarios small enough for seconds."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from skylane.bus import Bus, BusMode, BusSettings

sys.path.insert(0, str(Path(__file__).parent))

from gw_helpers import free_port
from sim_double import SimDouble


@pytest.fixture
def router_endpoint() -> Iterator[str]:
    """A router session on a free port; everything else in the test connects to it."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    with Bus(BusSettings(mode=BusMode.router, listen=[ep], connect=[]), name="test-router"):
        yield ep


@pytest.fixture
def peer_settings(router_endpoint: str) -> BusSettings:
    return BusSettings(mode=BusMode.peer, connect=[router_endpoint])


@pytest.fixture
def sim_bus(peer_settings: BusSettings) -> Iterator[Bus]:
    with Bus(peer_settings, name="sim-double") as bus:
        yield bus


@pytest.fixture
def sim(sim_bus: Bus) -> Iterator[SimDouble]:
    s = SimDouble(sim_bus).start()
    yield s
    s.close()


@pytest.fixture
def client_bus(peer_settings: BusSettings) -> Iterator[Bus]:
    with Bus(peer_settings, name="test-client") as bus:
        yield bus
