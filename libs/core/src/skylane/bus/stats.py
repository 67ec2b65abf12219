"""Message counters kept by a bus and reported in a service's health."""

from __future__ import annotations

import threading
from collections import Counter
from dataclasses import dataclass, field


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
