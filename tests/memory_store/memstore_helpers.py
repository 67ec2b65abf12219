"""Fixtures: free loopback ports, real Zenoh sessions, a memory-store service (in-process or its own process)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from skylane.bus import Bus, BusMode, BusSettings
from skylane.launcher import stop_process
from skylane.memory_store.service import MemoryStoreService, MemoryStoreSettings

REPO = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def peer_settings(listen_port: int | None = None, connect_port: int | None = None) -> BusSettings:
    return BusSettings(
        mode=BusMode.peer,
        listen=[f"tcp/127.0.0.1:{listen_port}"] if listen_port else ["tcp/127.0.0.1:0"],
        connect=[f"tcp/127.0.0.1:{connect_port}"] if connect_port else [],
        query_timeout_s=5.0,
    )


@pytest.fixture
def port() -> int:
    return free_port()


@pytest.fixture
def client_bus(port: int):
    with Bus(peer_settings(listen_port=port), name="test-client") as bus:
        yield bus


class ServiceProcess:
    """``python -m skylane.memory_store`` as a real child process on the test's bus."""

    def __init__(self, db_path: Path, port: int, extra_env: dict[str, str] | None = None) -> None:
        self.db_path, self.port, self.extra_env = db_path, port, extra_env or {}
        self.proc: subprocess.Popen | None = None

    def start(self, client: Bus, timeout_s: float = 20.0) -> None:
        env = {
            **os.environ,
            "SKYLANE_MEMORY_STORE_DB_PATH": str(self.db_path),
            "SKYLANE_BUS_MODE": "peer",
            "SKYLANE_BUS_CONNECT": f'["tcp/127.0.0.1:{self.port}"]',
            "SKYLANE_BUS_LISTEN": '["tcp/127.0.0.1:0"]',
            "SKYLANE_INSTANCE": f"test-{self.port}",
            **self.extra_env,
        }
        self.proc = subprocess.Popen([sys.executable, "-m", "skylane.memory_store"], env=env, cwd=REPO)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if client.alive(f"skylane/alive/memory-store/test-{self.port}", timeout_s=0.5):
                return
            if self.proc.poll() is not None:
                raise RuntimeError(f"memory-store exited with {self.proc.returncode}")
            time.sleep(0.1)
        raise TimeoutError("memory-store did not come up")

    def kill9(self) -> None:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc is not None:
            stop_process(self.proc)


@pytest.fixture
def service_process(tmp_path: Path, port: int, client_bus: Bus):
    sp = ServiceProcess(tmp_path / "mem.sqlite3", port)
    sp.start(client_bus)
    yield sp
    sp.stop()


@pytest.fixture
def inproc(tmp_path: Path, port: int, client_bus: Bus):
    """The service on its own session in this process (the shared-session deployment)."""
    with Bus(peer_settings(connect_port=port), name="memory-store") as bus:
        svc = MemoryStoreService(bus, MemoryStoreSettings(db_path=tmp_path / "m.db", instance="t1"))
        svc.start()
        for _ in range(50):
            if client_bus.alive("skylane/alive/memory-store/t1"):
                break
        yield svc
        svc.stop()


def recall_at_k(exact, approx, pool: str, queries, k: int) -> float:
    """Share of the exact top-k (by observation text, unique per record) that the approximate store finds."""
    found = sum(
        len(
            {h.record.observation for h in exact.query(pool, q, k)}
            & {h.record.observation for h in approx.query(pool, q, k)}
        )
        for q in queries
    )
    return found / (k * len(queries))
