"""Two hosts on one machine (issue 17, "Several hosts"): the edge/cloud split of ``compose.edge.yaml`` with two
Zenoh routers (``python -m skylane.bus.router``, as in that file) in two network namespaces joined by a veth
pair (tests/mesh/netns.py). The central site runs the router, memory-store, channel, haps-meta, the sim and the
gateway; the edge site its own router, meshed with the central one over the link, and the agent host. An
episode launched through the gateway completes with the agents across the link; the link cut mid-episode
degrades it with a reason naming the lost host (its UAVs fly the sim's hold-position fallback); with the link
back the edge host rejoins and the next episode completes."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mesh_helpers import CENTRAL, EDGE, ROUTER_CMD, Gateway, finished, service_env, wait_alive
from netns import Sites

from skylane.bus.router import CONNECT_ENV

pytestmark = pytest.mark.slow


def start_site(sites: Sites, site: str, services: tuple[str, ...], tmp_path: Path, router_env: dict) -> None:
    sites.spawn(site, f"router-{site}", [sys.executable, *ROUTER_CMD[1:]], router_env)
    for svc in services:
        mod = f"skylane.{svc.replace('-', '_')}"
        sites.spawn(site, svc, [sys.executable, "-m", mod], service_env(svc, tmp_path))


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
    wait_alive(sites, lambda: alive_services(sites, "central"), want, timeout_s)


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
