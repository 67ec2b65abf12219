"""Typed pub/sub, request/reply and liveliness over Zenoh.

This is the only module in Skylane that imports ``zenoh``. Messages are pydantic models encoded as
JSON (:mod:`.codec`), with the model's name as the schema of the Zenoh encoding (``application/json;UavObservation``),
so any client that has the JSON Schema files in ``schemas/json`` can speak to Skylane.

Rules this module enforces, so services cannot get them wrong:

* every publisher and every query uses congestion control BLOCK and reliable transport (the default,
  DROP, silently loses messages under load);
* a payload that does not validate is dropped, logged with its key expression and the validation error,
  and counted in :class:`BusStats` — the callback never sees it and the service keeps running;
* a handler that raises is logged and counted; a queryable then answers with an error reply;
* a queryable finishes each query (``Query.drop``) as soon as its handler returns, so a requester never
  waits past the answer for Zenoh's end-of-replies (see ``Bus.queryable``);
* the session is closed on ``close()`` / context exit, which also undeclares every callback, so the
  process (and pytest) can exit;
* a request answered by a queryable of this same session skips the wire (:mod:`skylane.bus.local`):
  same errors, same deadline, no encoding (``BusSettings.local_dispatch``);
* a repeated request (:class:`Querier`, :meth:`Bus.send_many`) whose last query was answered by a Skylane
  queryable goes as a put straight to that queryable's own key, and its reply comes back as a put to the
  requester's reply key (:class:`_Routes`, ``BusSettings.direct_replies``): the same JSON, validation,
  errors and deadline as the query, in a cheaper Zenoh exchange than a query (``bench/bus.py``).
"""

from __future__ import annotations

import itertools
import logging
import queue
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Generic, TypeVar

import zenoh
from pydantic import BaseModel, ValidationError

from skylane.schemas import keys
from skylane.schemas.network import ErrorReply

from . import codec
from .codec import encode
from .errors import BusError, InvalidReply, NoResponder, RemoteError, RequestTimeout
from .local import LocalCaller, LocalQueryable, LocalRoutes, expect
from .settings import BusSettings, LocalDispatch
from .stats import BusStats

M = TypeVar("M", bound=BaseModel)
R = TypeVar("R", bound=BaseModel)

log = logging.getLogger("skylane.bus")

_JSON = zenoh.Encoding.APPLICATION_JSON


_ENCODINGS: dict[type, zenoh.Encoding] = {}


def encoding_for(model: type[BaseModel] | BaseModel) -> zenoh.Encoding:
    """``application/json;<ModelName>``, built once per model class (this runs for every message)."""
    cls = model if isinstance(model, type) else type(model)
    enc = _ENCODINGS.get(cls)
    if enc is None:
        enc = _ENCODINGS[cls] = _JSON.with_schema(cls.__name__)
    return enc


def _check_encoding(encoding: zenoh.Encoding, model: type[BaseModel]) -> None:
    """Only ``application/json`` (optionally ``;<ModelName>``) carries a message: a JSON body under another
    encoding (``text/plain``, ``zenoh/bytes``: a client that did not say what it sends) is refused."""
    text = str(encoding)
    mime, _, schema = text.partition(";")
    if mime != "application/json":
        raise ValueError(f"encoding {text[:100]!r} is not application/json;{model.__name__}")
    if schema and schema != model.__name__:
        raise ValueError(f"expected schema {model.__name__}, got {schema[:100]}")


def decode(model: type[M], payload: bytes, encoding: zenoh.Encoding | None = None) -> M:
    """Validate a payload as ``model`` (and its encoding, if given); raise ``ValueError`` saying what is wrong."""
    if encoding is not None:
        _check_encoding(encoding, model)
    return codec.decode(model, payload)


class Publisher:
    """A declared publisher on one key expression (cheaper than ``Bus.publish`` for repeated puts)."""

    def __init__(self, bus: Bus, key: str, pub: zenoh.Publisher) -> None:
        self._bus, self.key, self._pub = bus, key, pub
        # Zenoh tells the publisher when subscribers come and go; asking it on every put instead costs a
        # call into the runtime that waits on its locks (visible in a py-spy profile of the lockstep loop).
        self._listener = pub.declare_matching_listener(self._on_matching)
        self._matching = pub.matching_status.matching  # read after declaring: no change is missed

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        self._matching = status.matching

    @property
    def matching(self) -> bool:
        """Whether any subscriber (here or across the network) listens now: a publisher of a per-tick
        message asks before building it. Zenoh would not deliver to a subscriber it does not know yet
        either, so skipping then loses nothing."""
        return self._matching

    def put(self, msg: BaseModel) -> None:
        if not self.matching:
            return
        self._pub.put(encode(msg), encoding=encoding_for(msg))
        self._bus.stats.inc_out()

    def undeclare(self) -> None:
        self._listener.undeclare()
        self._pub.undeclare()
        self._bus._forget(self)


class Querier:
    """A declared querier for repeated requests to one key expression (the lockstep hot path)."""

    def __init__(self, bus: Bus, key: str, querier: zenoh.Querier, timeout_s: float) -> None:
        self._bus, self.key, self._q, self.timeout_s = bus, key, querier, timeout_s

    def request(self, msg: BaseModel, reply_model: type[R]) -> R:
        return self.send(msg, reply_model).one()

    def send(self, msg: BaseModel, reply_model: type[R]) -> PendingReplies[R]:
        """Send now, take the reply later with :meth:`PendingReplies.one`."""
        bus = self._bus
        local = bus._local_for(self.key, msg)
        bus.stats.inc_out()
        end = time.monotonic() + self.timeout_s
        if local is not None:
            p = (self.key, True, bus._caller.submit(local, self.key, msg, self.timeout_s))
        else:
            payload = encode(msg)
            direct = bus._routes_out.send(self.key, payload, encoding_for(msg))
            p = (self.key, False, direct or self._q.get(payload=payload, encoding=encoding_for(msg)))
        return PendingReplies(bus, [p], reply_model, self.timeout_s, end)

    def undeclare(self) -> None:
        self._q.undeclare()
        self._bus._forget(self)


class Queryable:
    """A declared queryable; ``undeclare()`` removes it from the wire and from same-session delivery."""

    def __init__(self, bus: Bus, zq: zenoh.Queryable, local: LocalQueryable, direct: zenoh.Subscriber | None) -> None:
        self._bus, self._zq, self._local, self._direct = bus, zq, local, direct

    def undeclare(self) -> None:
        self._bus._routes.remove(self._local)
        if self._direct is not None:
            self._direct.undeclare()
        self._zq.undeclare()
        self._bus._forget(self)


class Subscription:
    """A declared subscriber (of samples or of liveliness); ``undeclare()`` ends it and lets the bus forget
    it, so nothing its callback holds outlives it (a recorder per episode: issue 18, item 8)."""

    def __init__(self, bus: Bus, sub: zenoh.Subscriber) -> None:
        self._bus, self._sub = bus, sub

    def undeclare(self) -> None:
        self._sub.undeclare()
        self._bus._forget(self)


class PendingReplies(Generic[R]):
    """Requests in flight (:meth:`Bus.send_many`); :meth:`collect` waits for them, once."""

    def __init__(self, bus: Bus, pending: list, reply_model: type[R], timeout_s: float, end: float) -> None:
        self._bus, self._pending, self._model, self._t, self._end = bus, pending, reply_model, timeout_s, end

    def collect(self) -> list[R | BusError]:
        """Each reply validated, or the error it was, in request order."""
        bus, out = self._bus, []
        for key, is_local, p in self._pending:
            try:
                if is_local:
                    out.append(bus._local_reply(key, p, self._model, max(self._end - time.monotonic(), 0.0), self._t))
                elif isinstance(p, _Direct):
                    out.append(bus._direct_reply(key, p, self._model, self._end, self._t))
                else:
                    out.append(bus._first_reply(key, p, self._model, self._t, learn=True))
            except BusError as exc:
                out.append(exc)
        self._pending = []
        return out

    def one(self) -> R:
        """The reply of a single request; its error is raised."""
        (r,) = self.collect()
        if isinstance(r, BusError):
            raise r
        return r


class _Direct:
    """A request in flight on a direct route: its id and where its reply lands."""

    __slots__ = ("box", "rid", "route")

    def __init__(self, rid: str, route: _Route) -> None:
        self.rid, self.box, self.route = rid, queue.SimpleQueue(), route


class _Route:
    """A declared publisher on one queryable's direct key; ``matching`` kept by Zenoh's listener."""

    def __init__(self, pub: zenoh.Publisher, on_gone: Callable[[_Route], None]) -> None:
        self.pub, self.answered, self._on_gone = pub, False, on_gone
        self._listener = pub.declare_matching_listener(self._on_matching)
        self.matching = pub.matching_status.matching

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        self.matching = status.matching
        if not status.matching:  # its queryable's session went (closed, or its lease ran out: a frozen process)
            self._on_gone(self)

    def undeclare(self) -> None:
        self._listener.undeclare()
        self.pub.undeclare()


class _Routes:
    """Direct request/reply between Skylane sessions (``BusSettings.direct_replies``).

    A Zenoh query costs both sides more than a put (its state, its timeout, its end-of-replies message, a
    few more thread hand-overs): ``bench/bus.py`` measures both. Every :meth:`Bus.queryable` also listens on
    a direct key of its own (``skylane/direct/<session id>/<n>``), named in the attachment of its query
    replies. A :class:`Querier` or :meth:`Bus.send_many` that got such a reply on a key sends the next
    request on that key as a put to the direct key, with the attachment ``<reply key> <request id> <key>``;
    the queryable answers with a put to the requester's reply key (``skylane/reply/<session id>``),
    attachment ``<request id> ok|err|none``, the payload exactly its query reply's. A route is used only
    while Zenoh sees its queryable's subscriber (the process is there), and forgotten when a request on it
    times out before it ever answered (a deployment whose access control lets the put through nowhere);
    otherwise the request is a query as before. Off with ``direct_replies=False`` or a Zenoh config file.
    """

    #: Request keys remembered with their route (least recently used dropped beyond), and reply publishers.
    MAX_KEYS = 256

    def __init__(self, bus: Bus) -> None:
        self._bus = bus
        self.enabled = bus.settings.direct_replies and bus.settings.config_file is None
        self._lock = threading.Lock()
        self._by_key: OrderedDict[str, _Route] = OrderedDict()
        self._by_direct: dict[str, _Route] = {}
        self._replies_to: OrderedDict[str, zenoh.Publisher] = OrderedDict()
        self._waiting: dict[str, _Direct] = {}
        self._ids = itertools.count()
        self._closed = False
        # Declared now, not with the first route: a queryable must know it before it answers the first put.
        self._reply_key = keys.reply(str(bus._session.zid()))
        self._reply_sub = bus._session.declare_subscriber(self._reply_key, self._on_reply) if self.enabled else None

    # --- requester side --------------------------------------------------------------------------
    def learn(self, key: str, direct_key: str) -> None:
        """``key``'s queryable listens on ``direct_key`` too (from its reply's attachment)."""
        if not self.enabled or not direct_key.startswith(keys.DIRECT_PREFIX):
            return
        session = self._bus._session
        with self._lock:
            route = self._by_direct.get(direct_key)
            if self._closed or (route is not None and self._by_key.get(key) is route):
                return
            if route is None:  # a new queryable, or the same one restarted (a new session id in its key)
                pub = session.declare_publisher(
                    direct_key, congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE
                )
                route = self._by_direct[direct_key] = _Route(pub, self._gone)
            self._by_key[key] = route
            self._by_key.move_to_end(key)
            while len(self._by_key) > self.MAX_KEYS:
                self._by_key.popitem(last=False)
            self._drop_unused()

    def _drop_unused(self) -> None:
        used = {id(r) for r in self._by_key.values()}
        for dk, r in list(self._by_direct.items()):
            if id(r) not in used:
                del self._by_direct[dk]
                r.undeclare()

    def send(self, key: str, payload: bytes, encoding: zenoh.Encoding) -> _Direct | None:
        """Put the request on ``key``'s direct route, if it has one that is matched now; None: query it."""
        route = self._by_key.get(key)
        if route is None or not route.matching:
            return None
        p = _Direct(f"{next(self._ids)}", route)
        self._waiting[p.rid] = p
        route.pub.put(payload, encoding=encoding, attachment=f"{self._reply_key} {p.rid} {key}".encode())
        return p

    def _gone(self, route: _Route) -> None:
        """The requests waiting on ``route`` end now, as a query to a queryable that went ends: no responder."""
        for p in list(self._waiting.values()):
            if p.route is route and self._waiting.pop(p.rid, None) is p:
                p.box.put(("gone", b"", None))

    def _on_reply(self, sample: zenoh.Sample) -> None:
        try:
            rid, kind = sample.attachment.to_bytes().decode().split(" ", 1)
        except Exception:
            self._bus.stats.reject(str(sample.key_expr), "direct reply without a valid attachment")
            return
        p = self._waiting.pop(rid, None)
        if p is not None:  # else late: its requester gave up at its deadline
            p.box.put((kind, sample.payload.to_bytes(), sample.encoding))

    def wait(self, key: str, p: _Direct, end: float, timeout_s: float) -> tuple[str, bytes, zenoh.Encoding]:
        try:
            got = p.box.get(timeout=max(end - time.monotonic(), 0.0))
        except queue.Empty:
            self._waiting.pop(p.rid, None)
            if not p.route.answered:  # never answered on this route: take the query next time
                with self._lock:
                    if self._by_key.get(key) is p.route:
                        del self._by_key[key]
                    self._drop_unused()
            raise RequestTimeout(f"no reply on {key} within {timeout_s} s") from None
        p.route.answered = True
        return got

    # --- queryable side --------------------------------------------------------------------------
    def answer(self, reply_to: str, rid: str, kind: str, msg: BaseModel | None) -> None:
        """Send a direct reply (``kind`` ok / err / none) to a requester's reply key."""
        if not reply_to.startswith(keys.REPLY_PREFIX):
            return
        with self._lock:
            if self._closed:
                return
            pub = self._replies_to.get(reply_to)
            if pub is None:
                pub = self._replies_to[reply_to] = self._bus._session.declare_publisher(
                    reply_to, congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE
                )
                while len(self._replies_to) > self.MAX_KEYS:
                    self._replies_to.popitem(last=False)[1].undeclare()
            else:
                self._replies_to.move_to_end(reply_to)
        attachment = f"{rid} {kind}".encode()
        try:
            if msg is None:
                pub.put(b"", attachment=attachment)
            else:
                pub.put(encode(msg), encoding=encoding_for(msg), attachment=attachment)
        except Exception:  # the requester may have gone; nobody to tell
            log.debug("could not send direct reply", exc_info=True)

    def close(self) -> None:
        with self._lock:
            self._closed = True
            for ent in [*self._by_direct.values(), *self._replies_to.values()]:
                try:
                    ent.undeclare()
                except Exception:  # a dying session: nothing left to release
                    pass
            if self._reply_sub is not None:
                try:
                    self._reply_sub.undeclare()
                except Exception:
                    pass
            self._by_key.clear()
            self._by_direct.clear()
            self._replies_to.clear()


def _intersects(keyexpr: object, key: str) -> bool:
    return keyexpr.intersects(zenoh.KeyExpr(key))  # type: ignore[attr-defined]


class Bus:
    """One Zenoh session with typed operations. Use as a context manager or call :meth:`close`."""

    def __init__(self, settings: BusSettings | None = None, *, name: str = "skylane") -> None:
        self.settings = settings or BusSettings()
        self.name = name
        self.stats = BusStats()
        self._closed = False
        self._lock = threading.Lock()
        self._entities: dict[int, object] = {}  # declared and not undeclared yet, in declaration order
        self._routes = LocalRoutes(_intersects)
        self._caller = LocalCaller(self.settings.local_dispatch.value)
        cfg = zenoh.Config.from_json5(self.settings.zenoh_json5())
        try:
            self._session = zenoh.open(cfg)
        except Exception as exc:  # zenoh raises ZError, e.g. for a port already taken
            raise BusError(f"cannot open Zenoh session ({self.settings.mode.value}): {exc}") from exc
        self._routes_out = _Routes(self)
        self._direct_ids = itertools.count()

    # --- lifecycle -----------------------------------------------------------------------------
    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        for ent in reversed(list(self._entities.values())):
            try:
                ent.undeclare()
            except Exception:  # already gone with a dying session: nothing left to release
                pass
        self._entities.clear()
        self._routes_out.close()
        self._caller.close()
        self._session.close()

    def zid(self) -> str:
        return str(self._session.zid())

    def _keep(self, ent):
        with self._lock:
            self._entities[id(ent)] = ent
        return ent

    def _forget(self, ent) -> None:
        with self._lock:
            self._entities.pop(id(ent), None)

    # --- publish / subscribe -------------------------------------------------------------------
    def publisher(self, key: str) -> Publisher:
        pub = self._session.declare_publisher(
            key,
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        return self._keep(Publisher(self, key, pub))

    def publish(self, key: str, msg: BaseModel) -> None:
        self._session.put(
            key, encode(msg), encoding=encoding_for(msg), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.stats.inc_out()

    def publish_raw(self, key: str, payload: bytes, schema: str | None = None, encoding: str | None = None) -> None:
        """Put raw bytes (for tests and foreign clients; services publish models): ``application/json`` with
        ``schema``, or any ``encoding`` given as text."""
        enc = zenoh.Encoding(encoding) if encoding else (_JSON.with_schema(schema) if schema else _JSON)
        self._session.put(key, payload, encoding=enc, congestion_control=zenoh.CongestionControl.BLOCK)

    def request_raw(
        self, key: str, payload: bytes | None, encoding: str | None = None, timeout_s: float | None = None
    ) -> list[tuple[str, bytes, str]]:
        """Send raw bytes as a query (for tests and foreign clients; services send models): every reply as
        ``(kind, payload, encoding)``, kind ``ok`` or ``err``; ``[]`` when nobody answered. A timeout is an
        ``err`` reply whose payload says so."""
        t = timeout_s or self.settings.query_timeout_s
        kwargs: dict = {}
        if payload is not None:
            kwargs["payload"] = payload
            kwargs["encoding"] = zenoh.Encoding(encoding) if encoding else _JSON
        out = []
        for reply in self._session.get(key, timeout=t, consolidation=zenoh.ConsolidationMode.NONE, **kwargs):
            r = reply.ok if reply.ok is not None else reply.err
            out.append(("ok" if reply.ok is not None else "err", r.payload.to_bytes(), str(r.encoding)))
        return out

    def subscribe(self, key: str, model: type[M], callback: Callable[[M, str], None]) -> Subscription:
        """Call ``callback(msg, key)`` for every valid message on ``key`` (which may contain wildcards).

        The callback runs on a Zenoh thread: keep it short, hand heavy work to another thread.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            k = str(sample.key_expr)
            try:
                msg = decode(model, sample.payload.to_bytes(), sample.encoding)
            except ValueError as exc:
                self.stats.reject(k, str(exc))
                log.warning("rejected message", extra={"key": k, "error": str(exc)})
                return
            self.stats.inc_in()
            try:
                callback(msg, k)
            except Exception as exc:
                self.stats.error(f"subscriber {key}", repr(exc))
                log.exception("subscriber callback failed", extra={"key": k})

        return self._keep(Subscription(self, self._session.declare_subscriber(key, on_sample)))

    # --- request / reply -----------------------------------------------------------------------
    def queryable(self, key: str, request_model: type[M], handler: Callable[[M, str], BaseModel | None]) -> Queryable:
        """Serve requests on ``key``: ``handler(request, key)`` returns the reply model.

        An invalid request gets an error reply (``ErrorReply`` with code ``invalid_request``) and is
        counted as rejected; a handler that raises ``ValueError`` gets ``bad_request`` with its message;
        any other exception gets ``internal`` and is counted as an error. The service keeps running.
        """
        run = self._runner(key, handler)

        def on_query(query: zenoh.Query) -> None:
            try:
                answer(query)
            finally:
                # Zenoh tells the requester "no more replies" when the query is dropped, and a requester
                # (consolidation AUTO) holds the replies back until then or until its own timeout. Left to
                # reference counting, the drop waits for the garbage collector whenever the handler caught
                # an exception (its traceback's frames keep this frame and the query alive in a cycle): a
                # memory request that timed out inside the agent host's handler held the sim's reply for
                # the whole LLM-tick deadline (tests/bus/test_nested_query.py). Finish it now.
                query.drop()

        def answer(query: zenoh.Query) -> None:
            k = str(query.key_expr)
            raw = query.payload.to_bytes() if query.payload is not None else b""
            try:
                req = decode(request_model, raw, query.encoding if query.payload is not None else None)
            except ValueError as exc:
                self.stats.reject(k, str(exc))
                log.warning("rejected request", extra={"key": k, "error": str(exc)})
                self._reply_error(query, "invalid_request", str(exc))
                return
            try:
                reply = run(req, k)
            except RemoteError as exc:
                self._reply_error(query, exc.code, exc.detail)
                return
            if reply is not None:
                query.reply(query.key_expr, encode(reply), encoding=encoding_for(reply), attachment=route)

        direct, route = None, None
        if self._routes_out.enabled:
            direct_key = keys.direct(str(self.zid()), next(self._direct_ids))
            route = direct_key.encode()
            direct = self._session.declare_subscriber(
                direct_key, self._direct_server(key, zenoh.KeyExpr(key), request_model, run)
            )
        zq = self._session.declare_queryable(key, on_query)
        local = LocalQueryable(key, zenoh.KeyExpr(key), request_model, run)
        if self.settings.local_dispatch is not LocalDispatch.off:
            self._routes.add(local)
        return self._keep(Queryable(self, zq, local, direct))

    def _direct_server(self, key: str, keyexpr: zenoh.KeyExpr, request_model: type[M], run) -> Callable:
        """The callback of a queryable's direct key: a request put there (attachment: reply key, request id,
        the key it was meant for) is decoded, refused and answered as :meth:`queryable`'s query is."""

        def on_request(sample: zenoh.Sample) -> None:
            try:
                reply_to, rid, k = sample.attachment.to_bytes().decode().split(" ", 2)
                if not keyexpr.intersects(zenoh.KeyExpr(k)):
                    raise ValueError(f"{k} is not served here")
            except Exception as exc:  # no attachment, or not ours: nobody to answer
                self.stats.reject(str(sample.key_expr), f"direct request: {exc!r}"[:300])
                log.warning("rejected direct request", extra={"key": str(sample.key_expr), "error": repr(exc)})
                return
            answer = self._routes_out.answer
            try:
                req = decode(request_model, sample.payload.to_bytes(), sample.encoding)
            except ValueError as exc:
                self.stats.reject(k, str(exc))
                log.warning("rejected request", extra={"key": k, "error": str(exc)})
                answer(reply_to, rid, "err", ErrorReply(error="invalid_request", detail=str(exc)[:2000]))
                return
            try:
                reply = run(req, k)
            except RemoteError as exc:
                answer(reply_to, rid, "err", ErrorReply(error=exc.code, detail=exc.detail[:2000]))
                return
            answer(reply_to, rid, "ok" if reply is not None else "none", reply)

        return on_request

    def _runner(self, key: str, handler: Callable) -> Callable[[BaseModel, str], BaseModel | None]:
        """The handler with the queryable's accounting; a refusal is raised as :class:`RemoteError`
        (the wire path turns it into an error reply, the local path hands it to the caller)."""

        def run(req: BaseModel, k: str) -> BaseModel | None:
            self.stats.inc_in()
            try:
                reply = handler(req, k)
            except ValueError as exc:
                raise RemoteError(k, "bad_request", str(exc)[:2000]) from None
            except Exception as exc:
                self.stats.error(f"queryable {key}", repr(exc))
                log.exception("query handler failed", extra={"key": k})
                raise RemoteError(k, "internal", repr(exc)[:2000]) from None
            if reply is not None:
                self.stats.inc_out()
            return reply

        return run

    def _local_for(self, key: str, msg: BaseModel | None) -> LocalQueryable | None:
        """The queryable of this session that answers ``key``, if the request may skip the wire."""
        if msg is None:
            return None
        q = self._routes.find(key)
        if q is None or not isinstance(msg, q.model):
            return None
        return q

    def _local_reply(self, key: str, pending, reply_model: type[R], wait_s: float, timeout_s: float | None = None) -> R:
        reply = self._caller.wait(pending, key, wait_s, timeout_s or wait_s)
        try:
            out = expect(reply, reply_model, key)
        except InvalidReply as exc:
            self.stats.reject(key, f"reply: {exc}")
            log.warning("rejected reply", extra={"key": key, "error": str(exc)})
            raise
        self.stats.inc_in()
        return out  # type: ignore[return-value]

    def _reply_error(self, query: zenoh.Query, code: str, detail: str) -> None:
        err = ErrorReply(error=code, detail=detail[:2000])
        try:
            query.reply_err(encode(err), encoding=encoding_for(err))
        except Exception:  # the requester may have gone; nothing to tell it
            log.debug("could not send error reply", exc_info=True)

    def querier(self, key: str, timeout_s: float | None = None) -> Querier:
        t = timeout_s or self.settings.query_timeout_s
        q = self._session.declare_querier(
            key,
            timeout=t,
            target=zenoh.QueryTarget.BEST_MATCHING,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        return self._keep(Querier(self, key, q, t))

    def request(self, key: str, msg: BaseModel | None, reply_model: type[R], timeout_s: float | None = None) -> R:
        """Send one request and return the first reply, validated as ``reply_model``.

        Raises :class:`NoResponder`, :class:`RequestTimeout`, :class:`RemoteError` (the responder
        refused, with its reason) or :class:`InvalidReply`.
        """
        t = timeout_s or self.settings.query_timeout_s
        self.stats.inc_out()
        local = self._local_for(key, msg)
        if local is not None:
            return self._local_reply(key, self._caller.submit(local, key, msg, t), reply_model, t)
        kwargs = {"payload": encode(msg), "encoding": encoding_for(msg)} if msg is not None else {}
        replies = self._session.get(key, timeout=t, congestion_control=zenoh.CongestionControl.BLOCK, **kwargs)
        return self._first_reply(key, replies, reply_model, t)

    def request_many(
        self, requests: list[tuple[str, BaseModel]], reply_model: type[R], timeout_s: float | None = None
    ) -> list[R | BusError]:
        """Send several requests at once (to different responders) and collect one reply each.

        All queries are in flight together, so N responders answer in about the time of the slowest one
        rather than the sum. Each element is the validated reply or the error it was, in request order.
        """
        return self.send_many(requests, reply_model, timeout_s).collect()

    def send_many(
        self, requests: list[tuple[str, BaseModel]], reply_model: type[R], timeout_s: float | None = None
    ) -> PendingReplies[R]:
        """``request_many`` in two halves: send now, :meth:`PendingReplies.collect` later, so the caller
        can do work of its own while the responders think (the sim's bookkeeping of the last tick)."""
        t = timeout_s or self.settings.query_timeout_s
        end = time.monotonic() + t  # one deadline for the lot, as the wire queries share theirs
        pending = []
        for key, msg in requests:
            local = self._local_for(key, msg)
            if local is not None:
                pending.append((key, True, self._caller.submit(local, key, msg, t)))
            else:
                payload = encode(msg)
                replies = self._routes_out.send(key, payload, encoding_for(msg)) or self._session.get(
                    key,
                    payload=payload,
                    encoding=encoding_for(msg),
                    timeout=t,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                )
                pending.append((key, False, replies))
        self.stats.inc_out(len(pending))
        return PendingReplies(self, pending, reply_model, t, end)

    def request_all(
        self, key: str, msg: BaseModel | None, reply_model: type[R], timeout_s: float | None = None
    ) -> list[tuple[str, R | BusError]]:
        """Send one request to every matching queryable; each reply is a model or the error it was."""
        t = timeout_s or self.settings.query_timeout_s
        kwargs = {"payload": encode(msg), "encoding": encoding_for(msg)} if msg is not None else {}
        replies = self._session.get(
            key,
            timeout=t,
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
            **kwargs,
        )
        out: list[tuple[str, R | BusError]] = []
        for reply in replies:
            if reply.ok is not None:
                k = str(reply.ok.key_expr)
                try:
                    out.append((k, decode(reply_model, reply.ok.payload.to_bytes(), reply.ok.encoding)))
                except ValueError as exc:
                    out.append((k, InvalidReply(str(exc))))
            else:
                out.append(("", self._error_from(key, reply.err)))
        return out

    def _first_reply(self, key: str, replies, reply_model: type[R], timeout_s: float, learn: bool = False) -> R:
        for reply in replies:
            if reply.ok is not None:
                msg = self._validated(key, reply.ok.payload.to_bytes(), reply.ok.encoding, reply_model)
                if learn and reply.ok.attachment is not None:  # the queryable's direct key, for the next request
                    self._routes_out.learn(key, reply.ok.attachment.to_bytes().decode())
                return msg
            raise self._error_from(key, reply.err, timeout_s)
        raise NoResponder(f"no queryable answers on {key}")

    def _validated(self, key: str, payload: bytes, encoding: zenoh.Encoding, reply_model: type[R]) -> R:
        try:
            msg = decode(reply_model, payload, encoding)
        except ValueError as exc:
            self.stats.reject(key, f"reply: {exc}")
            log.warning("rejected reply", extra={"key": key, "error": str(exc)})
            raise InvalidReply(f"{key}: {exc}") from None
        self.stats.inc_in()
        return msg

    def _direct_reply(self, key: str, p: _Direct, reply_model: type[R], end: float, timeout_s: float) -> R:
        """The reply of a request sent to a queryable's direct key, by ``end`` (monotonic)."""
        kind, payload, encoding = self._routes_out.wait(key, p, end, timeout_s)
        if kind == "ok":
            return self._validated(key, payload, encoding, reply_model)
        if kind in ("none", "gone"):
            raise NoResponder(f"no queryable answers on {key}")
        try:
            e = ErrorReply.model_validate_json(payload)
        except ValidationError:
            raise BusError(f"{key}: {payload[:300].decode(errors='replace')}") from None
        raise RemoteError(key, e.error, e.detail)

    @staticmethod
    def _error_from(key: str, err: zenoh.ReplyError, timeout_s: float | None = None) -> BusError:
        raw = err.payload.to_bytes()
        try:
            e = ErrorReply.model_validate_json(raw)
            return RemoteError(key, e.error, e.detail)
        except ValidationError:
            text = raw.decode(errors="replace")
            if "timeout" in text.lower():
                return RequestTimeout(f"no reply on {key} within {timeout_s} s")
            return BusError(f"{key}: {text}")

    # --- liveliness ----------------------------------------------------------------------------
    def declare_token(self, key: str) -> zenoh.LivelinessToken:
        return self._keep(self._session.liveliness().declare_token(key))

    def alive(self, key_expr: str, timeout_s: float = 1.0) -> list[str]:
        """Keys of the liveliness tokens currently declared under ``key_expr`` (under ``skylane/alive``: the
        well-formed ones only, as in :class:`~skylane.bus.LiveSet`)."""
        replies = self._session.liveliness().get(key_expr, timeout=timeout_s)
        found = (str(r.ok.key_expr) for r in replies if r.ok is not None)
        if key_expr.startswith(f"{keys.ROOT}/alive"):
            found = (k for k in found if keys.is_alive_key(k))
        return sorted(found)

    def watch_liveliness(
        self,
        key_expr: str,
        on_join: Callable[[str], None] | None = None,
        on_leave: Callable[[str], None] | None = None,
        history: bool = True,
    ) -> Subscription:
        """Call ``on_join(key)`` / ``on_leave(key)`` as tokens under ``key_expr`` appear and vanish."""

        def on_sample(sample: zenoh.Sample) -> None:
            k = str(sample.key_expr)
            try:
                if sample.kind == zenoh.SampleKind.PUT:
                    if on_join:
                        on_join(k)
                elif on_leave:
                    on_leave(k)
            except Exception as exc:
                self.stats.error(f"liveliness {key_expr}", repr(exc))
                log.exception("liveliness callback failed", extra={"key": k})

        sub = self._session.liveliness().declare_subscriber(key_expr, on_sample, history=history)
        return self._keep(Subscription(self, sub))
