"""Who is alive on the bus, kept current by a liveliness subscriber.

A one-shot liveliness query (``Bus.alive``) through a router intermittently answers with an empty list
while tokens exist (reproduced just after a service started); a subscriber with history
sees every join and leave, so the gateway's ``/health`` reads this set instead.
"""

from __future__ import annotations

import threading

from skylane.bus import Bus
from skylane.schemas import keys


class LiveSet:
    """The liveliness keys under ``skylane/alive/**``: ``LiveSet(bus).start()``, then ``snapshot()``."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self._keys: set[str] = set()
        self._lock = threading.Lock()

    def start(self) -> LiveSet:
        self.bus.watch_liveliness(keys.alive_all(), self._join, self._leave, history=True)
        return self

    def _join(self, key: str) -> None:
        with self._lock:
            self._keys.add(key)

    def _leave(self, key: str) -> None:
        with self._lock:
            self._keys.discard(key)

    def snapshot(self) -> list[str]:
        with self._lock:
            return sorted(self._keys)
