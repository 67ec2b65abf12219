"""The bus between real OS processes: pub/sub, request/reply, liveliness, and malformed input."""

from __future__ import annotations

import signal
import sys
import threading
import time
from pathlib import Path

import pytest

from skylane.bus import Bus, NoResponder, RemoteError
from skylane.schemas import EpisodeAck, EpisodeQuery, EpisodeStop, HealthQuery, HealthReport, keys

CHILD = Path(__file__).with_name("echo_service.py")


@pytest.fixture
def spawn_echo(spawn_service):
    return lambda instance="echo-0": spawn_service([sys.executable, str(CHILD)], "echo", instance)


@pytest.fixture
def echo(spawn_echo, peer: Bus):
    proc = spawn_echo()
    # The router sees the token first; this peer learns of the queryables a moment later (under load,
    # after the fixture returned): wait until it can reach one, so the tests start from a known state.
    deadline = time.monotonic() + 10
    while True:
        try:
            peer.request(keys.health("echo", "echo-0"), HealthQuery(), HealthReport, 1.0)
            return proc
        except NoResponder:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def health(bus: Bus) -> HealthReport:
    return bus.request(keys.health("echo", "echo-0"), HealthQuery(), HealthReport, 2.0)


def test_request_reply_across_processes(peer: Bus, echo) -> None:
    ack = peer.request("test/echo", EpisodeQuery(episode_id="ep-7"), EpisodeAck, 2.0)
    assert (ack.episode_id, ack.accepted, ack.detail) == ("ep-7", True, "echo")


def test_errors_come_back_as_error_replies(peer: Bus, echo) -> None:
    with pytest.raises(RemoteError) as bad:
        peer.request("test/echo", EpisodeQuery(episode_id="bad"), EpisodeAck, 2.0)
    assert bad.value.code == "bad_request" and "refused on purpose" in bad.value.detail
    with pytest.raises(RemoteError) as boom:
        peer.request("test/echo", EpisodeQuery(episode_id="boom"), EpisodeAck, 2.0)
    assert boom.value.code == "internal"
    with pytest.raises(RemoteError) as wrong:
        peer.request("test/echo", EpisodeStop(episode_id="x"), EpisodeAck, 2.0)
    assert wrong.value.code == "invalid_request" and "expected schema EpisodeQuery" in wrong.value.detail
    with pytest.raises(NoResponder):
        peer.request("test/nobody-here", EpisodeQuery(episode_id="x"), EpisodeAck, 1.0)
    h = health(peer)
    assert h.errors == 1 and h.rejected == 1
    # still serving
    assert peer.request("test/echo", EpisodeQuery(episode_id="ok"), EpisodeAck, 2.0).accepted


def test_pubsub_loses_nothing_and_survives_malformed_payloads(peer: Bus, echo) -> None:
    got: list[str] = []
    done = threading.Event()
    n = 500

    def on_out(msg: EpisodeStop, _key: str) -> None:
        got.append(msg.reason)
        if len(got) == n:
            done.set()

    peer.subscribe("test/out", EpisodeStop, on_out)
    time.sleep(0.3)  # let the subscription reach the child before the burst
    pub = peer.publisher("test/in")
    for i in range(n // 2):
        pub.put(EpisodeStop(episode_id="ep", reason=str(i)))
    peer.publish_raw("test/in", b"{not json")
    peer.publish_raw("test/in", b'{"episode_id": "ep", "reason": 5}', schema="EpisodeStop")
    peer.publish("test/in", EpisodeQuery(episode_id="ep"))  # valid JSON, wrong schema
    for i in range(n // 2, n):
        pub.put(EpisodeStop(episode_id="ep", reason=str(i)))
    assert done.wait(10), f"received {len(got)} of {n}"
    assert got == [str(i) for i in range(n)]  # reliable and in order
    h = health(peer)
    assert h.rejected == 3
    assert h.detail["forwarded"] == n
    assert h.detail["rejected_by_key"] == {"test/in": 3}
    assert "test/in" in (h.last_error or "")


def test_liveliness_sees_kill_9_within_a_second(router: Bus, spawn_echo) -> None:
    proc = spawn_echo("echo-k")
    key = keys.alive("echo", "echo-k")
    left = threading.Event()
    router.watch_liveliness(keys.alive_all("echo"), on_leave=lambda k: k == key and left.set())
    t0 = time.monotonic()
    proc.send_signal(signal.SIGKILL)
    assert left.wait(1.0), "liveliness loss not seen within 1 s"
    assert time.monotonic() - t0 < 1.0
    assert key not in router.alive(keys.alive_all("echo"))


def test_sigterm_stops_within_two_seconds(spawn_echo) -> None:
    proc = spawn_echo("echo-t")
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=5) == 0
    assert time.monotonic() - t0 < 2.0


def test_a_publisher_knows_whether_anyone_listens(peer: Bus, echo) -> None:
    """``Publisher.matching`` follows subscribers coming and going, here and in another process."""

    def within(pub, want: bool, s: float = 5.0) -> bool:
        end = time.monotonic() + s
        while time.monotonic() < end:
            if pub.matching is want:
                return True
            time.sleep(0.01)
        return False

    assert within(peer.publisher("test/in"), True)  # the echo process subscribes to it
    lonely = peer.publisher("test/lonely")
    assert within(lonely, False, 0.3)
    sub = peer.subscribe("test/lonely", EpisodeStop, lambda msg, key: None)
    assert within(lonely, True)
    sub.undeclare()
    assert within(lonely, False)
