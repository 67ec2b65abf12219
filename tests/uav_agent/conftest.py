"""Fixtures of the agent-host tests."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from skylane.cognition.memory import Memory
from skylane.schemas import AgentAssignment, ScenarioConfig
from skylane.sim.drone import load_drone_model
from skylane.uav_agent.host import AgentHost

AssignTwo = Callable[[Memory, ScenarioConfig, str], tuple[AgentHost, AgentAssignment]]


@pytest.fixture
def assign_two() -> AssignTwo:
    """``assign_two(memory, scenario, episode_id)``: an :class:`AgentHost` ``h1`` on ``memory`` that has accepted
    UAVs 0 and 1 of the episode at tick 0 (targets 900 m east, 50 m apart; 4 nodes), and that assignment."""
    drone = load_drone_model()

    def assign(memory: Memory, sc: ScenarioConfig, episode_id: str) -> tuple[AgentHost, AgentAssignment]:
        host = AgentHost("h1", memory)
        a = AgentAssignment(
            episode_id=episode_id,
            tick=0,
            host_id="h1",
            uav_ids=[0, 1],
            drone=drone,
            targets_m=[(900.0, 100.0, 150.0), (900.0, 150.0, 150.0)],
            n_bs=4,
            scenario=sc,
        )
        assert host.assign(a).accepted
        return host, a

    return assign
