"""Agent-host faults (issue 18, faults 4 and 5): a host frozen mid-episode, a token whose host never answers,
a malformed liveliness key. The agent hosts are real ``python -m skylane.uav_agent`` processes."""

from __future__ import annotations

import csv
import json
import os
import signal
import time
from pathlib import Path

import numpy as np
from fault_helpers import Episode, agent_cmd, scenario

from skylane.bus import Bus, BusMode, BusSettings
from skylane.lab.stack import InProcessStack
from skylane.schemas import AgentAssignment, EpisodeAck, EpisodeState, keys

#: Deadlines short enough for a test, long enough for a loaded 2-core machine.
AGENTS = {"memory": False, "decision_deadline_s": 1.0, "llm_decision_deadline_s": 2.0}


def _series(path: Path) -> dict[int, np.ndarray]:
    """uav_series.csv as {uav: array (ticks, 4) of tick, x, y, z}."""
    rows: dict[int, list] = {}
    with open(path) as fh:
        for r in csv.DictReader(fh):
            rows.setdefault(int(r["uav"]), []).append(
                [float(r["tick"]), float(r["x_m"]), float(r["y_m"]), float(r["z_m"])]
            )
    return {u: np.asarray(v) for u, v in rows.items()}


def test_a_host_frozen_mid_episode_leaves_its_uavs_holding_and_the_episode_degraded(
    tiers, router: Bus, spawn_service, tmp_path: Path
) -> None:
    host = spawn_service(agent_cmd(), "uav-agent", "host-a")
    sc = scenario(n_uavs=4, duration_s=20, agents=AGENTS, haps={"memory": False}, sim={"record_uav_series": True})
    ep = Episode(router, sc, "frozen-host", tmp_path / "runs")
    try:
        ep.wait_tick(60)
        os.kill(host.pid, signal.SIGSTOP)  # frozen: its token lives on until the lease runs out
        st = ep.result()
    finally:
        os.kill(host.pid, signal.SIGKILL)
    m = st.metrics
    assert st.state is EpisodeState.completed, st.reason
    assert st.degraded and m["degraded"]
    reasons = "\n".join(st.degraded_reasons)
    # dropped after 3 missed deadlines, or lost when its lease ran out (2 s), whichever came first
    assert "agent host host-a unresponsive" in reasons or "agent host host-a lost" in reasons, reasons
    assert "flying UAVs [0, 1, 2, 3]" in reasons
    assert "hold-position fallback" in reasons
    assert m["hold_fallback"]["uavs"] == [0, 1, 2, 3] and m["hold_fallback"]["uav_ticks"] > 4 * 250
    # safe: no no-fly entry, nobody out of the airspace or on the ground ...
    assert m["no_fly_entries"] == 0 and m["out_of_airspace"] == 0 and m["ground_contacts"] == 0
    # ... and really holding: over the last 5 s every UAV moved less than a metre
    out = tmp_path / "runs" / "frozen-host"
    for u, s in _series(out / "uav_series.csv").items():
        tail = s[s[:, 0] >= sc.n_ticks - 100, 1:]
        assert np.ptp(tail, axis=0).max() < 1.0, f"UAV {u} drifts: {np.ptp(tail, axis=0)}"
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["degraded"] is True and saved["degraded_reasons"] == st.degraded_reasons


def test_a_token_whose_host_never_answers_is_dropped_and_its_uavs_reassigned(
    tiers, router: Bus, router_endpoint: str, spawn_service, tmp_path: Path
) -> None:
    spawn_service(agent_cmd(), "uav-agent", "host-b")
    ghost = Bus(BusSettings(mode=BusMode.peer, connect=[router_endpoint]), name="ghost")
    try:
        # a host that holds its token and its queryable but never replies (a wedged or rogue process) ...
        ghost.queryable(keys.host_any("ghost-0", "assign"), AgentAssignment, lambda _m, _k: time.sleep(30))
        ghost.declare_token(keys.alive("uav-agent", "ghost-0"))
        # ... and a bare token with a malformed key (one segment too many), which must be ignored
        ghost.declare_token("skylane/alive/uav-agent/ghost-1/extra")
        sc = scenario(n_uavs=4, duration_s=3, agents=AGENTS, haps={"memory": False})
        first = Episode(router, sc, "ghost-1st", tmp_path / "runs").result()
        t0 = time.monotonic()
        second = Episode(router, sc, "ghost-2nd", tmp_path / "runs").result()
        second_s = time.monotonic() - t0
    finally:
        ghost.close()
    assert first.state is EpisodeState.completed, first.reason
    assert first.degraded
    assert any("ghost-0 did not answer its assignment" in r for r in first.degraded_reasons)
    assert any("UAVs" in e and "reassigned" not in e and "ghost-0" in e for e in first.events)
    assert first.metrics["fallback_actions"] == 0  # host-b flew all four from tick 0
    # the next episode does not wait for the ghost again, and runs whole
    assert second.state is EpisodeState.completed and not second.degraded, second.degraded_reasons
    assert second_s < 3.0 + 8.0


def test_a_refusing_host_still_fails_the_episode_with_its_reason(tiers, router: Bus, router_endpoint: str) -> None:
    refuser = Bus(BusSettings(mode=BusMode.peer, connect=[router_endpoint]), name="refuser")
    try:
        refuser.queryable(
            keys.host_any("refuser-0", "assign"),
            AgentAssignment,
            lambda m, _k: EpisodeAck(episode_id=m.episode_id, accepted=False, detail="no LLM server at http://x"),
        )
        refuser.declare_token(keys.alive("uav-agent", "refuser-0"))
        st = Episode(router, scenario(n_uavs=2, duration_s=1, agents=AGENTS), "refused", Path("/tmp")).result()
    finally:
        refuser.close()
    assert st.state is EpisodeState.failed and "refused its UAVs: no LLM server at http://x" in st.reason


def test_uavs_holding_for_want_of_a_host_go_to_a_host_that_comes_up(
    tiers, router: Bus, router_endpoint: str, spawn_service, tmp_path: Path
) -> None:
    host = spawn_service(agent_cmd(), "uav-agent", "host-c")
    # long: with no host to wait for, the sim flies holding UAVs at many times real time, and the new host needs
    # a second or so to start
    sc = scenario(n_uavs=3, duration_s=240, agents=AGENTS, haps={"memory": False})
    ep = Episode(router, sc, "host-comes-up", tmp_path / "runs")
    ep.wait_tick(40)
    os.kill(host.pid, signal.SIGKILL)
    ep.wait_tick(100)  # holding meanwhile
    # a host that comes up while the UAVs hold: on its own session, started here (a process would start
    # slower than the sim flies UAVs that no host slows down)
    bus = Bus(BusSettings(mode=BusMode.peer, connect=[router_endpoint]), name="host-d")
    late = InProcessStack(services=("uav-agent",), bus=bus, settings_overrides={"uav-agent": {"instance": "host-d"}})
    late.start()
    try:
        st = ep.result(240)
    finally:
        late.stop()
        bus.close()
    assert st.state is EpisodeState.completed, st.reason
    events = "\n".join(st.events)
    # its token went at once; requests in flight at the kill may have had it dropped as unresponsive first
    assert "host host-c lost (liveliness)" in events or "host host-c unresponsive" in events, events
    assert "UAVs [0, 1, 2] reassigned to host host-d" in events, events
    hold = st.metrics["hold_fallback"]
    assert hold["uavs"] == [0, 1, 2] and 0 < hold["uav_ticks"] < 3 * (sc.n_ticks - 100), hold
    assert st.degraded and any("agent host host-c" in r for r in st.degraded_reasons), st.degraded_reasons
