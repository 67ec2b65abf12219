"""Memory is advisory: with no memory-store alive the agents decide without it, at full speed."""

from __future__ import annotations

from skylane.cli.episodes import run_over_bus
from skylane.lab.stack import InProcessStack
from skylane.schemas import EpisodeStart, EpisodeState, ScenarioConfig, scenarios


def test_an_episode_without_a_memory_store_does_not_stall(tmp_path) -> None:
    data = scenarios.load("default").model_dump()
    data.update(n_uavs=4, duration_s=2)
    sc = ScenarioConfig.model_validate(data)
    # the agents are configured for the bus memory (the default) but no memory-store runs
    with InProcessStack(services=("channel", "haps-meta", "uav-agent", "sim")) as stack:
        st = run_over_bus(stack.bus, EpisodeStart(episode_id="no-store", scenario=sc, runs_dir=str(tmp_path)), False)
        host = stack["uav-agent"].host
    assert st.state is EpisodeState.completed, st.reason
    assert st.metrics["latency_s"]["agents"]["max"] < 5.0  # a stalled LLM tick waited for the 120 s deadline
    assert st.metrics["deadline_misses"] == 0
    assert host.totals["memory_errors"] >= 2  # both LLM ticks tried, failed fast, and were counted
