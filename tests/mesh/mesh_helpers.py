"""What the meshed-router tests share: the services' settings, the gateway's REST API called from inside the
central namespace, the wait for services."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import yaml
from netns import Sites

TOKEN = "m" * 32
AUTH = {"Authorization": f"Bearer {TOKEN}"}
RUN = {"n_uavs": 4, "agents": {"decision_deadline_s": 2.0, "llm_decision_deadline_s": 5.0}}
CENTRAL = ("memory-store", "channel", "haps-meta", "sim", "gateway")
EDGE = ("uav-agent",)
API = "http://127.0.0.1:8080"  # inside the central namespace
#: The router of each host exactly as compose.edge.yaml runs it (listening on every interface of its host).
ROUTER_CMD = yaml.safe_load((Path(__file__).parents[2] / "compose.edge.yaml").read_text())["services"]["zenohd"][
    "command"
]


def service_env(name: str, tmp_path: Path) -> dict[str, str]:
    return {
        "SKYLANE_INSTANCE": f"{name}-0",
        "SKYLANE_BUS_MODE": "client",
        "SKYLANE_BUS_CONNECT": '["tcp/127.0.0.1:7447"]',  # the site's own router
        "SKYLANE_PARENT_PID": str(os.getpid()),
        "SKYLANE_LOG_LEVEL": "WARNING",
        "SKYLANE_LOG_FORMAT": "json",
        "SKYLANE_MEMORY_STORE_DB_PATH": str(tmp_path / "memory.sqlite3"),
        "SKYLANE_SIM_RUNS_DIR": str(tmp_path / "runs"),
        # a cold agent host's first assignment took 3 s here, once over 15 s (the default) at load 12 on 2 cores
        "SKYLANE_SIM_ASSIGN_TIMEOUT_S": "60",
        "SKYLANE_GATEWAY_RUNS_DIR": str(tmp_path / "runs"),
        "SKYLANE_GATEWAY_REGISTRY_PATH": str(tmp_path / "registry.sqlite3"),
        "SKYLANE_GATEWAY_PORT": "8080",
        "SKYLANE_GATEWAY_AUTH_TOKEN": TOKEN,
        "SKYLANE_GATEWAY_RECORD": "false",
        "SKYLANE_GATEWAY_RERUN_WEB_PORT": "9090",  # the namespace's own port space: nothing else there
    }


class Gateway:
    """The REST API, called from a thread inside the central namespace."""

    def __init__(self, sites: Sites) -> None:
        self.sites = sites
        self.http = httpx.Client(base_url=API, timeout=5)

    def _call(self, method: str, path: str, **kw) -> httpx.Response | None:
        def go() -> httpx.Response | None:
            try:
                return self.http.request(method, path, **kw)
            except httpx.TransportError:
                return None

        return self.sites.call("central", go)

    def launch(self, ep: str, duration_s: float) -> str:
        body = {"scenario": "default", "overrides": {**RUN, "duration_s": duration_s}, "episode_id": ep}
        r = self._call("POST", "/episodes", json=body, headers=AUTH)
        assert r is not None and r.status_code == 201, r.text if r is not None else "gateway unreachable"
        return ep

    def wait(self, ep: str, pred, timeout_s: float) -> dict:
        deadline, body = time.monotonic() + timeout_s, None
        while time.monotonic() < deadline:
            r = self._call("GET", f"/episodes/{ep}")
            body = r.json() if r is not None and r.status_code == 200 else body
            if body is not None and pred(body):
                return body
            time.sleep(0.05)
        raise AssertionError(f"{ep}: not reached within {timeout_s} s; last {body}")


def finished(b: dict) -> bool:
    return b["state"] not in ("queued", "running")


def wait_alive(sites: Sites, alive: Callable[[], set[str]], want: set[str], timeout_s: float) -> None:
    """Until ``want`` <= ``alive()``; fails at once, with its log, when a process of the test exited."""
    deadline = time.monotonic() + timeout_s
    while not want <= (live := alive()):
        for name, p in sites.procs:
            assert p.poll() is None, f"{name} exited with {p.returncode}:\n{sites.log_tail(name)}"
        assert time.monotonic() < deadline, f"live after {timeout_s} s: {sorted(live)}; missing {sorted(want - live)}"
        time.sleep(0.5)
