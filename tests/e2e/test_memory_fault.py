"""A memory fault mid-episode is bounded by the memory deadline (issue 18, fault 3; docs/reliability.md).

The memory-store is a real OS process, frozen with SIGSTOP for a few seconds while an episode runs; the
deciding tiers (uav-agent, haps-meta) and the sim + channel each run on their own Zenoh session (in this
process), so every request between them takes the wire through the test's router: the sim asks the host,
whose handler asks the frozen store — the nested request that used to hold the host's reply until the
sim's LLM-tick deadline. Now each memory request gives up after the service's ``memory_timeout_s`` (0.5 s by
default), the tier decides without memories, and the episode carries on; every such decision is counted
in ``metrics.json`` (``memory_unavailable``), and no record the store acknowledged is lost.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from pathlib import Path

import pytest

from skylane.bus import Bus, BusMode, BusSettings
from skylane.cli.episodes import run_over_bus
from skylane.cognition.memory_client import DECISION_MEMORY_TIMEOUT_S, BusMemory
from skylane.lab.stack import InProcessStack
from skylane.schemas import EpisodeStart, EpisodeState, EpisodeStatus, ScenarioConfig, keys, scenarios

pytestmark = pytest.mark.slow

FREEZE_S = 4.0
DEADLINE_S = 20.0  # the scenario's LLM/HAPS-tick deadline: a stall shows as a wait this long (default 120 s)


def scenario() -> ScenarioConfig:
    data = scenarios.load("default").model_dump()
    data.update(n_uavs=4, duration_s=30)
    data["agents"] = {**data["agents"], "memory_fresh": True, "llm_decision_deadline_s": DEADLINE_S}
    # HAPS decisions every second (with the UAVs' LLM ticks), so the freeze meets both tiers
    data["haps"] = {**data["haps"], "period_ticks": 20, "decision_deadline_s": DEADLINE_S}
    return ScenarioConfig.model_validate(data)


@pytest.fixture
def stacks(router: Bus, router_endpoint: str, spawn_service, tmp_path: Path):
    store = spawn_service(
        [sys.executable, "-m", "skylane.memory_store"],
        "memory-store",
        "mem-fault",
        env={"SKYLANE_MEMORY_STORE_DB_PATH": str(tmp_path / "memory.sqlite")},
    )
    buses, running = [], []
    try:
        for services in (("channel",), ("haps-meta",), ("uav-agent",), ("sim",)):
            bus = Bus(BusSettings(mode=BusMode.peer, connect=[router_endpoint]), name="+".join(services))
            buses.append(bus)
            st = InProcessStack(services=services, bus=bus)
            st.start()
            running.append(st)
        yield store, buses[-1], {s: st[s] for st in running for s in st.running}
    finally:
        for st in reversed(running):
            st.stop()
        for b in buses:
            b.close()


def _run(bus: Bus, sc: ScenarioConfig, ep: str, runs: Path, on_tick=None) -> EpisodeStatus:
    if on_tick is not None:
        bus.subscribe(keys.status(ep), EpisodeStatus, lambda st, _k: on_tick(st.tick))
    return run_over_bus(bus, EpisodeStart(episode_id=ep, scenario=sc, runs_dir=str(runs)), progress=False)


def test_a_frozen_memory_store_costs_at_most_the_memory_deadline(stacks, tmp_path: Path) -> None:
    store, sim_bus, services = stacks
    host, meta = services["uav-agent"].host, services["haps-meta"].controller
    sc = scenario()
    frozen_at: list[float] = []
    thawed = threading.Event()

    def freeze_once(tick: int | None) -> None:
        if tick is not None and tick >= 40 and not frozen_at:
            frozen_at.append(time.monotonic())
            store.send_signal(signal.SIGSTOP)
            threading.Timer(FREEZE_S, lambda: (store.send_signal(signal.SIGCONT), thawed.set())).start()

    t0 = time.monotonic()
    try:
        st = _run(sim_bus, sc, "mem-freeze", tmp_path, freeze_once)
    finally:
        thawed.wait(FREEZE_S + 5)
        store.send_signal(signal.SIGCONT)
    wall = time.monotonic() - t0
    assert frozen_at, "the episode ended before the freeze began"
    assert st.state is EpisodeState.completed, st.reason
    m = st.metrics
    # every directive still came from the rule reasoner, on time: no deadline was missed
    assert m["deadline_misses"] == 0 and m["haps_fallbacks"] == 0
    assert set(m["decision_outcomes"]["uav"]) == {"rule"} and m["decision_outcomes"]["haps"] == {"rule": 30}
    # no tick waited anywhere near the LLM-tick deadline: each memory request gave up after its deadline
    assert m["latency_s"]["agents"]["max"] < DECISION_MEMORY_TIMEOUT_S + 1.5, m["latency_s"]["agents"]
    assert m["latency_s"]["haps"]["max"] < 2 * DECISION_MEMORY_TIMEOUT_S + 1.5, m["latency_s"]["haps"]
    assert wall < DEADLINE_S, f"episode took {wall:.1f} s"
    # counted, per tier, in metrics.json
    assert m["memory_unavailable"]["uav"] >= 4 and m["memory_unavailable"]["haps"] >= 1, m["memory_unavailable"]
    assert host.totals["memory_unavailable"] == m["memory_unavailable"]["uav"]
    assert meta.totals["memory_unavailable"] == m["memory_unavailable"]["haps"]

    # the store is back: no acknowledged record lost, and the next episode decides with its memories again
    mem = BusMemory(sim_bus, timeout_s=10.0)
    assert mem._stores.wait_for(bool, 15.0), "the memory-store never came back"
    stored = sum(mem.count(f"uav-{u}") for u in range(4))
    assert stored >= host.totals["memory_inserts"] > 0
    assert mem.count("haps") >= meta.totals["memory_inserts"] > 0
    sc2 = ScenarioConfig.model_validate({**sc.model_dump(), "duration_s": 3})
    after = _run(sim_bus, sc2, "mem-after", tmp_path)
    assert after.state is EpisodeState.completed and after.metrics["memory_unavailable"] == {"uav": 0, "haps": 0}
