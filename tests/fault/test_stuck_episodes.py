"""No episode gets stuck (issue 18, fault 2): a sim killed mid-episode, a gateway frozen through the final
status, a stop during a long tick, an output directory that cannot be written. Real services; the one that
is killed or frozen runs as its own process."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
from fault_helpers import TOKEN, Episode, gateway_settings, scenario

from skylane.bus import Bus, BusMode, BusSettings
from skylane.schemas import (
    ActionBatch,
    AgentAssignment,
    EpisodeAck,
    EpisodeState,
    EpisodeStatus,
    EpisodeStop,
    ObservationBatch,
    keys,
)
from skylane.schemas.nodes import NO_NODE

AUTH = {"Authorization": f"Bearer {TOKEN}"}
AGENTS = {"memory": False, "decision_deadline_s": 1.0, "llm_decision_deadline_s": 2.0}
QUICK = {"n_uavs": 3, "agents": AGENTS, "haps": {"memory": False}}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(client: httpx.Client, ep: str, pred, timeout_s: float, poll_s: float = 0.05) -> dict:
    deadline = time.monotonic() + timeout_s
    body: dict = {}
    while time.monotonic() < deadline:
        body = client.get(f"/episodes/{ep}").json()
        if pred(body):
            return body
        time.sleep(poll_s)
    raise AssertionError(f"episode {ep}: condition not met within {timeout_s} s; last {body}")


def launch(client: httpx.Client, overrides: dict, ep: str) -> None:
    r = client.post("/episodes", json={"scenario": "default", "overrides": overrides, "episode_id": ep}, headers=AUTH)
    assert r.status_code == 201, r.text


def test_a_sim_killed_mid_episode_is_failed_within_5_s_and_the_next_episode_runs(
    parts, spawn_service, tmp_path: Path
) -> None:
    runs = tmp_path / "runs"
    stack = parts(("channel", "haps-meta", "uav-agent", "gateway"), gateway=gateway_settings(tmp_path))
    sim_env = {"SKYLANE_SIM_RUNS_DIR": str(runs)}
    sim = spawn_service([sys.executable, "-m", "skylane.sim"], "sim", "sim-p", env=sim_env)
    with httpx.Client(base_url=stack["gateway"].url, timeout=10) as client:
        launch(client, {**QUICK, "duration_s": 60}, "doomed")
        wait_for(client, "doomed", lambda b: b["tick"] >= 40, 60)
        os.kill(sim.pid, signal.SIGKILL)
        t0 = time.monotonic()
        body = wait_for(client, "doomed", lambda b: b["state"] != "running", 5.0)
        lost_s = time.monotonic() - t0
        assert body["state"] == "failed" and body["reason"].startswith("sim lost"), body
        assert client.get("/episodes", params={"status": "running"}).json() == []
        events = client.get("/episodes/doomed/events", params={"poll_s": 0.05}).text  # ends: the state is final
        assert '"state":"failed"' in events
        # the services that served it drop its state (skylane.runtime.janitor): no sim knows it any more
        held = {
            "channel": stack["channel"]._episode_ids,
            "uav-agent": stack["uav-agent"].host.episodes,
            "haps-meta": lambda: stack["haps-meta"].controller.stats()["episodes"],
        }
        deadline = time.monotonic() + 10.0
        while any("doomed" in f() for f in held.values()) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [svc for svc, f in held.items() if "doomed" in f()], "a service kept the dead episode's state"
        # the slot is free and a restarted sim serves the next episode
        spawn_service([sys.executable, "-m", "skylane.sim"], "sim", "sim-p2", env=sim_env)
        launch(client, {**QUICK, "duration_s": 2}, "after")
        body = wait_for(client, "after", lambda b: b["state"] not in ("queued", "running"), 60, poll_s=0.2)
        assert body["state"] == "completed", body
    print(f"sim kill -9 -> failed 'sim lost' after {lost_s:.2f} s")


def test_a_gateway_frozen_through_the_final_status_learns_it_from_the_sim(
    tiers, parts, router_endpoint: str, tmp_path: Path
) -> None:
    parts(("uav-agent",))
    port = free_port()
    env = {
        **os.environ,
        "SKYLANE_INSTANCE": "gw-frozen",
        "SKYLANE_BUS_CONNECT": json.dumps([router_endpoint]),
        "SKYLANE_GATEWAY_PORT": str(port),
        "SKYLANE_GATEWAY_AUTH_TOKEN": TOKEN,
        "SKYLANE_GATEWAY_RUNS_DIR": str(tmp_path / "runs"),
        "SKYLANE_GATEWAY_REGISTRY_PATH": str(tmp_path / "gw.sqlite3"),
        "SKYLANE_GATEWAY_RECORD": "false",
        "SKYLANE_GATEWAY_RERUN_WEB_PORT": str(free_port()),
        "SKYLANE_LOG_LEVEL": "WARNING",
    }
    gw = subprocess.Popen([sys.executable, "-m", "skylane.gateway"], env=env, stdout=subprocess.DEVNULL)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10) as client:
            deadline = time.monotonic() + 30
            while True:
                try:
                    client.get("/health")
                    break
                except httpx.TransportError:
                    assert time.monotonic() < deadline and gw.poll() is None
                    time.sleep(0.1)
            launch(client, {**QUICK, "duration_s": 3}, "unseen-end")
            wait_for(client, "unseen-end", lambda b: b["tick"] >= 10, 30)
            os.kill(gw.pid, signal.SIGSTOP)  # frozen while the episode ends: its final status goes unheard
            runner = tiers["sim"]
            deadline = time.monotonic() + 60
            while "unseen-end" not in runner.results:
                assert time.monotonic() < deadline
                time.sleep(0.1)
            time.sleep(0.5)
            os.kill(gw.pid, signal.SIGCONT)
            t0 = time.monotonic()
            body = wait_for(client, "unseen-end", lambda b: b["state"] != "running", 5.0)
            assert body["state"] == "completed", body
            assert body["metrics"].get("ticks") == 60
            print(f"gateway SIGCONT -> completed after {time.monotonic() - t0:.2f} s")
    finally:
        os.kill(gw.pid, signal.SIGCONT)
        gw.terminate()
        gw.wait(10)


def test_a_forged_final_status_does_not_end_a_running_episode(tiers, parts, router: Bus, tmp_path: Path) -> None:
    stack = parts(("uav-agent", "gateway"), gateway=gateway_settings(tmp_path))
    with httpx.Client(base_url=stack["gateway"].url, timeout=10) as client:
        # real time: the episode is still running when the forged status comes (lockstep would be over by then)
        launch(client, {**QUICK, "duration_s": 30, "mode": "realtime"}, "forged")
        wait_for(client, "forged", lambda b: b["tick"] >= 10, 30)
        router.publish(keys.status("forged"), EpisodeStatus(episode_id="forged", state=EpisodeState.completed))
        time.sleep(1.0)
        assert client.get("/episodes/forged").json()["state"] == "running"
        r = client.post("/episodes/forged/stop", headers=AUTH)
        assert r.status_code == 200
        wait_for(client, "forged", lambda b: b["state"] == "stopped", 2.0)
    assert stack["gateway"].manager.reconciler.stats["reconciled"] >= 1


class _SlowOnLlmTicks:
    """A host that flies hover RPMs and, from its second LLM tick on, takes 60 s to answer (a slow model)."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.hover = 0.0
        self.release = threading.Event()  # set at the test's end: the handler's thread must not outlive it
        bus.queryable(keys.host_any("slow-0", "assign"), AgentAssignment, self._assign)
        bus.queryable(keys.host_any("slow-0", "act"), ObservationBatch, self._act)
        bus.queryable(
            keys.host_any("slow-0", "end"),
            EpisodeStop,
            lambda s, _k: EpisodeAck(episode_id=s.episode_id, accepted=True),
        )
        bus.declare_token(keys.alive("uav-agent", "slow-0"))

    def _assign(self, a: AgentAssignment, _k: str) -> EpisodeAck:
        d = a.drone
        self.hover = (d.mass_kg * d.gravity_mps2 / (4 * d.kf_n_per_rpm2)) ** 0.5
        return EpisodeAck(episode_id=a.episode_id, accepted=True)

    def _act(self, b: ObservationBatch, _k: str) -> ActionBatch:
        if b.llm_tick and b.tick > 0:
            self.release.wait(60)
        return ActionBatch(
            episode_id=b.episode_id,
            tick=b.tick,
            uav_ids=b.uav_ids,
            rpm=[[self.hover] * 4 for _ in b.uav_ids],
            tele_kind=[0] * len(b.uav_ids),
            tele_target=[NO_NODE] * len(b.uav_ids),
        )


def test_stop_takes_effect_within_2_s_during_a_long_tick(tiers, parts, router_endpoint: str, tmp_path: Path) -> None:
    stack = parts(("gateway",), gateway=gateway_settings(tmp_path))
    slow_bus = Bus(BusSettings(mode=BusMode.peer, connect=[router_endpoint]), name="slow")
    host = _SlowOnLlmTicks(slow_bus)
    try:
        with httpx.Client(base_url=stack["gateway"].url, timeout=10) as client:
            agents = {**AGENTS, "llm_decision_deadline_s": 100.0}
            launch(client, {**QUICK, "n_uavs": 2, "duration_s": 30, "agents": agents}, "long-tick")
            wait_for(client, "long-tick", lambda b: b["tick"] >= 20, 30)  # tick 20 waits 60 s for the host
            time.sleep(0.5)
            t0 = time.monotonic()
            assert client.post("/episodes/long-tick/stop", headers=AUTH).status_code == 200
            body = wait_for(client, "long-tick", lambda b: b["state"] != "running", 2.0)
            print(f"stop during a 60 s tick -> stopped after {time.monotonic() - t0:.2f} s")
            assert body["state"] == "stopped", body
    finally:
        host.release.set()
        slow_bus.close()


def test_an_unwritable_output_directory_ends_the_episode_with_a_reason(parts, router: Bus, tmp_path: Path) -> None:
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the runs directory should be")
    parts(("channel", "haps-meta", "uav-agent"))
    sc = scenario(duration_s=1, **QUICK)
    # one episode at a time: an episode that ended on a write error must not keep its slot
    sim = parts(
        ("sim",), sim={"runs_dir": blocker / "runs", "max_concurrent_episodes": 1, "runs_dir_from_request": False}
    )
    for ep in ("nowhere-1", "nowhere-2"):
        st = Episode(router, sc, ep, tmp_path).result(60)
        assert st.state is EpisodeState.failed, st.reason
        assert "cannot write the episode's output directory" in st.reason, st.reason
    # outputs that cannot be written at the end (metrics.json is a directory: as good as a full disk)
    runs = tmp_path / "runs"
    (runs / "late" / "metrics.json").mkdir(parents=True)
    sim["sim"].settings.runs_dir = runs  # the same sim: an in-process service's queryables outlive its stop()
    st = Episode(router, sc, "late", tmp_path).result(60)
    assert st.state is EpisodeState.failed and "cannot write the episode's outputs" in st.reason, st.reason
    assert st.metrics["ticks"] == 20  # it flew; what it measured is in the final status
    assert Episode(router, sc, "next", tmp_path).result(60).state is EpisodeState.completed
    deadline = time.monotonic() + 5.0  # the final status goes out just before the runner is dropped
    while sim["sim"].runners and time.monotonic() < deadline:
        time.sleep(0.02)
    assert sim["sim"].runners == {} and set(sim["sim"].results) >= {"nowhere-1", "nowhere-2", "late", "next"}


def test_no_file_system_path_comes_from_the_bus(parts, router: Bus, tmp_path: Path) -> None:
    """A sim service writes under its own runs_dir whatever directory a start request names."""
    parts(("channel", "haps-meta", "uav-agent"))
    mine, theirs = tmp_path / "sim-runs", tmp_path / "elsewhere"
    parts(("sim",), sim={"runs_dir": mine, "runs_dir_from_request": False})
    st = Episode(router, scenario(duration_s=1, **QUICK), "where", theirs).result(60)
    assert st.state is EpisodeState.completed, st.reason
    assert (mine / "where" / "metrics.json").is_file() and not theirs.exists()
