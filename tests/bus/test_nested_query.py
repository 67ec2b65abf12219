"""A request made from inside a queryable's handler (the agent host asking the memory-store while the sim
waits for its actions) must not hold back the outer reply when the inner one fails.

Real Zenoh sessions (a router and three peers in this process, each its own session, so every request
takes the wire): "sim" asks "host", whose handler asks "store", whose handler is frozen (blocked on an
event: a memory-store that stopped answering). The host gives up on the store at its own deadline and
answers; the sim must have that answer at once, not at its own (much longer) deadline.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest

from skylane.bus import Bus, BusError, BusMode, BusSettings, RemoteError, RequestTimeout
from skylane.schemas import EpisodeAck, EpisodeQuery

INNER_S = 0.5  # the host's deadline for the store (the memory deadline's default)
OUTER_S = 10.0  # the sim's deadline for the host (an LLM tick's is 120 s)


@pytest.fixture
def three(router: Bus, router_endpoint: str) -> Iterator[tuple[Bus, Bus, Bus, threading.Event]]:
    buses = [Bus(BusSettings(mode=BusMode.peer, connect=[router_endpoint]), name=n) for n in ("sim", "host", "store")]
    sim, host, store = buses
    thaw = threading.Event()
    thaw.set()

    def on_store(req: EpisodeQuery, _k: str) -> EpisodeAck:
        thaw.wait(30.0)  # frozen while the event is clear
        return EpisodeAck(episode_id=req.episode_id, accepted=True, detail="stored")

    store.queryable("test/nested/store", EpisodeQuery, on_store)
    to_store = host.querier("test/nested/store", INNER_S)

    def on_host(req: EpisodeQuery, _k: str) -> EpisodeAck:
        try:  # the agent host's pattern: memory is advisory, decide without it
            detail = to_store.request(EpisodeQuery(episode_id="inner"), EpisodeAck).detail
        except BusError as exc:
            if req.episode_id == "refuse":
                raise ValueError(f"refused after {type(exc).__name__}") from exc
            detail = type(exc).__name__
        return EpisodeAck(episode_id=req.episode_id, accepted=True, detail=detail)

    host.queryable("test/nested/host", EpisodeQuery, on_host)
    deadline = time.monotonic() + 10
    while True:  # until both queryables are reachable through the router
        try:
            sim.request("test/nested/host", EpisodeQuery(episode_id="warm"), EpisodeAck, 1.0)
            break
        except BusError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
    try:
        yield sim, host, store, thaw
    finally:
        thaw.set()
        for b in reversed(buses):
            b.close()


def _ask(sim: Bus, episode_id: str) -> tuple[str, float]:
    t = time.monotonic()
    ack = sim.request("test/nested/host", EpisodeQuery(episode_id=episode_id), EpisodeAck, OUTER_S)
    return ack.detail, time.monotonic() - t


def test_the_outer_reply_comes_when_the_inner_request_times_out(three) -> None:
    sim, _host, _store, thaw = three
    assert _ask(sim, "a")[0] == "stored"
    thaw.clear()  # the store freezes
    detail, took = _ask(sim, "b")
    assert detail == "RequestTimeout"
    # before the fix the outer reply was held until the sim's own deadline (OUTER_S)
    assert took < INNER_S + 1.5, f"outer reply took {took:.2f} s"
    detail, took = _ask(sim, "c")  # still frozen: every request is bounded the same way
    assert detail == "RequestTimeout" and took < INNER_S + 1.5
    thaw.set()
    time.sleep(0.2)  # the store answers its backlog (late replies the host no longer waits for)
    assert _ask(sim, "d")[0] == "stored"


def test_an_error_reply_after_an_inner_timeout_comes_at_once(three) -> None:
    sim, _host, _store, thaw = three
    thaw.clear()
    t = time.monotonic()
    with pytest.raises(RemoteError) as err:
        sim.request("test/nested/host", EpisodeQuery(episode_id="refuse"), EpisodeAck, OUTER_S)
    took = time.monotonic() - t
    assert err.value.code == "bad_request" and "RequestTimeout" in err.value.detail
    assert took < INNER_S + 1.5, f"error reply took {took:.2f} s"


def test_a_plain_timeout_is_still_a_timeout(three) -> None:
    """The fix must not turn a handler that never answers into an early empty reply."""
    sim, _host, _store, thaw = three
    thaw.clear()
    t = time.monotonic()
    with pytest.raises(RequestTimeout):
        sim.request("test/nested/store", EpisodeQuery(episode_id="x"), EpisodeAck, 1.0)
    assert 0.9 < time.monotonic() - t < 3.0
