"""Helpers of the fault suite: scenarios with overrides, an episode run over the bus in a thread."""

from __future__ import annotations

import sys
import threading
from pathlib import Path

from skylane.bus import Bus
from skylane.cli.episodes import run_over_bus
from skylane.schemas import EpisodeStart, EpisodeStatus, ScenarioConfig, keys, scenarios


def scenario(name: str = "default", **overrides) -> ScenarioConfig:
    """A shipped scenario with nested overrides merged."""
    data = scenarios.load(name).model_dump()
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return ScenarioConfig.model_validate(data)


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
