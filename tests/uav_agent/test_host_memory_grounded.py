"""The memory ablation under the rule reasoner, through the agent host: the host writes the case (its own
reflection record of a crash), retrieves it on the next LLM tick, and the memory-grounded rule reasoner
avoids the directive that crashed — under ``proposed``; under ``no-memory`` (agents.memory false) it
retrieves nothing and flies the table's directive again. Real host, real rule policy (the host's default
factory), real motion decoder, real memory."""

from __future__ import annotations

from skylane.cognition.memory import InProcessMemory
from skylane.lab.methods import CATALOGUE
from skylane.schemas import AgentAssignment, Maneuver, ObservationBatch, ScenarioConfig, TeleSelector, UavObservation
from skylane.schemas.agent import Neighbour
from skylane.sim.drone import load_drone_model
from skylane.uav_agent.host import AgentHost

DRONE = load_drone_model()
CRASH = [0.1, 5.0, -100.0, 0.0]


def base() -> ScenarioConfig:
    return ScenarioConfig.model_validate(
        {"n_uavs": 2, "seed": 3, "agents": {"tele_selector": TeleSelector.stay.value, "ddqn_checkpoint": None}}
    )


def observation(tick: int, reward=None, llm: bool = False) -> UavObservation:
    """UAV 0 mid-corridor with a neighbour 12 m dead ahead: risk high, the table's answer is lane_change_right."""
    return UavObservation(
        episode_id="ep",
        tick=tick,
        uav_id=0,
        position_m=(100.0 + 0.3 * tick, 100.0, 200.0),
        velocity_mps=(6.0, 0.0, 0.0),
        euler_rad=(0.0, 0.0, 0.0),
        angular_velocity_radps=(0.0, 0.0, 0.0),
        rpm=(9000.0,) * 4,
        target_m=(900.0, 100.0, 200.0),
        serving_node=0,
        sinr_db=6.0,
        rate_bps=8e6,
        weighted_rate_bps=4e6,
        neighbours=[Neighbour(uav_id=1, rel_position_m=(12.0, 0.0, 0.0), rel_velocity_mps=(-2.0, 0.0, 0.0))],
        last_reward=reward,
        llm_tick=llm,
    )


def fly(method: str) -> list:
    sc = CATALOGUE[method].scenario(base())
    host = AgentHost("h1", InProcessMemory())  # the host's default policy: the scenario's (rule) backend
    a = AgentAssignment(
        episode_id="ep",
        tick=0,
        host_id="h1",
        uav_ids=[0],
        drone=DRONE,
        targets_m=[(900.0, 100.0, 200.0)],
        n_bs=4,
        scenario=sc,
    )
    assert host.assign(a).accepted
    directives = []
    for tick, reward, llm in ((0, None, True), (1, CRASH, False), (20, [0.1, 5.0, 0.0, 0.0], True)):
        out = host.act(ObservationBatch.of([observation(tick, reward, llm)], None, tick=tick))
        if tick == 1:
            assert len(out.reflections) == 1 and host.memory.count("uav-0") == 1  # the case, written by the host
        for c in out.directives:
            assert c.source == "rule"  # labelled rule-based, memory-grounded or not
            directives.append(c.directive)
    return directives


def test_proposed_avoids_the_directive_that_crashed_and_no_memory_does_not():
    proposed = fly("proposed")
    ablated = fly("no-memory")
    assert [d.maneuver for d in ablated] == [Maneuver.lane_change_right, Maneuver.lane_change_right]
    assert proposed[0].maneuver is Maneuver.lane_change_right  # nothing in memory yet: the table
    assert proposed[1].maneuver is not Maneuver.lane_change_right  # the crash case is retrieved and avoided
    assert proposed[1].rationale.startswith("rule, memory-grounded")
    assert proposed[1] != ablated[1]
