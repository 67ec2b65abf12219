"""One service's death is never an outage (issue 18, fault 1): the whole stack as processes under the
launcher's supervision (what ``skylane up`` runs), episodes launched through the gateway's REST API, and
kill -9 of each service in turn mid-episode. Each row of docs/reliability.md's table is checked: what the
running episode did, that the service came back, and that the next episode completes."""

from __future__ import annotations

import os
import signal
import socket
import threading
import time
from pathlib import Path

import httpx
import pytest

from skylane.launcher import SERVICES, Launcher, RestartPolicy
from skylane.schemas import keys

pytestmark = pytest.mark.slow

TOKEN = "s" * 32
AUTH = {"Authorization": f"Bearer {TOKEN}"}
RUN = {"n_uavs": 4, "agents": {"decision_deadline_s": 2.0, "llm_decision_deadline_s": 5.0}}


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Api:
    def __init__(self, url: str) -> None:
        self.client = httpx.Client(base_url=url, timeout=5)

    def get(self, ep: str) -> dict | None:
        try:
            r = self.client.get(f"/episodes/{ep}")
        except httpx.TransportError:  # the gateway itself is down
            return None
        return r.json() if r.status_code == 200 else None

    def launch(self, ep: str, duration_s: float, timeout_s: float = 60) -> None:
        deadline = time.monotonic() + timeout_s
        while True:  # right after a restart the gateway (or the sim behind it) may not answer yet
            try:
                r = self.client.post(
                    "/episodes",
                    json={"scenario": "default", "overrides": {**RUN, "duration_s": duration_s}, "episode_id": ep},
                    headers=AUTH,
                )
                if r.status_code == 201:
                    return
            except httpx.TransportError:
                pass
            assert time.monotonic() < deadline, f"could not launch {ep}"
            time.sleep(0.5)

    def wait(self, ep: str, pred, timeout_s: float) -> dict:
        deadline = time.monotonic() + timeout_s
        body = None
        while time.monotonic() < deadline:
            body = self.get(ep)
            if body is not None and pred(body):
                return body
            time.sleep(0.05)
        raise AssertionError(f"{ep}: not reached within {timeout_s} s; last {body}")


def _finished(b: dict) -> bool:
    return b["state"] not in ("queued", "running")


def test_kill_9_of_each_service_under_supervision(router_endpoint: str, tmp_path: Path) -> None:
    port = _port()
    launcher = Launcher(
        services=SERVICES,
        router_endpoint=router_endpoint,
        log_dir=tmp_path / "logs",
        data_dir=tmp_path / "data",
        restart=RestartPolicy(initial_s=0.5),
        env={
            "SKYLANE_SIM_RUNS_DIR": str(tmp_path / "runs"),
            "SKYLANE_GATEWAY_RUNS_DIR": str(tmp_path / "runs"),
            "SKYLANE_GATEWAY_REGISTRY_PATH": str(tmp_path / "registry.sqlite3"),
            "SKYLANE_GATEWAY_PORT": str(port),
            "SKYLANE_GATEWAY_AUTH_TOKEN": TOKEN,
            "SKYLANE_GATEWAY_RECORD": "false",
            "SKYLANE_GATEWAY_RERUN_WEB_PORT": str(_port()),
            "SKYLANE_LOG_LEVEL": "WARNING",
        },
    )
    launcher.start(ready_timeout_s=120)
    api = Api(f"http://127.0.0.1:{port}")
    seen: dict[str, dict] = {}
    try:
        launcher.start_supervisor(period_s=0.2)
        for svc in ("haps-meta", "memory-store", "uav-agent", "channel", "gateway", "sim"):
            ep = f"kill-{svc}"
            api.launch(ep, duration_s=40)
            api.wait(ep, lambda b: b["tick"] >= 40, 60)
            victim = next(c for c in launcher.children if c.service == svc)
            back = threading.Event()
            key = keys.alive(svc, victim.instance)
            launcher.bus.watch_liveliness(key, on_join=lambda _k, e=back: e.set(), history=False)
            t0 = time.monotonic()
            os.kill(victim.proc.pid, signal.SIGKILL)
            body = api.wait(ep, _finished, 120)
            seen[svc] = {"state": body["state"], "reason": body["reason"], "after_s": time.monotonic() - t0}
            seen[svc]["degraded_reasons"] = body["metrics"].get("degraded_reasons", [])
            assert back.wait(60), f"{svc} was not restarted"
            api.launch(f"after-{svc}", duration_s=3)
            nxt = api.wait(f"after-{svc}", _finished, 120)
            assert nxt["state"] == "completed", (svc, nxt["reason"])
            seen[svc]["next"] = nxt["state"]
            print(svc, seen[svc])
    finally:
        launcher.stop()
        api.client.close()

    def reasons(svc: str) -> str:
        return "\n".join(seen[svc]["degraded_reasons"])

    # haps-meta: the episode goes on, degraded, Idle in place of the missing directives (counted)
    assert seen["haps-meta"]["state"] == "completed" and "haps-meta did not answer" in reasons("haps-meta")
    # memory-store: goes on, degraded, decisions without memories (counted)
    assert seen["memory-store"]["state"] == "completed" and "memory-store" in reasons("memory-store")
    # uav-agent (the only host): its UAVs hold until the restarted host takes them, degraded
    assert seen["uav-agent"]["state"] == "completed"
    assert "agent host uav-agent-0 lost" in reasons("uav-agent") and "hold-position" in reasons("uav-agent")
    # channel: the episode's radio state is gone with it: ends, naming it
    assert seen["channel"]["state"] == "failed" and seen["channel"]["reason"].startswith("channel lost")
    # gateway: the episode went on; the restarted gateway learns its end from the sim
    assert seen["gateway"]["state"] == "completed"
    # sim: failed "sim lost" within 5 s
    assert seen["sim"]["state"] == "failed" and seen["sim"]["reason"].startswith("sim lost")
    assert seen["sim"]["after_s"] < 5.0
