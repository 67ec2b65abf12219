"""The shipped router and service configs of docs/deploy.md (docs/deploy/zenoh-router.json, zenoh-service.json):
TLS links, user/password authentication and access control (issue 18, item 7). Certificates are made here,
at test time, with openssl; no key is committed.

Every service runs on its own client session through one router with the shipped ACL and completes an
episode; a client with the read-only ``observer`` role cannot publish an episode's status or control the sim;
a client without credentials, one over plain TCP and one that does not trust the CA cannot join."""

from __future__ import annotations

import json
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from skylane.bus import Bus, BusError, BusSettings, NoResponder, RequestTimeout
from skylane.cli.episodes import run_over_bus
from skylane.lab.stack import InProcessStack
from skylane.schemas import EpisodeStart, EpisodeState, EpisodeStatus, HealthQuery, HealthReport, keys, scenarios

DEPLOY = Path(__file__).parents[2] / "docs" / "deploy"
SERVICES = ("memory-store", "channel", "haps-meta", "uav-agent", "sim")


def _openssl(cwd: Path, *args: str) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> Path:
    """A throwaway CA and a router certificate for localhost, plus a CA nobody trusts."""
    if shutil.which("openssl") is None:
        pytest.fail("openssl is needed to make the test certificates (apt-get install -y openssl)")
    d = tmp_path_factory.mktemp("pki")
    for ca in ("ca", "other-ca"):
        _openssl(d, "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{ca}.key", "-out", f"{ca}.pem",
                 "-days", "1", "-subj", f"/CN=skylane-test-{ca}")  # fmt: skip
    (d / "san.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    for name in ("router",):
        _openssl(d, "req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}.key", "-out", f"{name}.csr",
                 "-subj", "/CN=localhost")  # fmt: skip
        _openssl(d, "x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
                 "-out", f"{name}.pem", "-days", "1", "-extfile", "san.ext")  # fmt: skip
    return d


def _router_config(pki: Path, port: int, users: Path, name: str = "router", connect: list[str] | None = None) -> str:
    cfg = json.loads((DEPLOY / "zenoh-router.json").read_text())
    cfg["listen"]["endpoints"] = [f"tls/localhost:{port}"]
    cfg["connect"]["endpoints"] = connect or []
    cfg["transport"]["auth"]["usrpwd"].update(password="router-pw", dictionary_file=str(users))
    cfg["transport"]["link"]["tls"] = {
        "root_ca_certificate": str(pki / "ca.pem"),
        "listen_private_key": str(pki / f"{name}.key"),
        "listen_certificate": str(pki / f"{name}.pem"),
    }
    return json.dumps(cfg)


def _client(pki: Path, tmp: Path, port: int, user: str | None, *, ca: str = "ca.pem", scheme: str = "tls") -> Bus:
    cfg = json.loads((DEPLOY / "zenoh-service.json").read_text())
    cfg["connect"] = {"endpoints": [f"{scheme}/localhost:{port}"], "timeout_ms": 3000, "exit_on_failure": True}
    if user is None:
        del cfg["transport"]["auth"]
    else:
        cfg["transport"]["auth"]["usrpwd"] = {"user": user, "password": f"{user}-pw"}
    cfg["transport"]["link"]["tls"]["root_ca_certificate"] = str(pki / ca)
    path = tmp / f"zenoh-{user}-{scheme}-{ca}.json"
    path.write_text(json.dumps(cfg))
    return Bus(BusSettings(config_file=path), name=f"client-{user}")


def _open_router(text: str) -> Bus:
    # the router is a Zenoh session too (no zenohd needed locally): the bus opens it from the config text
    cfg = Path(_open_router.dir) / f"router-{time.monotonic_ns()}.json"  # type: ignore[attr-defined]
    cfg.write_text(text)
    return Bus(BusSettings(config_file=cfg), name="acl-router")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_shipped_acl_runs_an_episode_and_keeps_an_observer_out(pki: Path, tmp_path: Path) -> None:
    users = tmp_path / "users.txt"
    users.write_text("".join(f"{u}:{u}-pw\n" for u in (*SERVICES, "gateway", "observer")))
    port = _free_port()
    _open_router.dir = tmp_path  # type: ignore[attr-defined]
    router = _open_router(_router_config(pki, port, users))
    buses: list[Bus] = []
    stacks: list[InProcessStack] = []
    try:
        over = {
            "memory-store": {"db_path": tmp_path / "memory.sqlite3"},
            "sim": {"runs_dir": tmp_path / "runs", "runs_dir_from_request": False},
        }
        for svc in SERVICES:  # every service its own authenticated client of the router
            bus = _client(pki, tmp_path, port, svc)
            buses.append(bus)
            st = InProcessStack(services=(svc,), bus=bus, settings_overrides={svc: over.get(svc, {})})
            st.start()
            stacks.append(st)
        gw = _client(pki, tmp_path, port, "gateway")
        observer = _client(pki, tmp_path, port, "observer")
        buses += [gw, observer]
        time.sleep(1.0)
        sc = scenarios.load("default").model_copy(update={"n_uavs": 3, "duration_s": 2.0})
        seen_by_observer: list[EpisodeStatus] = []
        observer.subscribe(keys.status("acl-1"), EpisodeStatus, lambda s, _k: seen_by_observer.append(s))
        st = run_over_bus(gw, EpisodeStart(episode_id="acl-1", scenario=sc), progress=False)
        assert st.state is EpisodeState.completed, st.reason
        assert (tmp_path / "runs" / "acl-1" / "metrics.json").is_file()
        deadline = time.monotonic() + 10.0  # the observer's copy of the final status may follow the gateway's
        while not (seen_by_observer and seen_by_observer[-1].state is EpisodeState.completed):
            assert time.monotonic() < deadline, f"the observer saw {[s.state.value for s in seen_by_observer]}"
            time.sleep(0.05)

        # the observer may read health ...
        rep = observer.request(keys.health("sim", "sim-inproc"), HealthQuery(), HealthReport, 5.0)
        assert rep.service == "sim"
        # ... but not forge an episode's status (the gateway-role subscriber never sees it) ...
        forged: list[EpisodeStatus] = []
        gw.subscribe(keys.status("acl-2"), EpisodeStatus, lambda s, _k: forged.append(s))
        time.sleep(0.3)
        observer.publish(keys.status("acl-2"), EpisodeStatus(episode_id="acl-2", state=EpisodeState.completed))
        time.sleep(1.0)
        assert forged == []
        # ... nor start an episode
        sim = stacks[-1]["sim"]
        with pytest.raises((NoResponder, RequestTimeout)):
            observer.request(keys.ctl("start"), EpisodeStart(episode_id="acl-2", scenario=sc), EpisodeStatus, 3.0)
        assert "acl-2" not in sim.runners and "acl-2" not in sim.results
        # nobody joins without credentials, over plain TCP, or without trusting the CA
        for user, kw in ((None, {}), ("observer", {"scheme": "tcp"}), ("observer", {"ca": "other-ca.pem"})):
            with pytest.raises(BusError):
                _client(pki, tmp_path, port, user, **kw).close()
    finally:
        for st in reversed(stacks):
            st.stop()
        for b in buses:
            b.close()
        router.close()
