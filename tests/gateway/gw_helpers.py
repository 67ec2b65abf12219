"""Helpers shared by the gateway tests (a module with its own name: every tests/ folder has a conftest)."""

from __future__ import annotations

import socket

from skylane.schemas import ScenarioConfig


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def small_scenario(n_uavs: int = 4, duration_s: float = 3.0, seed: int = 3) -> ScenarioConfig:
    return ScenarioConfig(name="small", n_uavs=n_uavs, duration_s=duration_s, seed=seed)
