"""Who is alive, kept current by a liveliness subscriber.

A one-shot liveliness query (``Bus.alive``) routed through a router can answer with an empty list for a
session that has only just joined, while the tokens exist; a subscriber with history sees every join
and leave. Long-lived readers (the sim's host pool, the gateway's /health) use this set.
"""

from __future__ import annotations

import threading
import time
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
        with self._cond:
            self._keys.add(key)
            self._cond.notify_all()

    def _leave(self, key: str) -> None:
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
