"""Helpers of the fault suite: scenarios with overrides, an episode run over the bus in a thread."""

from __future__ import annotations

import socket
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx

from skylane.bus import Bus
from skylane.cli.episodes import run_over_bus
from skylane.launcher import SERVICES, Launcher, RestartPolicy
from skylane.schemas import EpisodeStart, EpisodeStatus, ScenarioConfig, keys, scenarios
from skylane.schemas.overrides import merge


def scenario(name: str = "default", **overrides) -> ScenarioConfig:
    """A shipped scenario with nested overrides merged (:func:`skylane.schemas.overrides.merge`)."""
    return ScenarioConfig.model_validate(merge(scenarios.load(name).model_dump(), overrides))


#: The gateway token of the fault suite's in-process gateways.
TOKEN = "f" * 32


def gateway_settings(tmp_path: Path) -> dict:
    """A gateway on a free port, without live viewers, its registry and runs in tmp_path."""
    return {
        "port": 0,
        "runs_dir": tmp_path / "runs",
        "registry_path": tmp_path / "registry.sqlite3",
        "rerun_grpc_port": None,
        "rerun_web_port": None,
        "auth_token": TOKEN,
    }


def agent_cmd() -> list[str]:
    return [sys.executable, "-m", "skylane.uav_agent"]


class Episode:
    """An episode run over the bus in a thread: ``wait_tick(k)``, then ``result()``."""

    def __init__(self, bus: Bus, sc: ScenarioConfig, ep: str, runs: Path) -> None:
        self.ticks: list[int] = []
        self._reached = threading.Condition()
        bus.subscribe(keys.status(ep), EpisodeStatus, self._on_status)
        self._out: list[EpisodeStatus | BaseException] = []
        start = EpisodeStart(episode_id=ep, scenario=sc, runs_dir=str(runs))
        self._t = threading.Thread(target=self._run, args=(bus, start), daemon=True)
        self._t.start()

    def _run(self, bus: Bus, start: EpisodeStart) -> None:
        try:
            self._out.append(run_over_bus(bus, start, progress=False))
        except BaseException as exc:  # handed to the test
            self._out.append(exc)

    def _on_status(self, st: EpisodeStatus, _k: str) -> None:
        with self._reached:
            self.ticks.append(st.tick)
            self._reached.notify_all()

    def wait_tick(self, k: int, timeout_s: float = 60.0) -> None:
        with self._reached:
            ok = self._reached.wait_for(lambda: bool(self.ticks) and self.ticks[-1] >= k, timeout_s)
        assert ok, f"the episode never reached tick {k} (last {self.ticks[-1:]})"

    def result(self, timeout_s: float = 120.0) -> EpisodeStatus:
        self._t.join(timeout_s)
        assert not self._t.is_alive(), "the episode did not end"
        out = self._out[0]
        if isinstance(out, BaseException):
            raise out
        return out


#: The supervised stack's gateway token and the episodes it runs (deadlines short enough for a test).
STACK_TOKEN = "s" * 32
AUTH = {"Authorization": f"Bearer {STACK_TOKEN}"}
RUN = {"n_uavs": 4, "agents": {"decision_deadline_s": 2.0, "llm_decision_deadline_s": 5.0}}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Api:
    """The gateway's REST API as a test uses it: launch with retries, poll until a condition."""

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


def finished(b: dict) -> bool:
    return b["state"] not in ("queued", "running")


def launcher_env(tmp_path: Path, port: int) -> dict[str, str]:
    """The environment of a whole stack under the launcher: runs and registry in tmp_path, the API on ``port``."""
    return {
        "SKYLANE_SIM_RUNS_DIR": str(tmp_path / "runs"),
        "SKYLANE_GATEWAY_RUNS_DIR": str(tmp_path / "runs"),
        "SKYLANE_GATEWAY_REGISTRY_PATH": str(tmp_path / "registry.sqlite3"),
        "SKYLANE_GATEWAY_PORT": str(port),
        "SKYLANE_GATEWAY_AUTH_TOKEN": STACK_TOKEN,
        "SKYLANE_GATEWAY_RECORD": "false",
        "SKYLANE_GATEWAY_RERUN_WEB_PORT": str(free_port()),
        "SKYLANE_LOG_LEVEL": "WARNING",
    }


@contextmanager
def supervised_stack(router_endpoint: str, tmp_path: Path) -> Iterator[tuple[Launcher, Api]]:
    """Every service under ``Launcher`` supervision (restart backoff from 0.5 s, supervisor every 0.2 s) on
    ``router_endpoint``, the gateway on a free port; yields (launcher, its API) and always stops the stack."""
    port = free_port()
    launcher = Launcher(
        services=SERVICES,
        router_endpoint=router_endpoint,
        log_dir=tmp_path / "logs",
        data_dir=tmp_path / "data",
        restart=RestartPolicy(initial_s=0.5),
        env=launcher_env(tmp_path, port),
    )
    launcher.start(ready_timeout_s=120)
    try:
        launcher.start_supervisor(period_s=0.2)
        yield launcher, Api(f"http://127.0.0.1:{port}")
    finally:
        launcher.stop()
