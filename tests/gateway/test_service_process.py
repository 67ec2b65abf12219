"""The gateway as its own process: liveliness, health over the bus, SIGTERM, restart recovery."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
from gw_helpers import free_port

from skylane.schemas import HealthQuery, HealthReport, keys

TOKEN = "p" * 32


def spawn_gateway(
    router: str, tmp_path: Path, port: int, instance: str = "gw-test", web_port: int = 0, grpc_port: int = 0
) -> subprocess.Popen:
    env = {
        **os.environ,
        "SKYLANE_INSTANCE": instance,
        "SKYLANE_BUS_MODE": "peer",
        "SKYLANE_BUS_CONNECT": json.dumps([router]),
        "SKYLANE_GATEWAY_PORT": str(port),
        "SKYLANE_GATEWAY_AUTH_TOKEN": TOKEN,
        "SKYLANE_GATEWAY_RUNS_DIR": str(tmp_path / "runs"),
        "SKYLANE_GATEWAY_REGISTRY_PATH": str(tmp_path / "registry.sqlite3"),
        "SKYLANE_GATEWAY_RERUN_GRPC_PORT": str(grpc_port or free_port()),
        "SKYLANE_GATEWAY_RERUN_WEB_PORT": str(web_port or free_port()),
        "SKYLANE_GATEWAY_SIM_TIMEOUT_S": "1.0",
    }
    log = open(tmp_path / f"{instance}.log", "ab")  # noqa: SIM115 - the child owns it
    return subprocess.Popen([sys.executable, "-m", "skylane.gateway"], env=env, stdout=log, stderr=subprocess.STDOUT)


def wait_live(bus, instance: str, proc: subprocess.Popen, tmp_path: Path, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError((tmp_path / f"{instance}.log").read_text()[-3000:])
        if keys.alive("gateway", instance) in bus.alive(keys.alive_all("gateway"), timeout_s=0.5):
            return
        time.sleep(0.1)
    raise AssertionError("gateway never declared its liveliness token")


def stop(proc: subprocess.Popen) -> float:
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    proc.wait(10)
    return time.monotonic() - t0


@pytest.fixture
def gateway_proc(router_endpoint, client_bus, tmp_path):
    port = free_port()
    proc = spawn_gateway(router_endpoint, tmp_path, port)
    try:
        wait_live(client_bus, "gw-test", proc, tmp_path)
        yield proc, f"http://127.0.0.1:{port}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_health_over_bus_and_http_then_sigterm(gateway_proc, client_bus, sim):
    proc, url = gateway_proc
    sim.tick_wall_s = 0.05
    rep = client_bus.request(keys.health("gateway", "gw-test"), HealthQuery(), HealthReport, 3.0)
    assert rep.detail["url"] == url and rep.detail["token_generated"] is False
    h = httpx.get(f"{url}/health", timeout=10).json()
    assert h["gateway"]["instance"] == "gw-test"
    assert any(s["service"] == "gateway" for s in h["services"])
    r = httpx.post(
        f"{url}/episodes",
        json={"scenario": "default", "overrides": {"n_uavs": 2, "duration_s": 30}, "episode_id": "long"},
        headers={"Authorization": f"Bearer {TOKEN}"},
        timeout=10,
    )
    assert r.status_code == 201, r.text
    # A client holding a server-sent-event stream open must not delay the stop past the 2 s budget.
    events: list[str] = []

    def follow() -> None:
        try:
            with httpx.stream("GET", f"{url}/episodes/long/events", timeout=30) as resp:
                for line in resp.iter_lines():
                    events.append(line)
        except httpx.HTTPError:
            pass

    t = threading.Thread(target=follow, daemon=True)
    t.start()
    deadline = time.monotonic() + 10
    while not any(e.startswith("data:") for e in events):
        assert time.monotonic() < deadline, "no server-sent event arrived"
        time.sleep(0.05)
    assert stop(proc) < 2.5
    assert proc.returncode == 0, "the stop overran its budget (exit 3) or failed"
    t.join(5)


def test_restart_marks_orphans_interrupted_and_reattaches(router_endpoint, client_bus, sim, tmp_path):
    sim.tick_wall_s = 0.05
    auth = {"Authorization": f"Bearer {TOKEN}"}
    long = {"scenario": "default", "overrides": {"n_uavs": 2, "duration_s": 60}}
    port = free_port()
    proc = spawn_gateway(router_endpoint, tmp_path, port)
    try:
        wait_live(client_bus, "gw-test", proc, tmp_path)
        url = f"http://127.0.0.1:{port}"
        for ep in ("kept", "orphan"):
            assert httpx.post(f"{url}/episodes", json={**long, "episode_id": ep}, headers=auth).status_code == 201
        proc.kill()  # dies without a clean stop
        proc.wait()
        # The sim forgets 'orphan' (as a restarted sim would) and goes on running 'kept'.
        sim.runs["orphan"].stop.set()
        sim.runs["orphan"].thread.join(5)
        del sim.runs["orphan"]
        proc = spawn_gateway(router_endpoint, tmp_path, port, instance="gw-test2")
        wait_live(client_bus, "gw-test2", proc, tmp_path)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            orphan = httpx.get(f"{url}/episodes/orphan").json()
            if orphan["state"] == "interrupted":
                break
            time.sleep(0.1)
        assert orphan["state"] == "interrupted" and "does not know the episode" in orphan["reason"]
        assert httpx.get(f"{url}/episodes/kept").json()["state"] == "running"
        assert httpx.post(f"{url}/episodes/kept/stop", headers=auth).status_code == 200
        deadline = time.monotonic() + 10
        while httpx.get(f"{url}/episodes/kept").json()["state"] != "stopped":
            assert time.monotonic() < deadline, "re-attached episode never reported its stop"
            time.sleep(0.1)
    finally:
        if proc.poll() is None:
            stop(proc)
