"""Message counters kept by a bus and reported in a service's health.

The per-key rejection counts are bounded (``MAX_KEYS`` keys, each cut to ``MAX_KEY_CHARS``): a client that
sends garbage on thousands of keys grows one "(other keys)" count, not the health report (5,000 keys made a
199 kB report, issue 18 item 7)."""

from __future__ import annotations

import threading
from collections import Counter
from dataclasses import dataclass, field

#: Keys counted one by one in ``rejected_by_key``; rejections on further keys go to ``OTHER_KEYS``.
MAX_KEYS = 32
MAX_KEY_CHARS = 200
OTHER_KEYS = "(other keys)"


@dataclass
class BusStats:
    messages_in: int = 0
    messages_out: int = 0
    rejected: int = 0
    errors: int = 0
    last_error: str | None = None
    rejected_by_key: Counter = field(default_factory=Counter)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def inc_in(self) -> None:
        with self._lock:
            self.messages_in += 1

    def inc_out(self, n: int = 1) -> None:
        with self._lock:
            self.messages_out += n

    def reject(self, key: str, why: str) -> None:
        with self._lock:
            self.rejected += 1
            key = key[:MAX_KEY_CHARS]
            if key not in self.rejected_by_key and len(self.rejected_by_key) >= MAX_KEYS:
                key = OTHER_KEYS
            self.rejected_by_key[key] += 1
            self.last_error = f"rejected on {key}: {why}"[:500]

    def error(self, where: str, why: str) -> None:
        with self._lock:
            self.errors += 1
            self.last_error = f"error in {where}: {why}"[:500]

    def snapshot(self) -> dict:
        with self._lock:
            return {
                "messages_in": self.messages_in,
                "messages_out": self.messages_out,
                "rejected": self.rejected,
                "errors": self.errors,
                "last_error": self.last_error,
                "rejected_by_key": dict(self.rejected_by_key),
            }
