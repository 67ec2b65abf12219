"""End to end: the real stack (launcher: every service as its own process) driven through the REST API."""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import pytest
import rerun as rr
from gw_helpers import free_port

from skylane.launcher import Launcher

TOKEN = "e" * 32


@pytest.mark.slow
def test_episode_through_the_real_stack(tmp_path: Path):
    port = free_port()
    env = {
        "SKYLANE_GATEWAY_PORT": str(port),
        "SKYLANE_GATEWAY_AUTH_TOKEN": TOKEN,
        "SKYLANE_GATEWAY_REGISTRY_PATH": str(tmp_path / "registry.sqlite3"),
        "SKYLANE_GATEWAY_RERUN_GRPC_PORT": str(free_port()),
        "SKYLANE_GATEWAY_RERUN_WEB_PORT": str(free_port()),
        "SKYLANE_GATEWAY_SIM_TIMEOUT_S": "10",
    }
    url = f"http://127.0.0.1:{port}"
    # runs_dir: where the sim writes and the gateway reads (the start request names only the episode)
    launcher = Launcher(
        router_endpoint=f"tcp/127.0.0.1:{free_port()}", log_dir=tmp_path / "logs", runs_dir=tmp_path / "runs", env=env
    )
    with launcher:
        want = {"sim", "channel", "uav-agent", "haps-meta", "memory-store", "gateway"}
        deadline = time.monotonic() + 20  # the gateway's session may still be joining the others
        while True:
            health = httpx.get(f"{url}/health", timeout=10).json()
            if want <= {s["service"] for s in health["services"] if s["health"]}:
                break
            assert time.monotonic() < deadline, health
            time.sleep(0.5)
        r = httpx.post(
            f"{url}/episodes",
            json={
                "scenario": "default",
                # greedy handover: the test is about the gateway, not the DDQN checkpoint
                "overrides": {"n_uavs": 3, "duration_s": 2, "agents": {"tele_selector": "greedy"}},
                "episode_id": "e2e",
            },
            headers={"Authorization": f"Bearer {TOKEN}"},
            timeout=30,
        )
        assert r.status_code == 201, r.text
        deadline = time.monotonic() + 120
        while (body := httpx.get(f"{url}/episodes/e2e").json())["state"] in ("queued", "running"):
            assert time.monotonic() < deadline, body
            time.sleep(0.2)
        assert body["state"] == "completed", body
        assert body["tick"] == body["total_ticks"] == 40
        metrics = httpx.get(f"{url}/episodes/e2e/metrics").json()
        assert metrics["final"], metrics
        csv_lines = httpx.get(f"{url}/episodes/e2e/metrics", params={"format": "csv"}).text.splitlines()
        assert len(csv_lines) > 1
        deadline = time.monotonic() + 10
        while True:
            rec = httpx.get(f"{url}/episodes/e2e/recording")
            path = tmp_path / "e2e.rrd"
            path.write_bytes(rec.content)
            try:
                reader = rr.chunk.RrdReader(str(path))
                schema = str(reader.store().schema())
                break
            except Exception:
                assert time.monotonic() < deadline
                time.sleep(0.3)
        for entity in ("/world/uavs:Points3D:positions", "/world/bs:Cylinders3D:centers", "/world/associations"):
            assert entity in schema, entity
        ticks = [
            t
            for c in reader.stream().filter(content="/world/uavs").to_chunks()
            if c.entity_path == "/world/uavs"
            for t in c.to_record_batch().column("tick").to_pylist()
        ]
        assert len(ticks) == 40
