"""Access control between meshed routers (issue 18, item 7), on the two-namespace harness of tests/mesh.

The shipped mesh configs (docs/deploy/zenoh-mesh-central.json, zenoh-mesh-edge.json): the routers of the two
sites authenticate each other with mutual TLS (each presents a certificate of the deployment's CA; each one's
access control names the other by its certificate's common name), the edge router also with a user and
password; each site's services are clients of their own router over its loopback with their role's user and
password (docs/deploy/zenoh-mesh-service.json). The central router grants the edge site only what agent hosts
and observers do. Certificates are made here with openssl; no key is committed.

Checked: the split stack completes an episode across the link; from the edge site an observer's and an agent
host's credentials can neither publish an episode's status nor start an episode at the central sim (the
central gateway-role subscriber sees the sim's statuses of that episode and none of the forged ones, no sim
starts it); an edge router without access control (misconfigured or taken over, but holding the edge
certificate and password) gets neither past the central router; an edge router whose certificate the
deployment's CA did not sign does not join the mesh."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mesh_helpers import CENTRAL, EDGE, Gateway, finished, service_env, wait_alive
from netns import Sites

from skylane.schemas import keys

pytestmark = pytest.mark.slow

DEPLOY = Path(__file__).parents[2] / "docs" / "deploy"
PROBE = str(Path(__file__).with_name("probe.py"))
MESH_PORT = 7448  # the central router's mutual-TLS listener for other sites' routers


def _openssl(cwd: Path, *args: str) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def make_pki(d: Path, central_ip: str) -> None:
    """CA + central-router (the link address in its SAN) + edge-router; a second CA and an edge-router of it."""
    d.mkdir(parents=True)
    for ca in ("ca", "rogue-ca"):
        _openssl(d, "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{ca}.key", "-out", f"{ca}.pem",
                 "-days", "1", "-subj", f"/CN=skylane-test-{ca}")  # fmt: skip
    (d / "central.ext").write_text(f"subjectAltName=IP:{central_ip},DNS:central-router\n")
    (d / "edge.ext").write_text("subjectAltName=DNS:edge-router\n")
    for name, ca, ext in (("central-router", "ca", "central"), ("edge-router", "ca", "edge"),
                          ("rogue-edge-router", "rogue-ca", "edge")):  # fmt: skip
        cn = name.removeprefix("rogue-")
        _openssl(d, "req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}.key", "-out", f"{name}.csr",
                 "-subj", f"/CN={cn}")  # fmt: skip
        _openssl(d, "x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key",
                 "-CAcreateserial", "-out", f"{name}.pem", "-days", "1", "-extfile", f"{ext}.ext")  # fmt: skip


def users(path: Path, names: tuple[str, ...]) -> Path:
    path.write_text("".join(f"{u}:{u}-pw\n" for u in names))
    return path


def central_config(tmp: Path, pki: Path, central_ip: str) -> Path:
    cfg = json.loads((DEPLOY / "zenoh-mesh-central.json").read_text())
    cfg["listen"]["endpoints"] = ["tcp/127.0.0.1:7447", f"tls/{central_ip}:{MESH_PORT}"]
    roles = ("sim", "channel", "haps-meta", "memory-store", "gateway", "observer", "edge-router")
    cfg["transport"]["auth"]["usrpwd"].update(password="central-router-pw", dictionary_file=str(users(
        tmp / "central-users.txt", roles)))  # fmt: skip
    tls = cfg["transport"]["link"]["tls"]
    tls.update(root_ca_certificate=str(pki / "ca.pem"), listen_private_key=str(pki / "central-router.key"),
               listen_certificate=str(pki / "central-router.pem"))  # fmt: skip
    path = tmp / "router-central.json"
    path.write_text(json.dumps(cfg))
    return path


def edge_config(tmp: Path, pki: Path, central_ip: str, *, cert: str = "edge-router", acl: bool = True) -> Path:
    cfg = json.loads((DEPLOY / "zenoh-mesh-edge.json").read_text())
    cfg["listen"]["endpoints"] = ["tcp/127.0.0.1:7447"]
    cfg["connect"]["endpoints"] = [f"tls/{central_ip}:{MESH_PORT}"]
    cfg["transport"]["auth"]["usrpwd"].update(password="edge-router-pw", dictionary_file=str(users(
        tmp / "edge-users.txt", ("uav-agent", "observer"))))  # fmt: skip
    tls = cfg["transport"]["link"]["tls"]
    tls.update(root_ca_certificate=str(pki / "ca.pem"), connect_private_key=str(pki / f"{cert}.key"),
               connect_certificate=str(pki / f"{cert}.pem"))  # fmt: skip
    if not acl:  # taken over: access control off (its clients may send anything)
        cfg["access_control"]["enabled"] = False
    path = tmp / f"router-edge-{cert}-{'acl' if acl else 'open'}.json"
    path.write_text(json.dumps(cfg))
    return path


def client_config(tmp: Path, user: str | None) -> Path:
    cfg = json.loads((DEPLOY / "zenoh-mesh-service.json").read_text())
    if user is None:
        del cfg["transport"]["auth"]
    else:
        cfg["transport"]["auth"]["usrpwd"] = {"user": user, "password": f"{user}-pw"}
    path = tmp / f"client-{user}.json"
    path.write_text(json.dumps(cfg))
    return path


def probe(sites: Sites, site: str, cfg: Path, *args: str) -> dict:
    r = subprocess.run(["ip", "netns", "exec", sites.ns[site], sys.executable, PROBE, str(cfg), *args],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"probe {args} printed nothing (rc {r.returncode}): {r.stderr[-1500:]}"
    return json.loads(lines[-1])


def alive(sites: Sites, site: str, cfg: Path, *, must_open: bool = False) -> set[str]:
    """The services whose tokens a client of ``site``'s router sees (none while that router is not up yet)."""
    out = probe(sites, site, cfg, "alive")
    assert not must_open or "alive" in out, out
    return {keys.parse_alive(k)[0] for k in out.get("alive", [])}


def test_meshed_routers_with_mutual_tls_keep_edge_clients_from_status_and_sim_control(
    sites: Sites, tmp_path: Path
) -> None:
    if shutil.which("openssl") is None:
        pytest.fail("openssl is needed to make the test certificates (apt-get install -y openssl)")
    pki = tmp_path / "pki"
    make_pki(pki, sites.central_ip)
    router = [sys.executable, "-m", "skylane.bus.router", "--config"]
    sites.spawn("central", "router-central", [*router, str(central_config(tmp_path, pki, sites.central_ip))], {})
    sites.spawn("edge", "router-edge", [*router, str(edge_config(tmp_path, pki, sites.central_ip))], {})
    for site, services in (("central", CENTRAL), ("edge", EDGE)):
        for svc in services:
            env = {**service_env(svc, tmp_path), "SKYLANE_BUS_CONFIG_FILE": str(client_config(tmp_path, svc))}
            sites.spawn(site, svc, [sys.executable, "-m", f"skylane.{svc.replace('-', '_')}"], env)
    observer_c = client_config(tmp_path, "observer")
    gw = Gateway(sites)
    wait_alive(sites, lambda: alive(sites, "central", observer_c), {*CENTRAL, *EDGE}, 150)

    # 1. the split stack works through both routers' access control
    ep = gw.launch("acl-mesh-1", duration_s=3)
    first = gw.wait(ep, finished, 90)
    assert first["state"] == "completed", first["reason"]

    runs = tmp_path / "runs"

    def attack(attacker: Path, victim: str) -> None:
        """From the edge: forge a 'completed' status of a running episode and start one; at the central site
        the gateway-role subscriber sees the sim's statuses and none of the forged ones; no sim starts it."""
        watch = subprocess.Popen(
            ["ip", "netns", "exec", sites.ns["central"], sys.executable, PROBE,
             str(client_config(tmp_path, "gateway")), "subscribe", victim, "12"],
            stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            gw.launch(victim, duration_s=10)
            assert probe(sites, "edge", attacker, "forge", victim) == {"forged": 10}
            started = probe(sites, "edge", attacker, "start", f"{victim}-forged")
            out, _ = watch.communicate(timeout=60)
        finally:
            if watch.poll() is None:
                watch.kill()
        seen = [json.loads(ln) for ln in out.splitlines() if ln.startswith('{"state"')]
        assert seen and all(s["reason"] != "forged" for s in seen), seen  # the sim's statuses did arrive
        assert started["start"] in ("NoResponder", "RequestTimeout"), started
        assert not (runs / f"{victim}-forged").exists()
        gw.wait(victim, finished, 90)

    # the probes catch what they look for: the sim's own credentials, at the central site, can forge a status
    # (which the gateway then checks with the sim) and the gateway's can start an episode
    watch = subprocess.Popen(
        ["ip", "netns", "exec", sites.ns["central"], sys.executable, PROBE,
         str(client_config(tmp_path, "gateway")), "subscribe", "acl-control", "8"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    time.sleep(3)
    assert probe(sites, "central", client_config(tmp_path, "sim"), "forge", "acl-control") == {"forged": 10}
    out, _ = watch.communicate(timeout=60)
    assert '"reason": "forged"' in out, out
    assert probe(sites, "central", client_config(tmp_path, "gateway"), "start", "acl-control") == {"start": "accepted"}

    # 2. edge clients with an observer's and an agent host's rights
    for role in ("observer", "uav-agent"):
        attack(client_config(tmp_path, role), f"acl-{role}")

    # 3. the edge router taken over (access control off, holding the edge certificate and password): the central
    # router still grants the edge site only agent-host and observer rights
    sites.stop("router-edge")
    open_cfg = edge_config(tmp_path, pki, sites.central_ip, acl=False)
    sites.spawn("edge", "router-edge-open", [*router, str(open_cfg)], {})
    observer_e = client_config(tmp_path, "observer")
    wait_alive(sites, lambda: alive(sites, "edge", observer_e), {*CENTRAL}, 60)  # meshed again
    attack(observer_e, "acl-open-edge")

    # 4. an edge router whose certificate another CA signed: the central router refuses the link
    sites.stop("router-edge-open")
    rogue_cfg = edge_config(tmp_path, pki, sites.central_ip, cert="rogue-edge-router", acl=False)
    sites.spawn("edge", "router-edge-rogue", [*router, str(rogue_cfg)], {})
    wait_alive(sites, lambda: alive(sites, "edge", observer_e), {"uav-agent"}, 60)  # the edge's own host rejoined
    time.sleep(8)  # the edge router retries its connect every 1-4 s
    assert alive(sites, "edge", observer_e, must_open=True) & set(CENTRAL) == set()
    assert "uav-agent" not in alive(sites, "central", observer_c, must_open=True)
