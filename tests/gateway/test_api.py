"""The REST API against the sim double over real Zenoh sessions (FastAPI's TestClient drives the app)."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import pytest
import rerun as rr
from fastapi.testclient import TestClient
from gw_helpers import free_port

from skylane.gateway import recorder as recorder_mod
from skylane.gateway.api import create_app
from skylane.gateway.episodes import EpisodeManager
from skylane.gateway.registry import EpisodeRegistry
from skylane.gateway.settings import GatewaySettings
from skylane.schemas import HealthReport, HealthStatus

TOKEN = "t" * 32
AUTH = {"Authorization": f"Bearer {TOKEN}"}
SMALL = {"scenario": "default", "overrides": {"n_uavs": 3, "duration_s": 2}}


def make_client(bus, tmp_path: Path, **over) -> tuple[TestClient, EpisodeManager]:
    s = GatewaySettings(
        runs_dir=tmp_path / "runs",
        registry_path=tmp_path / "reg.sqlite3",
        auth_token=TOKEN,
        rerun_grpc_port=free_port(),
        rerun_web_port=9090,
        **over,
    )
    reg = EpisodeRegistry(s.registry_path)
    mgr = EpisodeManager(bus, reg, s)

    def health() -> HealthReport:
        return HealthReport(
            service="gateway",
            instance="t",
            version="0",
            uptime_s=0,
            pid=1,
            messages_in=0,
            messages_out=0,
            rejected=0,
            errors=0,
            status=HealthStatus.ok,
        )

    return TestClient(create_app(mgr, s, health, TOKEN)), mgr


@pytest.fixture
def api(sim, client_bus, tmp_path):
    client, mgr = make_client(client_bus, tmp_path)
    with client:
        yield client
    mgr.close()
    mgr.registry.close()


def wait_state(client: TestClient, ep: str, states: set[str], timeout_s: float = 30.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        body = client.get(f"/episodes/{ep}").json()
        if body["state"] in states:
            return body
        time.sleep(0.05)
    raise AssertionError(f"episode {ep} never reached {states}: {body}")


def test_launch_follow_and_fetch_artifacts(api, tmp_path):
    mgr = api.app.state.manager
    r = api.post("/episodes", json={**SMALL, "episode_id": "ep-a"}, headers=AUTH)
    assert r.status_code == 201, r.text
    assert r.json()["state"] == "running" and r.json()["total_ticks"] == 40
    done = wait_state(api, "ep-a", {"completed"})
    assert done["tick"] == 40 and done["progress"] == 1.0 and done["reason"] == "all ticks done"
    assert api.get("/episodes", params={"status": "completed"}).json()[0]["id"] == "ep-a"
    assert api.get("/episodes", params={"status": "running"}).json() == []
    m = api.get("/episodes/ep-a/metrics").json()
    assert m["final"] and m["metrics"]["ticks"] == 40
    csv_text = api.get("/episodes/ep-a/metrics", headers={"Accept": "text/csv"}).text
    assert csv_text.splitlines()[0] == "tick,mean_rate_bps,handovers" and len(csv_text.splitlines()) == 41
    assert api.get("/episodes/ep-a/metrics", params={"format": "csv"}).headers["content-type"].startswith("text/csv")
    # The recorder is closed once the final status arrived; the .rrd can be read back.
    deadline = time.monotonic() + 10
    while "ep-a" in mgr.live_episodes() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert "ep-a" not in mgr.live_episodes(), "recorder not released after the final status"
    rrd = api.get("/episodes/ep-a/recording")
    assert rrd.status_code == 200
    path = tmp_path / "dl.rrd"
    path.write_bytes(rrd.content)
    assert rr.chunk.RrdReader(str(path)).recordings()[0].recording_id == "ep-a"
    v = api.get("/episodes/ep-a/viewer").json()
    assert not v["live"] and v["source_url"].endswith("/episodes/ep-a/recording.rrd")
    assert v["viewer_url"].startswith("http://127.0.0.1:9090/?url=")


def test_a_closing_recorder_keeps_its_episode_slot_and_file(sim, api, monkeypatch):
    """The race: a finished episode left the manager before its recorder had closed, so the next launch got
    the same live slot (the old gRPC port still bound) and GET /recording served a file still being rewritten."""
    mgr = api.app.state.manager
    closing, go_on = threading.Event(), threading.Event()
    real = recorder_mod.optimize_recording

    def held_optimize(path, timeout_s=120.0):  # the real compaction, started only when the test says so
        closing.set()
        go_on.wait(30)
        return real(path, timeout_s)

    monkeypatch.setattr(recorder_mod, "optimize_recording", held_optimize)
    assert api.post("/episodes", json={**SMALL, "episode_id": "ep-r1"}, headers=AUTH).status_code == 201
    wait_state(api, "ep-r1", {"completed"})
    assert closing.wait(10), "the recorder never started closing"
    assert "ep-r1" in mgr.live_episodes(), "episode dropped while its recorder is still closing"
    assert mgr.live_recorder("ep-r1") is None  # not live any more: the viewer links the file
    sim.tick_wall_s = 0.05
    long = {"scenario": "default", "overrides": {"n_uavs": 2, "duration_s": 30}, "episode_id": "ep-r2"}
    assert api.post("/episodes", json=long, headers=AUTH).status_code == 201
    rec2 = mgr.live_recorder("ep-r2")
    assert rec2 is not None and rec2.grpc_port == mgr.settings.rerun_grpc_port + 1, "slot 0 is still ep-r1's"
    got: dict = {}
    fetch = threading.Thread(target=lambda: got.setdefault("r", api.get("/episodes/ep-r1/recording")))
    fetch.start()
    fetch.join(0.5)
    assert fetch.is_alive(), "the recording was served while its recorder was still closing"
    go_on.set()
    fetch.join(30)
    assert got["r"].status_code == 200
    path = mgr.settings.runs_dir / "dl-r1.rrd"
    path.write_bytes(got["r"].content)
    assert rr.chunk.RrdReader(str(path)).recordings()[0].recording_id == "ep-r1"
    assert path.stat().st_size == (mgr.settings.runs_dir / "ep-r1" / "recording.rrd").stat().st_size
    assert "ep-r1" not in mgr.live_episodes()
    assert api.post("/episodes/ep-r2/stop", headers=AUTH).status_code == 200
    wait_state(api, "ep-r2", {"stopped"})


def test_sse_progress_stream(api):
    api.post("/episodes", json={**SMALL, "episode_id": "ep-sse"}, headers=AUTH)
    with api.stream("GET", "/episodes/ep-sse/events", params={"poll_s": 0.05}) as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        states = [json.loads(line[5:])["state"] for line in r.iter_lines() if line.startswith("data:")]
    assert states[-1] == "completed" and len(states) >= 2


def test_stop_and_conflicts(sim, api):
    sim.tick_wall_s = 0.05
    r = api.post(
        "/episodes",
        json={"scenario": "default", "overrides": {"n_uavs": 2, "duration_s": 30}, "episode_id": "ep-stop"},
        headers=AUTH,
    )
    assert r.status_code == 201
    live = api.get("/episodes/ep-stop/viewer").json()
    assert live["live"] and live["source_url"].startswith("rerun+http://127.0.0.1:")
    assert api.post("/episodes/ep-stop/stop", headers=AUTH).status_code == 200
    done = wait_state(api, "ep-stop", {"stopped"})
    assert done["reason"] == "stopped by request"
    r = api.post("/episodes/ep-stop/stop", headers=AUTH)
    assert r.status_code == 409 and "already stopped" in r.json()["detail"]
    assert api.post("/episodes", json={**SMALL, "episode_id": "ep-stop"}, headers=AUTH).status_code == 409


def test_errors_name_the_field_and_the_limit(api):
    assert api.get("/episodes/nope").status_code == 404
    assert api.post("/episodes/nope/stop", headers=AUTH).status_code == 404
    r = api.post("/episodes", json={"scenario": {"n_uavs": 0}}, headers=AUTH)
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "scenario", "n_uavs"]
    assert "greater than or equal to 1" in r.json()["detail"][0]["msg"]
    r = api.post("/episodes", json={"scenario": "default", "overrides": {"duration_s": 0.013}}, headers=AUTH)
    assert r.status_code == 422 and "whole number of ticks" in r.text
    r = api.post("/episodes", json={"scenario": "no-such"}, headers=AUTH)
    assert r.status_code == 422 and "known:" in r.json()["detail"][0]["msg"]
    r = api.post("/episodes", json={"scenario": "default", "overrides": {"n_uavs": 500}}, headers=AUTH)
    assert r.status_code == 422 and "max_uavs=100" in r.json()["detail"]
    r = api.post("/episodes", json={"scenario": "default", "overrides": {"duration_s": 3600}}, headers=AUTH)
    assert r.status_code == 422 and "max_duration_s=600" in r.json()["detail"]
    r = api.post("/episodes", json={**SMALL, "episode_id": "bad/id"}, headers=AUTH)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "episode_id"]


def test_concurrency_limit_is_429(sim, client_bus, tmp_path):
    sim.tick_wall_s = 0.05
    client, mgr = make_client(client_bus, tmp_path, max_concurrent_episodes=2)
    long = {"scenario": "default", "overrides": {"n_uavs": 2, "duration_s": 30}}
    with client:
        for i in range(2):
            assert client.post("/episodes", json={**long, "episode_id": f"c{i}"}, headers=AUTH).status_code == 201
        r = client.post("/episodes", json={**long, "episode_id": "c2"}, headers=AUTH)
        assert r.status_code == 429 and "max_concurrent_episodes=2" in r.json()["detail"]
        for i in range(2):
            client.post(f"/episodes/c{i}/stop", headers=AUTH)
            wait_state(client, f"c{i}", {"stopped"})
        assert client.post("/episodes", json={**SMALL, "episode_id": "c3"}, headers=AUTH).status_code == 201
        wait_state(client, "c3", {"completed"})
    mgr.close()


def test_auth(sim, client_bus, tmp_path):
    client, mgr = make_client(client_bus, tmp_path, open_reads=False)
    with client:
        assert client.post("/episodes", json=SMALL).status_code == 401
        assert client.post("/episodes", json=SMALL, headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert client.get("/episodes").status_code == 401
        assert client.get("/episodes", headers=AUTH).status_code == 200
        assert client.get("/episodes", params={"token": TOKEN}).status_code == 200
        assert client.get("/health").status_code == 200
    mgr.close()


def test_scenarios_and_health(api, sim_bus):
    names = [s["name"] for s in api.get("/scenarios").json()]
    assert "default" in names and "paper-m10" in names
    assert api.get("/scenarios/default").json()["n_uavs"] == 10
    assert api.get("/scenarios/nope").status_code == 404
    h = api.get("/health").json()
    assert h["gateway"]["service"] == "gateway"
    assert isinstance(h["services"], list)
    assert api.get("/docs").status_code == 200
    assert "/episodes/{episode_id}/stop" in api.get("/openapi.json").json()["paths"]


def test_scenario_defaults_file_switches_backends(sim, client_bus, tmp_path):
    defaults = tmp_path / "llm-overrides.json"
    client, mgr = make_client(client_bus, tmp_path, scenario_defaults_file=defaults)
    with client:
        assert client.post("/episodes", json={**SMALL, "episode_id": "d0"}, headers=AUTH).status_code == 201
        assert mgr.registry.scenario("d0").agents.edge.backend.value == "rule"  # no file yet: rule backends
        defaults.write_text(
            json.dumps({"agents": {"edge": {"backend": "ollama"}}, "haps": {"llm": {"backend": "ollama"}}})
        )
        assert client.post("/episodes", json={**SMALL, "episode_id": "d1"}, headers=AUTH).status_code == 201
        sc = mgr.registry.scenario("d1")
        assert sc.agents.edge.backend.value == "ollama" and sc.haps.llm.backend.value == "ollama"
        assert sc.n_uavs == 3  # the request's overrides still win
        defaults.write_text("[1, 2]")
        r = client.post("/episodes", json={**SMALL, "episode_id": "d2"}, headers=AUTH)
        assert r.status_code == 500 and "must hold a mapping" in r.json()["detail"]
        for ep in ("d0", "d1"):
            wait_state(client, ep, {"completed"})
    mgr.close()
