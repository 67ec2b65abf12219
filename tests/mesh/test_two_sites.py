"""Two hosts on one machine (issue 17, "Several hosts"): the edge/cloud split of ``compose.edge.yaml`` with two
Zenoh routers (``python -m skylane.bus.router``, as in that file) in two network namespaces joined by a veth
pair (tests/mesh/netns.py). The central site runs the router, memory-store, channel, haps-meta, the sim and the
gateway; the edge site its own router, meshed with the central one over the link, and the agent host. An
episode launched through the gateway completes with the agents across the link; the link cut mid-episode
degrades it with a reason naming the lost host (its UAVs fly the sim's hold-position fallback); with the link
back the edge host rejoins and the next episode completes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
import yaml
from netns import Sites, unavailable_reason

from skylane.bus.router import CONNECT_ENV

pytestmark = pytest.mark.slow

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


@pytest.fixture
def sites(tmp_path: Path):
    reason = unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    with Sites(tmp_path / "logs") as s:
        yield s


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


def start_site(sites: Sites, site: str, services: tuple[str, ...], tmp_path: Path, router_env: dict) -> None:
    sites.spawn(site, f"router-{site}", [sys.executable, *ROUTER_CMD[1:]], router_env)
    for svc in services:
        mod = f"skylane.{svc.replace('-', '_')}"
        sites.spawn(site, svc, [sys.executable, "-m", mod], service_env(svc, tmp_path))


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


def alive_services(sites: Sites, site: str) -> set[str]:
    """Services whose health is ok and whose liveliness token is up, as ``skylane status`` in ``site`` sees them
    (the rule of compose.yaml's healthchecks: a service answers health before it declares its token)."""
    cmd = [sys.executable, "-m", "skylane.cli", "status", "--connect", "tcp/127.0.0.1:7447", "--json"]
    r = subprocess.run(["ip", "netns", "exec", sites.ns[site], *cmd], capture_output=True, text=True, timeout=60)
    try:
        rows = json.loads(r.stdout) if r.returncode == 0 else []
    except json.JSONDecodeError:
        return set()
    return {row["service"] for row in rows if row["status"] == "ok" and row["alive"]}


def wait_services(sites: Sites, want: set[str], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not want <= (live := alive_services(sites, "central")):
        for name, p in sites.procs:
            assert p.poll() is None, f"{name} exited with {p.returncode}:\n{sites.log_tail(name)}"
        assert time.monotonic() < deadline, f"live after {timeout_s} s: {sorted(live)}; missing {sorted(want - live)}"
        time.sleep(0.5)


def test_edge_and_central_sites_run_an_episode_and_survive_a_cut_link(sites: Sites, tmp_path: Path) -> None:
    # Nothing in either namespace leads anywhere else: loopback and the link's /30, no default route.
    for site in ("central", "edge"):
        assert sorted(sites.interfaces(site)) == sorted(["lo", sites.veth[site]])
        assert not [r for r in sites.routes(site) if r.startswith("default")], sites.routes(site)
    start_site(sites, "central", CENTRAL, tmp_path, {})
    start_site(sites, "edge", EDGE, tmp_path, {CONNECT_ENV: f"tcp/{sites.central_ip}:7447"})
    gw = Gateway(sites)
    t0 = time.monotonic()
    wait_services(sites, {*CENTRAL, *EDGE}, timeout_s=150)  # uav-agent's token crossed the link
    print(f"both sites up in {time.monotonic() - t0:.1f} s")

    ep = gw.launch("mesh-1", duration_s=3)
    first = gw.wait(ep, finished, 90)
    assert first["state"] == "completed", first["reason"]
    assert first["metrics"].get("degraded_reasons", []) == []

    ep = gw.launch("mesh-cut", duration_s=30)
    gw.wait(ep, lambda b: b["tick"] >= 60 or finished(b), 60)
    sites.cut()
    t_cut = time.monotonic()
    cut = gw.wait(ep, finished, 120)
    reasons = cut["metrics"].get("degraded_reasons", [])
    print("after the cut:", cut["state"], cut["reason"], json.dumps(reasons), f"{time.monotonic() - t_cut:.1f} s")
    assert cut["state"] == "completed", cut["reason"]
    assert any("agent host uav-agent-0" in r and ("lost" in r or "dropped" in r) for r in reasons), reasons
    assert any("hold-position fallback" in r for r in reasons), reasons

    sites.restore()
    wait_services(sites, {"uav-agent"}, timeout_s=60)  # the edge router dials the central one again
    ep = gw.launch("mesh-2", duration_s=3)
    again = gw.wait(ep, finished, 90)
    assert again["state"] == "completed", again["reason"]
    assert again["metrics"].get("degraded_reasons", []) == [], again["metrics"].get("degraded_reasons")
