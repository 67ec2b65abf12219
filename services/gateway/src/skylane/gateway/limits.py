"""What the gateway checks before a request's body is read (issue 18, item 6).

:class:`RequestGuard` is a plain ASGI middleware in front of the whole app:

* a request that changes something (any method but GET, HEAD, OPTIONS) without the bearer token is refused
  with 401 before a byte of its body is read (FastAPI reads and parses a body before the dependencies that
  check the token run: a 50 MB body used to be parsed for nothing);
* a body over ``max_body_bytes`` (Content-Length, or counted as it streams in) is refused with 413; a body
  within the limit is read whole here and handed on, so the app never sees more than the limit.
"""

from __future__ import annotations

import json
import secrets
from collections.abc import Awaitable, Callable

Scope = dict
Receive = Callable[[], Awaitable[dict]]
Send = Callable[[dict], Awaitable[None]]

_READS = frozenset({"GET", "HEAD", "OPTIONS"})


async def _refuse(send: Send, status: int, detail: str, headers: list[tuple[bytes, bytes]] = ()) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
                *headers,
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class RequestGuard:
    """``RequestGuard(app, token=…, max_body_bytes=…)``: auth of writes and the body limit, before the app."""

    def __init__(self, app, *, token: str, max_body_bytes: int) -> None:
        self.app, self.token, self.max_body_bytes = app, token.encode(), max_body_bytes

    def _authorized(self, scope: Scope) -> bool:
        for name, value in scope.get("headers", []):
            if name == b"authorization":
                scheme, _, given = value.partition(b" ")
                return scheme.lower() == b"bearer" and secrets.compare_digest(given.strip(), self.token)
        return False

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        writes = scope["method"] not in _READS
        if writes and not self._authorized(scope):
            await _refuse(send, 401, "missing or wrong bearer token", [(b"www-authenticate", b"Bearer")])
            return
        limit = self.max_body_bytes
        for name, value in scope.get("headers", []):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    await _refuse(send, 400, "Content-Length is not a number")
                    return
                if declared > limit:
                    await _refuse(send, 413, f"request body of {declared} bytes is over the limit of {limit} bytes")
                    return
        if not writes:
            await self.app(scope, receive, send)
            return
        chunks, size = [], 0
        while True:
            msg = await receive()
            if msg["type"] == "http.disconnect":
                return
            chunk = msg.get("body", b"")
            size += len(chunk)
            if size > limit:
                await _refuse(send, 413, f"request body over the limit of {limit} bytes")
                return
            chunks.append(chunk)
            if not msg.get("more_body", False):
                break
        body, sent = b"".join(chunks), False

        async def replay() -> dict:
            nonlocal sent
            if sent:
                return await receive()  # after the body: whatever the server says next (a disconnect)
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}

        await self.app(scope, replay, send)
