"""Same-session delivery of requests: a query whose answer lives in this very :class:`~skylane.bus.Bus`.

When every tier shares one session (the in-process stack), a lockstep tick used to pay for JSON
encoding, pydantic validation of the JSON and two trips through Zenoh's routing for each request, only
to hand the same data to a handler a few frames away (most of the channel's round trip at M = 30 was
that, not its own work; ``bench/bus.py``). Here such a request goes to the handler as the validated
model itself, and the reply comes back the same way.

What stays the same as over the wire, so services cannot tell the difference:

* a reply later than the request's timeout is a :class:`RequestTimeout` (see :class:`LocalCaller` for
  how inline and worker modes keep that);
* a handler's ``ValueError`` is a :class:`RemoteError` ``bad_request``; anything else is ``internal``,
  logged and counted; a reply of the wrong model is an :class:`InvalidReply`, counted;
* requests whose message is not an instance of the queryable's request model, and wildcard requests,
  take the wire (where they are validated and refused as usual).

Messages are handed over by reference: a handler must not mutate its request, a caller not its reply
(no service does; they are values).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field

from pydantic import BaseModel

from .errors import BusError, InvalidReply, NoResponder, RequestTimeout

#: Request keys remembered with their local queryable (or with none); cleared beyond this.
_ROUTE_CACHE = 4096


@dataclass(eq=False)
class LocalQueryable:
    """One queryable of this session, as the local path sees it."""

    key: str
    keyexpr: object  # the session's parsed key expression, matched by the session's own rule
    model: type[BaseModel]
    run: Callable[[BaseModel, str], BaseModel | None]
    """Calls the handler and classifies its failure: raises :class:`RemoteError` like a remote queryable."""
    alive: bool = field(default=True)


class LocalRoutes:
    """Which local queryable (if any) answers a request key; thread-safe, cached per key."""

    def __init__(self, matches: Callable[[object, str], bool]) -> None:
        self._matches = matches
        self._lock = threading.Lock()
        self._served: list[LocalQueryable] = []
        self._cache: dict[str, LocalQueryable | None] = {}

    def add(self, q: LocalQueryable) -> None:
        with self._lock:
            self._served.append(q)
            self._cache.clear()

    def remove(self, q: LocalQueryable) -> None:
        with self._lock:
            q.alive = False
            if q in self._served:
                self._served.remove(q)
            self._cache.clear()

    def find(self, key: str) -> LocalQueryable | None:
        if not self._served:
            return None
        hit = self._cache.get(key, _MISS)
        if hit is not _MISS:
            return hit  # type: ignore[return-value]
        found = None
        if "*" not in key and "$" not in key:
            with self._lock:
                for q in self._served:
                    if self._matches(q.keyexpr, key):
                        found = q
                        break
                if len(self._cache) >= _ROUTE_CACHE:
                    self._cache.clear()
                self._cache[key] = found
        return found


_MISS = object()


class LocalCaller:
    """Runs local handlers, inline (default) or on worker threads, with the caller's deadline.

    ``inline``: the handler runs on the caller's thread (the cheapest hand-over; ``bench/bus.py`` compares
    it with a worker thread); a reply that took longer than the request's timeout is
    thrown away and the caller gets :class:`RequestTimeout`, as it would have from the wire. Requests
    of one ``request_many`` then run one after the other, each judged by its own duration, so a slow
    responder is late exactly when it would be late in parallel. What inline cannot do is abandon a
    handler that never returns: every Skylane handler bounds its own outbound calls (LLM, memory) with
    timeouts, and ``worker`` mode is there for handlers that might not.
    ``worker``: the handler runs on a pool thread and the caller stops waiting at the deadline.
    """

    def __init__(self, mode: str = "inline", max_workers: int = 16) -> None:
        self.mode = mode
        self._max_workers = max_workers
        self._pool: ThreadPoolExecutor | None = None
        self._lock = threading.Lock()
        self._tls = threading.local()

    def _executor(self) -> ThreadPoolExecutor:
        if self._pool is None:
            with self._lock:
                if self._pool is None:
                    self._pool = ThreadPoolExecutor(
                        max_workers=self._max_workers, thread_name_prefix="bus-local", initializer=self._mark
                    )
        return self._pool

    def _mark(self) -> None:
        self._tls.worker = True

    def submit(self, q: LocalQueryable, key: str, msg: BaseModel, timeout_s: float) -> Future | BaseModel | BusError:
        """Start ``q`` on ``msg``: a future (worker mode), or the reply or the error it was (inline)."""
        if self.mode == "worker" and not getattr(self._tls, "worker", False):
            return self._executor().submit(_checked, q, key, msg)
        # A request made from inside a worker's handler runs inline: the outer deadline bounds it.
        t0 = time.perf_counter()
        try:
            reply = _checked(q, key, msg)
        except BusError as exc:
            return exc
        if time.perf_counter() - t0 > timeout_s:
            return RequestTimeout(f"no reply on {key} within {timeout_s} s")
        return reply

    @staticmethod
    def wait(pending: Future | BaseModel | BusError, key: str, wait_s: float, timeout_s: float) -> BaseModel:
        """The reply of ``pending``; a future is waited for at most ``wait_s``."""
        if isinstance(pending, BusError):
            raise pending
        if not isinstance(pending, Future):
            return pending
        try:
            return pending.result(timeout=wait_s)
        except FutureTimeout:
            raise RequestTimeout(f"no reply on {key} within {timeout_s} s") from None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)


def _checked(q: LocalQueryable, key: str, msg: BaseModel) -> BaseModel:
    if not q.alive:
        raise NoResponder(f"no queryable answers on {key}")
    reply = q.run(msg, key)
    if reply is None:
        raise NoResponder(f"no queryable answers on {key}")
    return reply


def expect(reply: BaseModel, model: type[BaseModel], key: str) -> BaseModel:
    """The reply as ``model``, or :class:`InvalidReply` (what decoding it from the wire would say)."""
    if isinstance(reply, model):
        return reply
    raise InvalidReply(f"{key}: expected schema {model.__name__}, got {type(reply).__name__}")


__all__ = ["LocalCaller", "LocalQueryable", "LocalRoutes", "expect"]
