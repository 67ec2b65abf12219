"""Same-session requests (skylane.bus.local): they skip the wire but answer exactly as the wire would."""

from __future__ import annotations

import threading
import time

import pytest

from skylane.bus import Bus, BusMode, BusSettings, InvalidReply, LocalDispatch, NoResponder, RemoteError, RequestTimeout
from skylane.schemas import EpisodeAck, EpisodeQuery, EpisodeStop


def lone(mode: LocalDispatch = LocalDispatch.inline, **kw) -> Bus:
    return Bus(BusSettings(mode=BusMode.peer, listen=[], connect=[], local_dispatch=mode, **kw), name="local-test")


def ack(m: EpisodeStop, _k: str) -> EpisodeAck:
    return EpisodeAck(episode_id=m.episode_id, accepted=True, detail=m.reason)


STOP = EpisodeStop(episode_id="e1", reason="why")


@pytest.fixture(params=[LocalDispatch.inline, LocalDispatch.worker, LocalDispatch.off])
def bus(request):
    b = lone(request.param)
    yield b
    b.close()


def test_reply_and_counts(bus: Bus) -> None:
    seen: list[EpisodeStop] = []

    def handler(m: EpisodeStop, k: str) -> EpisodeAck:
        seen.append(m)
        return ack(m, k)

    bus.queryable("t/*/end", EpisodeStop, handler)
    r = bus.request("t/e1/end", STOP, EpisodeAck, 2.0)
    assert (r.episode_id, r.accepted, r.detail) == ("e1", True, "why")
    q = bus.querier("t/e1/end", 2.0)
    assert q.request(STOP, EpisodeAck).detail == "why"
    local = bus.settings.local_dispatch is not LocalDispatch.off
    # The handler gets the caller's own (already validated) model when the request stays in the session.
    assert (seen[0] is STOP) == local
    s = bus.stats.snapshot()
    assert s["messages_in"] >= 4 and s["messages_out"] >= 4  # both ends of two requests
    assert (bus._routes.find("t/e1/end") is not None) == local


def test_refusals_are_remote_errors(bus: Bus) -> None:
    def bad(m, _k):
        raise ValueError("no such episode here")

    def broken(m, _k):
        raise KeyError("oops")

    bus.queryable("t/bad", EpisodeStop, bad)
    bus.queryable("t/broken", EpisodeStop, broken)
    with pytest.raises(RemoteError) as e:
        bus.request("t/bad", STOP, EpisodeAck, 2.0)
    assert e.value.code == "bad_request" and "no such episode" in e.value.detail
    with pytest.raises(RemoteError) as e:
        bus.request("t/broken", STOP, EpisodeAck, 2.0)
    assert e.value.code == "internal" and "oops" in e.value.detail
    assert bus.stats.snapshot()["errors"] == 1


def test_wrong_reply_model_is_invalid_and_counted(bus: Bus) -> None:
    bus.queryable("t/x", EpisodeStop, lambda m, k: EpisodeStop(episode_id="e1", reason="not an ack"))
    with pytest.raises(InvalidReply):
        bus.request("t/x", STOP, EpisodeAck, 2.0)
    assert bus.stats.snapshot()["rejected"] == 1


def test_other_model_takes_the_wire_and_is_refused(bus: Bus) -> None:
    bus.queryable("t/y", EpisodeStop, ack)
    with pytest.raises(RemoteError) as e:
        bus.request("t/y", EpisodeQuery(episode_id="e1"), EpisodeAck, 2.0)
    assert e.value.code == "invalid_request"


def test_late_reply_is_a_timeout(bus: Bus) -> None:
    def slow(m, k):
        time.sleep(0.3)
        return ack(m, k)

    bus.queryable("t/slow", EpisodeStop, slow)
    t0 = time.monotonic()
    with pytest.raises(RequestTimeout):
        bus.request("t/slow", STOP, EpisodeAck, 0.1)
    waited = time.monotonic() - t0
    if bus.settings.local_dispatch is LocalDispatch.inline:
        assert waited >= 0.3  # ran to its end on the caller's thread, then judged late
    else:
        assert waited < 0.28  # the caller stopped waiting at its deadline


def test_request_many_judges_each_by_its_own_time(bus: Bus) -> None:
    """Three responders of 0.12 s with a 0.2 s deadline: all on time, as in parallel over the wire."""

    def slowish(m, k):
        time.sleep(0.12)
        return ack(m, k)

    for i in range(3):
        bus.queryable(f"t/h{i}", EpisodeStop, slowish)
    bus.queryable("t/late", EpisodeStop, lambda m, k: (time.sleep(0.3), ack(m, k))[1])
    out = bus.request_many([(f"t/h{i}", STOP) for i in range(3)] + [("t/late", STOP)], EpisodeAck, 0.2)
    assert [isinstance(r, EpisodeAck) for r in out] == [True, True, True, False]
    assert isinstance(out[3], RequestTimeout)


def test_nested_request_from_a_handler(bus: Bus) -> None:
    bus.queryable("t/inner", EpisodeStop, ack)

    def outer(m, k):
        return bus.request("t/inner", EpisodeStop(episode_id=m.episode_id, reason="inner"), EpisodeAck, 1.0)

    bus.queryable("t/outer", EpisodeStop, outer)
    assert bus.request("t/outer", STOP, EpisodeAck, 2.0).detail == "inner"


def test_undeclared_queryable_no_longer_answers(bus: Bus) -> None:
    q = bus.queryable("t/gone", EpisodeStop, ack)
    assert bus.request("t/gone", STOP, EpisodeAck, 1.0).accepted
    q.undeclare()
    with pytest.raises((NoResponder, RequestTimeout)):
        bus.request("t/gone", STOP, EpisodeAck, 0.3)


def test_local_and_remote_in_one_request_many(router: Bus, router_endpoint: str) -> None:
    """A sim-like caller with one local responder and one in another session: both answer."""
    here = Bus(BusSettings(mode=BusMode.peer, connect=[router_endpoint]), name="here")
    there = Bus(BusSettings(mode=BusMode.peer, connect=[router_endpoint]), name="there")
    try:
        calls: list[str] = []

        def tagged(name):
            def h(m, k):
                calls.append(f"{name}:{threading.current_thread().name}")
                return EpisodeAck(episode_id=m.episode_id, accepted=True, detail=name)

            return h

        here.queryable("t/a", EpisodeStop, tagged("here"))
        there.queryable("t/b", EpisodeStop, tagged("there"))
        deadline = time.monotonic() + 5
        while True:  # the remote queryable's declaration needs a moment to reach this session
            out = here.request_many([("t/a", STOP), ("t/b", STOP)], EpisodeAck, 1.0)
            if all(isinstance(r, EpisodeAck) for r in out) or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        assert [r.detail for r in out] == ["here", "there"]
        assert here._routes.find("t/b") is None  # the other session's queryable is reached over the wire
    finally:
        there.close()
        here.close()
