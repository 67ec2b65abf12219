"""The channel service as a real process, over real Zenoh sessions: every op, refusals, keeps running."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest

from skylane.bus import Bus, BusSettings
from skylane.bus.errors import RemoteError
from skylane.channel.model import encode_tele_actions
from skylane.schemas import (
    EpisodeAck,
    EpisodeStop,
    HapsDirective,
    HapsMetaObservation,
    HealthQuery,
    HealthReport,
    TickRequest,
    keys,
)
from skylane.schemas.channel_config import ChannelConfig
from skylane.schemas.network import ChannelInfo, ChannelReset, ChannelStepRequest, NetworkState, TeleAction
from skylane.schemas.nodes import HAPS

INSTANCE = "channel-test"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def bus() -> Iterator[Bus]:
    port = _free_port()
    env = {
        **os.environ,
        "SKYLANE_INSTANCE": INSTANCE,
        "SKYLANE_BUS_MODE": "peer",
        "SKYLANE_BUS_LISTEN": json.dumps([f"tcp/127.0.0.1:{port}"]),
        "SKYLANE_BUS_CONNECT": "[]",
        "SKYLANE_CHANNEL_MAX_EPISODES": "3",
    }
    proc = subprocess.Popen([sys.executable, "-m", "skylane.channel"], env=env, stderr=subprocess.PIPE)
    b = Bus(BusSettings(connect=[f"tcp/127.0.0.1:{port}"], query_timeout_s=5.0), name="channel-test-client")
    try:
        deadline = time.monotonic() + 20
        while not b.alive(keys.alive("channel", INSTANCE), timeout_s=0.5):
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            assert time.monotonic() < deadline, "channel service did not come up"
        yield b
        assert proc.poll() is None, "the service must survive every bad request"
    finally:
        b.close()
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _positions(m: int) -> list[tuple[float, float, float]]:
    return [(100.0 + 80.0 * i, 200.0 + 50.0 * i, 150.0 + 10.0 * i) for i in range(m)]


def _reset(bus: Bus, ep: str, m: int, **cfg) -> ChannelInfo:
    req = ChannelReset(episode_id=ep, tick=0, n_uavs=m, seed=1, config=ChannelConfig(**cfg))
    return bus.request(keys.channel(ep, "reset"), req, ChannelInfo)


def _step(bus: Bus, ep: str, tick: int, m: int, actions=None) -> NetworkState:
    kind, target = encode_tele_actions(actions, m) if actions is not None else (None, None)
    req = ChannelStepRequest(episode_id=ep, tick=tick, positions_m=_positions(m), tele_kind=kind, tele_target=target)
    return bus.request(keys.channel(ep, "step"), req, NetworkState)


def test_episode_round_trip(bus: Bus):
    info = _reset(bus, "ep-a", 7)
    assert len(info.bs_positions_m) == 4 and info.quota_per_node == 5
    st = _step(bus, "ep-a", 0, 7)
    assert int((st.serving_node == HAPS).sum()) == 5 and len(st.best_sinr_db_per_bs) == 7
    st = _step(bus, "ep-a", 1, 7, [TeleAction()] * 7)
    meta = bus.request(keys.channel("ep-a", "meta"), TickRequest(episode_id="ep-a", tick=1), HapsMetaObservation)
    assert meta.load_bps == pytest.approx(st.haps_load_bps) and len(meta.haps_users) == 5
    worst = min(meta.haps_users, key=lambda u: u.rate_bps).uav_id
    d = HapsDirective(episode_id="ep-a", tick=1, action="offload", uav_ids=[worst])
    st = bus.request(keys.channel("ep-a", "apply"), d, NetworkState)
    assert st.serving_node[worst] >= 0 and worst in st.offloaded and st.handover[worst]
    again = _step(bus, "ep-a", 1, 7, [TeleAction()] * 7)  # a retried tick is answered, not re-applied
    assert again == st
    got = bus.request(keys.channel("ep-a", "info"), TickRequest(episode_id="ep-a", tick=1), ChannelInfo)
    assert got.bs_positions_m == info.bs_positions_m


def test_episodes_are_isolated_and_end(bus: Bus):
    _reset(bus, "ep-b", 4)
    _reset(bus, "ep-c", 10)
    assert int((_step(bus, "ep-b", 0, 4).serving_node == HAPS).sum()) == 4
    assert len(_step(bus, "ep-c", 0, 10).serving_node) == 10
    ack = bus.request(keys.channel("ep-b", "end"), EpisodeStop(episode_id="ep-b"), EpisodeAck)
    assert ack.accepted
    with pytest.raises(RemoteError, match="unknown episode"):
        _step(bus, "ep-b", 1, 4)
    assert len(_step(bus, "ep-c", 1, 10).serving_node) == 10
    again = bus.request(keys.channel("ep-b", "end"), EpisodeStop(episode_id="ep-b"), EpisodeAck)
    assert not again.accepted


@pytest.mark.parametrize(
    ("send", "code", "text"),
    [
        (lambda b: _step(b, "ep-none", 0, 3), "bad_request", "unknown episode"),
        (lambda b: _step(b, "ep-d", 0, 5), "bad_request", "positions_m has 5 UAVs"),
        (
            lambda b: _step(b, "ep-d", 0, 3, [TeleAction(kind="handover", target_bs=9)] * 3),
            "bad_request",
            "BS ids are 0..3",
        ),
        (
            lambda b: b.request(
                keys.channel("ep-d", "step"),
                ChannelStepRequest(episode_id="ep-d", tick=0, positions_m=[(0, 0, 150), (10, 10, 5000), (1, 1, 1)]),
                NetworkState,
            ),
            "bad_request",
            "outside the airspace",
        ),
        (
            lambda b: b.request(
                keys.channel("ep-d", "meta"), TickRequest(episode_id="ep-d", tick=4), HapsMetaObservation
            ),
            "bad_request",
            "no tick has been stepped",
        ),
        (
            lambda b: b.request(keys.channel("ep-x", "info"), TickRequest(episode_id="ep-d", tick=0), ChannelInfo),
            "bad_request",
            "sent on the key of episode",
        ),
    ],
)
def test_bad_requests_get_clear_errors(bus: Bus, send, code, text):
    _reset(bus, "ep-d", 3)
    with pytest.raises(RemoteError) as err:
        send(bus)
    assert err.value.code == code and text in err.value.detail


def test_nan_payload_is_rejected_and_counted(bus: Bus):
    _reset(bus, "ep-e", 2)
    raw = json.dumps({"episode_id": "ep-e", "tick": 0, "positions_m": [[1.0, 2.0, "NaN"], [0, 0, 100]]}).replace(
        '"NaN"', "NaN"
    )
    replies = bus._session.get(keys.channel("ep-e", "step"), payload=raw.encode(), timeout=5.0)
    errs = [r.err.payload.to_bytes().decode() for r in replies if r.err is not None]
    assert errs and "invalid_request" in errs[0]
    assert _step(bus, "ep-e", 0, 2).tick == 0  # still serving


def test_health_reports_episodes_and_refusals(bus: Bus):
    rep = bus.request(keys.health("channel", INSTANCE), HealthQuery(), HealthReport)
    assert rep.detail["episodes"] <= 3  # SKYLANE_CHANNEL_MAX_EPISODES
    assert rep.detail["refused"].get("step", 0) >= 3 and rep.detail["served"]["reset"] >= 1
    assert rep.rejected >= 1 and rep.detail["evicted"] >= 1
