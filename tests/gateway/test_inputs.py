"""Hostile or broken input to the REST API gets a 4xx, never a 500 (issue 18, item 6): huge numbers, a scenario
file that does not validate, a name that is a path, bodies over the limit, writes without the token (refused
before their body is read), reads of one episode with open_reads off."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from skylane.bus import Bus, BusMode, BusSettings
from skylane.gateway.api import create_app
from skylane.gateway.episodes import EpisodeManager
from skylane.gateway.registry import EpisodeRegistry
from skylane.gateway.settings import GatewaySettings
from skylane.schemas import HealthReport

TOKEN = "i" * 32
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def _health() -> HealthReport:
    return HealthReport(
        service="gateway", instance="t", version="0", uptime_s=0, pid=1, messages_in=0, messages_out=0, rejected=0,
        errors=0,
    )  # fmt: skip


@pytest.fixture
def client(tmp_path: Path):
    """The app on a lone bus session (no sim: what reaches the sim is 503, everything before it is judged here)."""
    scen = tmp_path / "scenarios"
    scen.mkdir()
    (scen / "broken.yaml").write_text("n_uavs: -3\n")
    (scen / "not-yaml.yaml").write_text("n_uavs: [1,\n")
    (scen / "mine.yaml").write_text("name: mine\nn_uavs: 2\nduration_s: 1\n")
    (tmp_path / "outside.yaml").write_text("n_uavs: 1\n")
    s = GatewaySettings(
        runs_dir=tmp_path / "runs",
        registry_path=tmp_path / "reg.sqlite3",
        auth_token=TOKEN,
        rerun_grpc_port=None,
        rerun_web_port=None,
        open_reads=False,
        scenarios_dir=scen,
        sim_timeout_s=0.5,
        max_body_bytes=64 * 1024,
    )
    bus = Bus(BusSettings(mode=BusMode.peer, listen=[], connect=[]), name="inputs")
    mgr = EpisodeManager(bus, EpisodeRegistry(s.registry_path), s)
    with TestClient(create_app(mgr, s, _health, TOKEN), raise_server_exceptions=False) as c:
        yield c
    mgr.close()
    bus.close()


def _launch(c: TestClient, scenario, overrides: dict | None = None, headers=AUTH):
    return c.post("/episodes", json={"scenario": scenario, "overrides": overrides or {}}, headers=headers)


def test_huge_numbers_are_422(client: TestClient) -> None:
    assert client.get("/episodes", params={"offset": 2**63}, headers=AUTH).status_code == 422
    assert client.get("/episodes", params={"offset": 2**63 - 1}, headers=AUTH).json() == []
    r = _launch(client, "default", {"duration_s": 1e308})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "duration_s"


def test_named_scenarios_are_names_never_paths(client: TestClient, tmp_path: Path) -> None:
    for name in ("../outside", str(tmp_path / "outside"), "/etc/passwd", "scenarios/../../outside"):
        r = _launch(client, name)
        assert r.status_code == 422 and r.json()["detail"][0]["type"] == "unknown_scenario", (name, r.text)
    # a configured directory's file is found (and the sim, absent here, is the next step: 503) ...
    assert _launch(client, "mine").status_code == 503
    # ... one that does not validate, or is not YAML, is a 422 naming the file
    for name in ("broken", "not-yaml"):
        r = _launch(client, name)
        assert r.status_code == 422, r.text
        assert r.json()["detail"][0]["type"] == "invalid_scenario" and f"{name}.yaml" in r.json()["detail"][0]["msg"]


def test_writes_without_the_token_are_refused_before_the_body_is_read(client: TestClient) -> None:
    not_json = {"content-type": "application/json"}
    r = client.post("/episodes", content=b"{not json", headers=not_json)
    assert r.status_code == 401  # not 422: the body was never parsed
    assert client.post("/episodes", content=b"x" * (4 << 20), headers=not_json).status_code == 401
    assert client.post("/episodes/x/stop", headers={"Authorization": "Bearer wrong"}).status_code == 401


def test_bodies_over_the_limit_are_413(client: TestClient) -> None:
    headers = {**AUTH, "content-type": "application/json"}
    assert client.post("/episodes", content=b" " * (64 * 1024 + 1), headers=headers).status_code == 413
    chunks = (b" " * 8192 for _ in range(20))  # no Content-Length: counted as it streams
    assert client.post("/episodes", content=chunks, headers=headers).status_code == 413
    assert client.post("/episodes", content=b"{not json", headers=headers).status_code == 422


def test_open_reads_off_covers_every_read(client: TestClient) -> None:
    for path in ("/episodes", "/episodes/x", "/episodes/x/metrics", "/episodes/x/viewer", "/scenarios"):
        assert client.get(path).status_code == 401, path
    assert client.get("/episodes/x", headers=AUTH).status_code == 404
    assert client.get("/episodes/x", params={"token": TOKEN}).status_code == 404
