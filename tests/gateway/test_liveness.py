"""LiveSet follows liveliness tokens of other sessions as they join and leave."""

from __future__ import annotations

import time

from skylane.bus import Bus
from skylane.gateway.liveness import LiveSet
from skylane.schemas import keys


def wait_for(pred, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return False


def test_join_and_leave(client_bus, peer_settings):
    live = LiveSet(client_bus).start()
    key = keys.alive("sim", "sim-7")
    with Bus(peer_settings, name="other") as other:
        other.declare_token(key)
        assert wait_for(lambda: key in live.snapshot()), live.snapshot()
    assert wait_for(lambda: key not in live.snapshot()), "token still listed after its session closed"
