"""The closed loop end to end, every tier in its own OS process over Zenoh (issue 5's acceptance tests)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from skylane.bus import Bus
from skylane.cli.episodes import run_over_bus
from skylane.lab.stack import EPISODE_SERVICES, InProcessStack
from skylane.launcher import Launcher
from skylane.schemas import EpisodeStart, EpisodeState, EpisodeStatus, ScenarioConfig, keys, scenarios

pytestmark = pytest.mark.slow

#: Metrics that depend on wall time or scheduling, not on the simulated world, and the code version (each
#: process stamps the commit it started on: a commit between the two runs must not read as nondeterminism).
NON_DETERMINISTIC = {"wall_time_s", "setup_s", "real_time_factor", "latency_s", "events", "code_version"}


def scenario(name: str = "default", **overrides) -> ScenarioConfig:
    data = scenarios.load(name).model_dump()
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return ScenarioConfig.model_validate(data)


def run(bus: Bus, sc: ScenarioConfig, ep: str, runs: Path) -> EpisodeStatus:
    return run_over_bus(bus, EpisodeStart(episode_id=ep, scenario=sc, runs_dir=str(runs)), progress=False)


@pytest.fixture
def stack(router_endpoint: str, tmp_path: Path, request):
    replicas = getattr(request, "param", 1)
    launcher = Launcher(
        services=EPISODE_SERVICES,
        router_endpoint=router_endpoint,
        log_dir=tmp_path / "logs",
        replicas={"uav-agent": replicas},
        runs_dir=tmp_path / "runs",  # the sim's own setting: the start request names only the episode
        env={"SKYLANE_MEMORY_STORE_DB_PATH": str(tmp_path / "memory.sqlite")},
    )
    launcher.start(ready_timeout_s=120)
    try:
        yield launcher
    finally:
        launcher.stop()


def test_episode_completes_with_every_tier_separate(stack: Launcher, tmp_path: Path) -> None:
    sc = scenario(n_uavs=5, duration_s=10)
    st = run(stack.bus, sc, "e2e-basic", tmp_path / "runs")
    assert st.state is EpisodeState.completed, st.reason
    out = tmp_path / "runs" / "e2e-basic"
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["ticks"] == sc.n_ticks == 200
    assert len((out / "ticks.csv").read_text().strip().splitlines()) == 1 + 200
    assert metrics["deadline_misses"] == 0 and metrics["fallback_actions"] == 0
    assert metrics["decision_outcomes"]["uav"]["rule"] == 5 * 10  # one directive per UAV per second
    assert metrics["decision_outcomes"]["haps"]["rule"] == 2  # ticks 0 and 100
    # every tier really was its own process and served this episode
    reports = {r.service: r for r in stack.health()}
    assert set(EPISODE_SERVICES) <= set(reports)
    assert len({r.pid for r in reports.values()}) == len(reports)
    assert reports["channel"].messages_in >= 200 and reports["uav-agent"].messages_in >= 200


@pytest.mark.parametrize("stack", [2], indirect=True)
def test_lockstep_is_deterministic_across_deployments(stack: Launcher, tmp_path: Path) -> None:
    """Same (scenario, seed): two hosts in separate processes vs. everything in one process → same metrics."""
    sc = scenario(n_uavs=6, duration_s=6, seed=11, agents={"memory_fresh": True})
    a = run(stack.bus, sc, "det-a", tmp_path / "runs")
    with InProcessStack(settings_overrides={"memory-store": {"db_path": str(tmp_path / "inproc.sqlite")}}) as st:
        b = run(st.bus, sc, "det-b", tmp_path / "runs")
    assert a.state is b.state is EpisodeState.completed
    ma = {k: v for k, v in a.metrics.items() if k not in NON_DETERMINISTIC}
    mb = {k: v for k, v in b.metrics.items() if k not in NON_DETERMINISTIC}
    assert ma == mb
    rows_a = (tmp_path / "runs" / "det-a" / "ticks.csv").read_text()
    rows_b = (tmp_path / "runs" / "det-b" / "ticks.csv").read_text()
    assert rows_a == rows_b


def test_meta_controller_keeps_haps_capacity_where_greedy_violates_it(stack: Launcher, tmp_path: Path) -> None:
    meta = run(stack.bus, scenario(n_uavs=10, duration_s=30), "meta-on", tmp_path / "runs")
    greedy = run(stack.bus, scenario("greedy-m10", duration_s=30), "meta-off", tmp_path / "runs")
    assert meta.state is greedy.state is EpisodeState.completed
    assert greedy.metrics["haps_capacity_violation_pct"] > 0.0
    assert meta.metrics["haps_capacity_violation_pct"] == 0.0


def test_collisions_are_counted_when_two_uavs_are_steered_at_each_other(stack: Launcher, tmp_path: Path) -> None:
    a, b = (500.0, 300.0, 150.0), (503.0, 300.0, 150.0)
    sc = scenario(
        n_uavs=2,
        duration_s=3,
        sim={"missions": [{"origin_m": a, "target_m": b}, {"origin_m": b, "target_m": a}]},
    )
    st = run(stack.bus, sc, "collide", tmp_path / "runs")
    assert st.state is EpisodeState.completed, st.reason
    assert st.metrics["collision_events"] >= 1
    assert st.metrics["collision_rate"] == 1.0
    assert st.metrics["separation_violations"] >= 1
    # the crash penalty reaches the agents although the UAVs stop flying with it: they reflect on it
    assert st.metrics["reflections"].get("uav", 0) >= 1


@pytest.mark.parametrize("stack", [2], indirect=True)
def test_kill_9_of_an_agent_host_mid_episode(stack: Launcher, tmp_path: Path) -> None:
    sc = scenario(n_uavs=6, duration_s=20)
    result: list[EpisodeStatus] = []
    t = threading.Thread(target=lambda: result.append(run(stack.bus, sc, "kill-host", tmp_path / "runs")))
    reached = threading.Event()
    stack.bus.subscribe(keys.status("kill-host"), EpisodeStatus, lambda s, _k: s.tick >= 100 and reached.set())
    t.start()
    assert reached.wait(120), "episode never reached tick 100"
    victim = next(c for c in stack.children if c.service == "uav-agent")
    os.kill(victim.proc.pid, signal.SIGKILL)
    t.join(300)
    st = result[0]
    assert st.state is EpisodeState.completed, st.reason
    assert st.metrics["ticks"] == sc.n_ticks
    text = "\n".join(st.metrics["events"])
    assert f"host {victim.instance} lost" in text
    assert "reassigned to host" in text


def test_malformed_actions_are_rejected_and_counted(stack: Launcher, router_endpoint: str, tmp_path: Path) -> None:
    env = {
        **os.environ,
        "SKYLANE_BUS_CONNECT": json.dumps([router_endpoint]),
        "SKYLANE_INSTANCE": "rogue-0",
        "SKYLANE_LOG_LEVEL": "ERROR",
    }
    rogue = subprocess.Popen([sys.executable, str(Path(__file__).with_name("rogue_host.py"))], env=env)
    try:
        deadline = time.monotonic() + 30
        while keys.alive("uav-agent", "rogue-0") not in stack.bus.alive(keys.alive_all("uav-agent")):
            assert time.monotonic() < deadline
            time.sleep(0.1)
        st = run(stack.bus, scenario(n_uavs=4, duration_s=5), "rogue", tmp_path / "runs")
    finally:
        rogue.send_signal(signal.SIGTERM)
        rogue.wait(10)
    assert st.state is EpisodeState.completed, st.reason
    m = st.metrics
    assert m["rejected_replies"] >= 3  # the rogue's answers were refused ...
    assert m["fallback_actions"] >= 3 * 2  # ... its two UAVs flew the fallback meanwhile ...
    assert any("unresponsive" in e for e in m["events"])  # ... then moved to the healthy host
    assert any("reassigned to host" in e for e in m["events"])
    assert m["ticks"] == 100


def _run_and_kill(stack: Launcher, service: str, sc: ScenarioConfig, ep: str, runs: Path) -> EpisodeStatus:
    result: list[EpisodeStatus] = []
    reached = threading.Event()
    stack.bus.subscribe(keys.status(ep), EpisodeStatus, lambda s, _k: s.tick >= 40 and reached.set())
    t = threading.Thread(target=lambda: result.append(run(stack.bus, sc, ep, runs)))
    t.start()
    assert reached.wait(120), "episode never reached tick 40"
    victim = next(c for c in stack.children if c.service == service)
    os.kill(victim.proc.pid, signal.SIGKILL)
    t.join(120)
    assert not t.is_alive(), f"the episode hung after {service} died"
    return result[0]


def test_a_dead_channel_ends_the_episode_with_a_clear_reason(stack: Launcher, tmp_path: Path) -> None:
    st = _run_and_kill(stack, "channel", scenario(n_uavs=4, duration_s=30), "dead-channel", tmp_path / "runs")
    assert st.state is EpisodeState.failed
    assert "channel" in st.reason
    assert (tmp_path / "runs" / "dead-channel" / "metrics.json").exists()  # what happened so far is kept


def test_a_dead_meta_controller_degrades_to_idle(stack: Launcher, tmp_path: Path) -> None:
    st = _run_and_kill(stack, "haps-meta", scenario(n_uavs=4, duration_s=12), "dead-haps", tmp_path / "runs")
    assert st.state is EpisodeState.completed, st.reason
    assert st.metrics["haps_fallbacks"] >= 1  # tick 100, 200 had no meta-controller: Idle, counted
    assert any("HAPS directive missing" in e for e in st.metrics["events"])
