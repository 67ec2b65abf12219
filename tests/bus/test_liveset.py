"""LiveSet follows liveliness tokens of other sessions as they join and leave."""

from __future__ import annotations

from skylane.bus import Bus, BusSettings, LiveSet
from skylane.schemas import keys


def test_join_and_leave(peer: Bus, router_endpoint: str) -> None:
    live = LiveSet(peer).start()
    key = keys.alive("sim", "sim-7")
    left: list[str] = []
    live.on_leave(left.append)
    with Bus(BusSettings(connect=[router_endpoint]), name="other") as other:
        other.declare_token(key)
        assert live.wait_for(lambda ks: key in ks, 5.0), live.snapshot()
    assert live.wait_for(lambda ks: key not in ks, 5.0), "token still listed after its session closed"
    assert left == [key]
