"""The uav-agent service as a real process over real Zenoh: assign / act / end, refusals, malformed input."""

from __future__ import annotations

import sys

import pytest

from skylane.bus import Bus, RemoteError
from skylane.schemas import (
    ActionBatch,
    AgentAssignment,
    AgentConfig,
    EpisodeAck,
    EpisodeStop,
    HealthQuery,
    HealthReport,
    ObservationBatch,
    ScenarioConfig,
    TeleSelector,
    UavObservation,
    keys,
)
from skylane.sim.drone import load_drone_model

HOST = "host-a"


@pytest.fixture
def agent_proc(spawn_service):
    # this test runs no memory-store
    return spawn_service(
        [sys.executable, "-m", "skylane.uav_agent"], "uav-agent", HOST, env={"SKYLANE_UAV_AGENT_MEMORY": "inprocess"}
    )


def obs(uav: int, tick: int) -> UavObservation:
    return UavObservation(
        episode_id="ep-s",
        tick=tick,
        uav_id=uav,
        position_m=(100.0, 100.0 + 40 * uav, 150.0),
        velocity_mps=(0.0, 0.0, 0.0),
        euler_rad=(0.0, 0.0, 0.0),
        angular_velocity_radps=(0.0, 0.0, 0.0),
        rpm=(0.0,) * 4,
        target_m=(900.0, 100.0 + 40 * uav, 150.0),
        serving_node=1,
        sinr_db=3.0,
        llm_tick=tick == 0,
        last_reward=None if tick == 0 else [0.0, 1.0, 0.0, 0.0],
    )


def test_assign_act_end_and_bad_input_over_the_bus(peer: Bus, agent_proc) -> None:
    drone = load_drone_model()
    sc = ScenarioConfig(n_uavs=2, agents=AgentConfig(tele_selector=TeleSelector.ddqn, ddqn_checkpoint=None))
    a = AgentAssignment(
        episode_id="ep-s",
        tick=0,
        host_id=HOST,
        uav_ids=[0, 1],
        drone=drone,
        targets_m=[(900.0, 100.0, 150.0), (900.0, 140.0, 150.0)],
        n_bs=4,
        scenario=sc,
    )
    ack = peer.request(keys.host("ep-s", HOST, "assign"), a, EpisodeAck, 10.0)
    assert ack.accepted, ack.detail
    for k in range(3):
        out = peer.request(
            keys.host("ep-s", HOST, "act"),
            ObservationBatch.of([obs(0, k), obs(1, k)]),
            ActionBatch,
            10.0,
        )
        assert [x.uav_id for x in out.actions] == [0, 1]
        assert all(drone.rpm_min <= r <= drone.rpm_max for x in out.actions for r in x.rpm)
    assert out.outcomes == {} and out.decision_latency_s > 0
    # a UAV this host does not fly, a misrouted episode id, a malformed batch, a wrong schema
    with pytest.raises(RemoteError) as e:
        peer.request(
            keys.host("ep-s", HOST, "act"),
            ObservationBatch.of([obs(5, 3)]),
            ActionBatch,
            5.0,
        )
    assert e.value.code == "bad_request" and "UAV 5 is not assigned" in e.value.detail
    with pytest.raises(RemoteError) as e:
        peer.request(
            keys.host("other", HOST, "act"),
            ObservationBatch.of([obs(0, 3)]),
            ActionBatch,
            5.0,
        )
    assert e.value.code == "bad_request" and "key of episode 'other'" in e.value.detail
    bad = ObservationBatch.of([obs(0, 3)]).model_copy(update={"tick": -4})  # unvalidated, as a foreign client
    with pytest.raises(RemoteError) as e:
        peer.request(keys.host("ep-s", HOST, "act"), bad, ActionBatch, 5.0)
    assert e.value.code == "invalid_request" and "tick" in e.value.detail
    with pytest.raises(RemoteError) as e:
        peer.request(keys.host("ep-s", HOST, "act"), EpisodeStop(episode_id="ep-s"), ActionBatch, 5.0)
    assert e.value.code == "invalid_request"
    h = peer.request(keys.health("uav-agent", HOST), HealthQuery(), HealthReport, 5.0)
    assert h.rejected == 2 and h.detail["episodes"] == {"ep-s": 2}
    # still serving after all that, then the end
    ok = peer.request(
        keys.host("ep-s", HOST, "act"),
        ObservationBatch.of([obs(0, 3)]),
        ActionBatch,
        5.0,
    )
    assert len(ok.actions) == 1
    assert peer.request(keys.host("ep-s", HOST, "end"), EpisodeStop(episode_id="ep-s"), EpisodeAck, 5.0).accepted
    assert agent_proc.poll() is None
