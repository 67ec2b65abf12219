"""Who is alive, kept current by a liveliness subscriber.

A one-shot liveliness query (``Bus.alive``) routed through a router can answer with an empty list for a
session that has only just joined, while the tokens exist; a subscriber with history sees every join
and leave. Long-lived readers (the sim's host pool, the gateway's /health) use this set.

Under ``skylane/alive`` only well-formed keys (``keys.is_alive_key``) are kept: a token with a malformed
key (a foreign or buggy client's) is ignored and counted (``ignored``, the last few in ``ignored_keys``),
so no reader has to cope with it.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

from skylane.schemas import keys

from .session import Bus


class LiveSet:
    """The liveliness keys under ``key_expr``: ``LiveSet(bus).start()``, then ``snapshot()``."""

    def __init__(self, bus: Bus, key_expr: str = keys.alive_all()) -> None:
        self.bus = bus
        self.key_expr = key_expr
        self._keys: set[str] = set()
        self._cond = threading.Condition()
        self._on_leave: list[Callable[[str], None]] = []
        self._checked = key_expr.startswith(f"{keys.ROOT}/alive")
        self.ignored = 0
        self.ignored_keys: deque[str] = deque(maxlen=5)

    def start(self) -> LiveSet:
        self.bus.watch_liveliness(self.key_expr, self._join, self._leave, history=True)
        return self

    def on_leave(self, callback: Callable[[str], None]) -> None:
        """Also call ``callback(key)`` whenever a token vanishes."""
        self._on_leave.append(callback)

    def remove_on_leave(self, callback: Callable[[str], None]) -> None:
        if callback in self._on_leave:
            self._on_leave.remove(callback)

    def _join(self, key: str) -> None:
        if self._checked and not keys.is_alive_key(key):
            with self._cond:
                self.ignored += 1
                self.ignored_keys.append(key[:200])
            return
        with self._cond:
            self._keys.add(key)
            self._cond.notify_all()

    def _leave(self, key: str) -> None:
        if self._checked and not keys.is_alive_key(key):
            return
        with self._cond:
            self._keys.discard(key)
            self._cond.notify_all()
        for cb in list(self._on_leave):
            cb(key)

    def snapshot(self) -> list[str]:
        with self._cond:
            return sorted(self._keys)

    def wait_for(self, predicate: Callable[[set[str]], bool], timeout_s: float) -> bool:
        """Block until ``predicate(current keys)`` holds or the timeout passes; return whether it held."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not predicate(self._keys):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
            return True
