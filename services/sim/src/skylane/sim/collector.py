"""No full garbage-collection pass inside a tick loop: what the episode set up is frozen out of the collector,
and full (generation-2) collections wait until no episode of this process is in its loop.

A full pass scans every tracked object that is not frozen; landing in a tick it stalls that tick for as long as
the scan takes (``bench/loop.py --m-sweep`` counts the passes that ran inside the tick loop). While held:

* everything alive when the first episode enters is frozen (``gc.freeze``: its objects live at least as
  long as the episode, so scanning them could free nothing);
* the collector's generation-2 threshold is raised to :data:`HELD_THRESHOLD` (no full pass is ever due
  within an episode), while the young generations are collected automatically as before, so short-lived
  reference cycles are still freed within the tick they die in.

Cycles that survive two young collections (promoted to generation 2) are freed only after the episode; the
objects frozen at entry are collectable again once the last holder leaves (``gc.unfreeze``). Holds nest and
may come from several episode threads at once (the sim service runs ``max_concurrent_episodes``).
"""

from __future__ import annotations

import gc
import threading
from types import TracebackType

#: Generation-2 threshold while held: full passes are due after this many generation-1 collections (~10⁹
#: allocations at the default thresholds), i.e. never within an episode.
HELD_THRESHOLD = 1_000_000

_lock = threading.Lock()
_holders = 0
_saved: tuple[int, int, int] | None = None


def hold() -> None:
    """Enter a held section (freeze what is alive on the first one; no full passes until the last release)."""
    global _holders, _saved
    with _lock:
        if _holders == 0:
            gc.freeze()
            _saved = gc.get_threshold()
            gc.set_threshold(_saved[0], _saved[1], HELD_THRESHOLD)
        _holders += 1


def release() -> None:
    """Leave a held section; the last one restores the thresholds and unfreezes (the collector then frees
    what the episodes left at its next full pass)."""
    global _holders, _saved
    with _lock:
        if _holders == 0:
            raise RuntimeError("collector.release() without a matching hold()")
        _holders -= 1
        if _holders == 0:
            assert _saved is not None
            gc.set_threshold(*_saved)
            _saved = None
            gc.unfreeze()


def holders() -> int:
    """How many held sections are open in this process."""
    return _holders


class Held:
    """``with Held():`` — :func:`hold` on entry, :func:`release` on exit."""

    def __enter__(self) -> Held:
        hold()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        release()
