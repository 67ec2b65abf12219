"""A host whose memory does not answer decides without memories and says so: ActionBatch.memory_unavailable
counts the directives decided that way (the sim adds them to metrics.json). Real bus, real BusMemory with no
memory-store alive (it refuses at once); the deadline case is tests/e2e/test_memory_fault.py."""

from __future__ import annotations

from skylane.bus import Bus
from skylane.cognition.memory_client import DECISION_MEMORY_TIMEOUT_S, BusMemory
from skylane.schemas import ObservationBatch, ScenarioConfig, TeleSelector, UavObservation
from skylane.uav_agent.service import UavAgentSettings


def obs(uav: int, tick: int, llm: bool) -> UavObservation:
    return UavObservation(
        episode_id="ep",
        tick=tick,
        uav_id=uav,
        position_m=(100.0, 100.0 + 50 * uav, 150.0),
        velocity_mps=(10.0, 0.0, 0.0),
        euler_rad=(0.0, 0.0, 0.0),
        angular_velocity_radps=(0.0, 0.0, 0.0),
        rpm=(9000.0,) * 4,
        target_m=(900.0, 100.0 + 50 * uav, 150.0),
        serving_node=0,
        sinr_db=6.0,
        llm_tick=llm,
    )


def test_directives_decided_without_memories_are_counted(peer: Bus, assign_two):
    assert UavAgentSettings().memory_timeout_s == DECISION_MEMORY_TIMEOUT_S == 0.5
    sc = ScenarioConfig.model_validate(
        {"n_uavs": 2, "agents": {"tele_selector": TeleSelector.stay.value, "ddqn_checkpoint": None}}
    )
    host, a = assign_two(BusMemory(peer, timeout_s=DECISION_MEMORY_TIMEOUT_S), sc, "ep")
    first = host.act(ObservationBatch.of([obs(0, 0, True), obs(1, 0, True)], None, tick=0))
    assert len(first.directives) == 2 and all(c.source == "rule" for c in first.directives)  # decided anyway
    assert first.memory_unavailable == 2
    plain = host.act(ObservationBatch.of([obs(0, 1, False), obs(1, 1, False)], None, tick=1))
    assert plain.memory_unavailable == 0  # no memory request on a plain tick
    again = host.act(ObservationBatch.of([obs(0, 20, True), obs(1, 20, True)], None, tick=20))
    assert again.memory_unavailable == 2
    assert host.totals["memory_unavailable"] == 4 and host.totals["memory_errors"] == 2
    # without retrieval (the no-memory ablation) nothing is asked, so nothing is unavailable
    host.assign(
        a.model_copy(
            update={
                "episode_id": "ep2",
                "scenario": sc.model_copy(update={"agents": sc.agents.model_copy(update={"memory": False})}),
            }
        )
    )
    ablated = host.act(ObservationBatch.of([obs(0, 0, True).model_copy(update={"episode_id": "ep2"})], None, tick=0))
    assert ablated.memory_unavailable == 0
