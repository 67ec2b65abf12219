"""Dropping the per-episode state of episodes whose sim is gone (issue 18, fault 2).

The channel, the agent hosts and haps-meta keep state for every episode they serve until the sim's end
request. A sim that dies (or a restarted one, which knows nothing of its predecessor's episodes) never sends
it, and that state would stay for the life of the service. An :class:`EpisodeJanitor` asks the sims about
the episodes its service holds (``keys.ctl('status')`` to every sim) when a sim's liveliness token leaves and
every ``period_s``, and ends (``end(episode, reason)``) the ones no sim knows any more in two sweeps in a row
(``confirm_s`` apart), or that a sim reports finished (a lost end request).

It only acts once it has seen a sim: episodes run without a sim service (the lab's in-process runners drive
:class:`~skylane.sim.episode.EpisodeRunner` themselves) are never touched. A sim that does not answer in time
is not taken for a dead one.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from skylane.bus import Bus, BusError, LiveSet, RemoteError
from skylane.schemas import EpisodeQuery, EpisodeState, EpisodeStatus, keys

log = logging.getLogger("skylane.runtime.janitor")

_FINAL = {EpisodeState.completed, EpisodeState.failed, EpisodeState.stopped, EpisodeState.interrupted}


class EpisodeJanitor:
    """``EpisodeJanitor(bus, episodes, end).start()``: ``episodes()`` lists the ids the service holds,
    ``end(episode_id, reason)`` drops one. ``close()`` stops it."""

    def __init__(
        self,
        bus: Bus,
        episodes: Callable[[], list[str]],
        end: Callable[[str, str], None],
        *,
        period_s: float = 30.0,
        query_timeout_s: float = 2.0,
        confirm_s: float = 3.0,
    ) -> None:
        self.bus, self.episodes, self.end = bus, episodes, end
        self.period_s, self.query_timeout_s, self.confirm_s = period_s, query_timeout_s, confirm_s
        self.dropped = 0
        self._suspects: set[str] = set()
        self._seen_sim = False
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> EpisodeJanitor:
        self._sims = LiveSet(self.bus, keys.alive_all("sim")).start()
        self._sims.on_leave(self._sim_left)
        self._thread = threading.Thread(target=self._loop, name="episode-janitor", daemon=True)
        self._thread.start()
        return self

    def _sim_left(self, _key: str) -> None:
        self._seen_sim = True
        self._wake.set()

    def close(self) -> None:
        self._stop.set()
        self._wake.set()

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(self.period_s)
            self._wake.clear()
            if self._stop.is_set():
                return
            try:
                self.sweep()
            except Exception:  # the janitor must outlive a closing bus or a bad answer
                log.exception("episode sweep failed")

    def sweep(self) -> list[str]:
        """One pass; the episodes it ended."""
        self._seen_sim = self._seen_sim or bool(self._sims.snapshot())
        if not self._seen_sim:
            return []
        ended, suspects = [], set()
        for ep in self.episodes():
            try:
                replies = self.bus.request_all(
                    keys.ctl("status"), EpisodeQuery(episode_id=ep), EpisodeStatus, self.query_timeout_s
                )
            except BusError:
                return ended
            statuses = [r for _k, r in replies if isinstance(r, EpisodeStatus)]
            if statuses:
                if all(s.state in _FINAL for s in statuses):
                    ended.append((ep, f"its sim reports it {statuses[0].state.value}"))
                continue
            if any(not isinstance(r, RemoteError) for _k, r in replies):
                continue  # a sim that did not answer in time: ask again later
            if ep in self._suspects:
                ended.append((ep, "no sim knows the episode any more (its sim is gone)"))
            else:
                suspects.add(ep)
        self._suspects = suspects
        if suspects:  # confirmed by a second pass after confirm_s (a restarting sim has announced itself by then)
            t = threading.Timer(self.confirm_s, self._wake.set)
            t.daemon = True
            t.start()
        for ep, why in ended:
            log.warning("dropping the state of an orphaned episode", extra={"episode": ep, "reason": why})
            try:
                self.end(ep, why)
                self.dropped += 1
            except Exception:
                log.exception("could not drop an episode", extra={"episode": ep})
        return [ep for ep, _ in ended]
