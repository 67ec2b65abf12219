"""``python -m skylane.bus.router``: the project's own router as a process (compose.pyrouter.yaml runs it in the
containers where the eclipse/zenoh image cannot be had). Two client sessions that know only the router's
endpoint exchange a message through it; SIGTERM stops it cleanly."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time

from skylane.bus import Bus, BusMode, BusSettings
from skylane.schemas import EpisodeQuery


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_router_process_routes_between_clients_and_stops_on_sigterm() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "skylane.bus.router", "--listen", endpoint], stderr=subprocess.PIPE, text=True
    )
    try:
        assert proc.stderr is not None
        assert f"listening on {endpoint}" in proc.stderr.readline()
        client = BusSettings(mode=BusMode.client, connect=[endpoint], connect_timeout_s=5)
        got = threading.Event()
        with Bus(client, name="a") as a, Bus(client, name="b") as b:
            a.subscribe("skylane/test/router", EpisodeQuery, lambda m, _k: got.set() if m.episode_id == "x" else None)
            deadline = time.monotonic() + 10
            while not got.is_set() and time.monotonic() < deadline:
                b.publish("skylane/test/router", EpisodeQuery(episode_id="x"))
                got.wait(0.2)
            assert got.is_set(), "no message crossed the router"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
