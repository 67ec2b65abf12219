"""Direct request/reply (``BusSettings.direct_replies``, :class:`skylane.bus.session._Routes`): after a query
answered by a Skylane queryable, a Querier's and send_many's next requests go as puts to that queryable's
direct key and their replies come back as puts, with the query's messages, errors and deadlines."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest

from skylane.bus import Bus, BusMode, BusSettings, NoResponder, RemoteError, RequestTimeout
from skylane.bus.session import _Direct
from skylane.schemas import EpisodeAck, EpisodeStop

KEY = "skylane/ep/e1/host/h1/act"
SERVED = "skylane/ep/*/host/h1/act"


def bus(router_endpoint: str, **kw) -> Bus:
    return Bus(BusSettings(mode=BusMode.peer, connect=[router_endpoint], **kw), name="t")


@pytest.fixture
def pair(router: Bus, router_endpoint: str) -> Iterator[tuple[Bus, Bus, list[str]]]:
    """(responder, requester, the keys the handler saw): two sessions, so requests cross the wire."""
    server, client, seen = bus(router_endpoint), bus(router_endpoint), []

    def handler(req: EpisodeStop, key: str) -> EpisodeAck | None:
        seen.append(key)
        if req.reason == "refuse":
            raise ValueError("refused on purpose")
        if req.reason == "silent":
            return None
        if req.reason.startswith("sleep"):
            time.sleep(float(req.reason[5:]))
        return EpisodeAck(episode_id=req.episode_id, accepted=True, detail=f"{key} {req.reason}")

    server.queryable(SERVED, EpisodeStop, handler)
    try:
        yield server, client, seen
    finally:
        client.close()
        server.close()


def first(q, msg: EpisodeStop) -> EpisodeAck:
    """The first request (a query) once the responder's queryable has reached the requester's session."""
    deadline = time.monotonic() + 5
    while True:
        try:
            return q.request(msg, EpisodeAck)
        except NoResponder:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def direct_after_learning(client: Bus, key: str) -> None:
    """Wait until the requester's route to ``key`` is matched (the first reply taught it)."""
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        route = client._routes_out._by_key.get(key)
        if route is not None and route.matching:
            return
        time.sleep(0.02)
    raise AssertionError(f"no matched direct route to {key}")


def stop(reason: str) -> EpisodeStop:
    return EpisodeStop(episode_id="e1", reason=reason)


def test_querier_learns_the_route_and_replies_match_the_query(pair) -> None:
    server, client, seen = pair
    q = client.querier(KEY, 5.0)
    one = first(q, stop("a"))  # a query: its reply names the direct key
    direct_after_learning(client, KEY)
    p = q.send(stop("b"), EpisodeAck)
    assert isinstance(p._pending[0][2], _Direct), "the second request took the direct route"
    second = p.one()
    assert (one.detail, second.detail) == (f"{KEY} a", f"{KEY} b") and seen == [KEY, KEY]
    assert server.stats.snapshot()["rejected"] == client.stats.snapshot()["rejected"] == 0
    # the same refusals as over a query
    with pytest.raises(RemoteError) as err:
        q.request(stop("refuse"), EpisodeAck)
    assert err.value.code == "bad_request" and "refused on purpose" in err.value.detail
    with pytest.raises(RemoteError) as err:
        q.request(EpisodeAck(episode_id="e1", accepted=True), EpisodeAck)  # not the queryable's model
    assert err.value.code == "invalid_request" and server.stats.snapshot()["rejected"] == 1
    with pytest.raises(NoResponder):
        q.request(stop("silent"), EpisodeAck)


def test_a_late_direct_reply_is_a_timeout_and_the_next_one_is_not_confused(pair) -> None:
    _server, client, _seen = pair
    q = client.querier(KEY, 5.0)
    first(q, stop("a"))
    direct_after_learning(client, KEY)
    t = time.monotonic()
    p = client.send_many([(KEY, stop("sleep0.5"))], EpisodeAck, 0.2)
    assert isinstance(p._pending[0][2], _Direct)
    assert isinstance(p.collect()[0], RequestTimeout) and time.monotonic() - t < 0.45
    time.sleep(0.5)  # the late reply arrives and is dropped
    assert q.request(stop("c"), EpisodeAck).detail == f"{KEY} c"
    assert client._routes_out._by_key.get(KEY) is not None, "a route that answered before is kept"


def test_send_many_in_parallel_over_direct_routes(pair) -> None:
    _server, client, _seen = pair
    keys = [f"skylane/ep/e{i}/host/h1/act" for i in range(3)]
    for k in keys:  # queries first: each key learns the (shared) direct key of the one queryable
        assert first(client.querier(k, 5.0), stop("a")).accepted
        direct_after_learning(client, k)
    assert len(client._routes_out._by_direct) == 1
    p = client.send_many([(k, stop("b")) for k in keys], EpisodeAck, 5.0)
    assert all(isinstance(x[2], _Direct) for x in p._pending)
    assert [r.detail for r in p.collect()] == [f"{k} b" for k in keys]


def test_a_gone_responder_falls_back_to_the_query(pair) -> None:
    server, client, _seen = pair
    q = client.querier(KEY, 2.0)
    first(q, stop("a"))
    direct_after_learning(client, KEY)
    server.close()
    deadline = time.monotonic() + 5
    while client._routes_out._by_key[KEY].matching and time.monotonic() < deadline:
        time.sleep(0.02)
    with pytest.raises(NoResponder):  # what a query says when nobody serves the key
        q.request(stop("b"), EpisodeAck)


def test_a_request_waiting_on_a_responder_that_goes_ends_at_once(pair) -> None:
    """As a query does when its queryable's session goes (a frozen process whose lease runs out): no waiting
    for the deadline (tests/fault/test_freezes.py: a frozen channel ends the episode within seconds)."""
    server, client, _seen = pair
    q = client.querier(KEY, 10.0)
    first(q, stop("a"))
    direct_after_learning(client, KEY)
    p = q.send(stop("sleep3"), EpisodeAck)
    assert isinstance(p._pending[0][2], _Direct)
    time.sleep(0.3)
    t = time.monotonic()
    threading.Thread(target=server.close).start()  # its handler is still busy
    with pytest.raises(NoResponder):
        p.one()
    assert time.monotonic() - t < 2.5 and not client._routes_out._waiting


def test_a_restarted_responder_teaches_its_new_route(pair, router_endpoint: str) -> None:
    server, client, _seen = pair
    q = client.querier(KEY, 2.0)
    first(q, stop("a"))
    direct_after_learning(client, KEY)
    old = client._routes_out._by_key[KEY]
    server.close()
    with bus(router_endpoint) as again:  # the same service started again: a new session, a new direct key
        again.queryable(SERVED, EpisodeStop, lambda r, k: EpisodeAck(episode_id="e1", accepted=True, detail="new"))
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:  # by query until the old route is seen gone and the new one learnt
            try:
                if q.request(stop("b"), EpisodeAck).detail == "new" and client._routes_out._by_key[KEY] is not old:
                    break
            except (NoResponder, RequestTimeout):
                pass
            time.sleep(0.05)
        direct_after_learning(client, KEY)
        p = q.send(stop("c"), EpisodeAck)
        assert isinstance(p._pending[0][2], _Direct) and p.one().detail == "new"
        assert len(client._routes_out._by_direct) == 1, "the gone queryable's publisher is undeclared"


def test_off_by_setting_and_with_a_config_file(router: Bus, router_endpoint: str, tmp_path) -> None:
    with bus(router_endpoint, direct_replies=False) as server, bus(router_endpoint) as client:
        server.queryable(SERVED, EpisodeStop, lambda r, k: EpisodeAck(episode_id="e1", accepted=True))
        q = client.querier(KEY, 5.0)
        for _ in range(3):
            first(q, stop("a"))
            time.sleep(0.05)
        assert KEY not in client._routes_out._by_key, "a queryable without a direct key teaches no route"
    cfg = tmp_path / "zenoh.json5"
    cfg.write_text(BusSettings(mode=BusMode.peer, connect=[router_endpoint]).zenoh_json5())
    with Bus(BusSettings(config_file=cfg)) as b:
        assert not b._routes_out.enabled
