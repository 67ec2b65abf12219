"""Keeping the registry true to the sims: no episode stays "running" after its sim is gone (issue 18, fault 2).

The registry follows each episode's status messages, but a message can be missed (a gateway frozen through the
final status), never come (a sim killed mid-episode) or be forged (any client can publish on the status key).
The reconciler therefore asks the sims themselves (``keys.ctl('status')`` to every sim, target ALL) about every
episode the registry holds as running:

* a sim answers with the episode's status: the registry takes it (a final one ends the episode there, frees
  its slot and releases its recorder);
* no sim knows the episode (a sim that restarted answers "unknown episode"; with none alive nobody answers)
  for ``LOST_AFTER_S`` (1 s): the episode is marked **failed, "sim lost"**, with what was seen;
* a sim does not answer in time: nothing is concluded (a busy sim is not a dead one); its liveliness decides.

It runs every ``period_s`` and at once when a sim's liveliness token leaves or a final status arrives over
pub/sub (which is only believed once a sim confirms it). With the bus's 2 s lease a frozen sim is seen gone
within ~2 s, a killed one at once, so a lost episode is marked within the issue's 5 s.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from skylane.bus import Bus, BusError, LiveSet, RemoteError, RequestTimeout
from skylane.schemas import EpisodeQuery, EpisodeState, EpisodeStatus, keys

from .registry import FINAL, EpisodeRegistry

log = logging.getLogger("skylane.gateway.reconcile")

#: Seconds an episode must stay unknown to every sim (asked at least twice) before it is declared lost: a
#: sim may answer "unknown" for a moment around an episode's start.
LOST_AFTER_S = 1.0


class Reconciler:
    """``Reconciler(bus, registry, apply, fail).start()``; ``check(ep)`` reconciles one episode now.

    ``apply(status)`` hands a sim's own status of an episode to the manager; ``fail(ep, reason)`` ends an
    episode no sim runs any more. Queued episodes (a launch in progress) are left to the launch."""

    def __init__(
        self,
        bus: Bus,
        registry: EpisodeRegistry,
        apply: Callable[[EpisodeStatus], None],
        fail: Callable[[str, str], None],
        *,
        period_s: float = 1.0,
        query_timeout_s: float = 1.5,
        stale_queued_s: float = 30.0,
    ) -> None:
        self.bus, self.registry, self.apply, self.fail = bus, registry, apply, fail
        self.period_s, self.query_timeout_s, self.stale_queued_s = period_s, query_timeout_s, stale_queued_s
        self.stats = {"reconciled": 0, "lost": 0, "unconfirmed_finals": 0}
        self._unknown: dict[str, float] = {}  # episode → when no sim first knew it
        self._confirm: set[str] = set()
        self._confirm_lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()  # one reconciliation at a time
        self._thread: threading.Thread | None = None
        self._sims: LiveSet | None = None

    def start(self) -> Reconciler:
        self._sims = LiveSet(self.bus, keys.alive_all("sim")).start()
        self._sims.on_leave(lambda _k: self.wake())
        self._thread = threading.Thread(target=self._loop, name="gateway-reconcile", daemon=True)
        self._thread.start()
        return self

    def wake(self) -> None:
        self._wake.set()

    def confirm(self, ep: str) -> None:
        """A final status of ``ep`` came over pub/sub: ask its sim now (and take its metrics even if the
        registry already holds the episode as finished)."""
        with self._confirm_lock:
            self._confirm.add(ep)
        self._wake.set()

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(2.0)

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(self.period_s)
            self._wake.clear()
            if self._stop.is_set():
                return
            try:
                self.check_all()
            except Exception:  # the loop must outlive any one bad answer or a closing bus
                log.exception("reconciliation failed")

    def check_all(self) -> None:
        """Every running episode, and any queued one whose launch has hung (older than ``stale_queued_s``)."""
        with self._confirm_lock:
            confirm, self._confirm = self._confirm, set()
        for ep in sorted(confirm):
            self.check(ep, refresh=True)
        now = time.time()
        for rec in self.registry.unfinished():
            if rec.state is EpisodeState.running or now - rec.created_at > self.stale_queued_s:
                self.check(rec.id)

    def check(self, ep: str, refresh: bool = False) -> EpisodeState | None:
        """Ask every sim about ``ep`` and act on the answers; the state the registry holds after. ``refresh``:
        also for an episode already finished in the registry (a sim's final status then brings its metrics)."""
        with self._lock:
            rec = self.registry.get(ep)
            if rec is None or (rec.state in FINAL and not refresh):
                return rec.state if rec else None
            try:
                replies = self.bus.request_all(
                    keys.ctl("status"), EpisodeQuery(episode_id=ep), EpisodeStatus, self.query_timeout_s
                )
            except BusError as exc:  # the bus itself failed (closing): conclude nothing
                log.warning("status query failed", extra={"episode": ep, "error": str(exc)})
                return rec.state
            self.stats["reconciled"] += 1
            statuses = [r for _k, r in replies if isinstance(r, EpisodeStatus) and r.episode_id == ep]
            if statuses:
                self._unknown.pop(ep, None)
                final = [s for s in statuses if s.state in FINAL]
                if final or rec.state not in FINAL:
                    self.apply(final[0] if final else max(statuses, key=lambda s: s.tick))
                return self.registry.get(ep).state  # type: ignore[union-attr]
            if rec.state in FINAL:
                return rec.state
            if any(isinstance(r, RequestTimeout) for _k, r in replies):
                return rec.state  # a sim is there but slow: its liveliness will tell
            unknown = [r.detail for _k, r in replies if isinstance(r, RemoteError)]
            first = self._unknown.setdefault(ep, time.monotonic())
            if time.monotonic() - first < LOST_AFTER_S:
                t = threading.Timer(LOST_AFTER_S, self._wake.set)  # look again then, not a whole period later
                t.daemon = True
                t.start()
                return rec.state
            self._unknown.pop(ep, None)
            sims = self._sims.snapshot() if self._sims is not None else []
            why = (
                f"sim lost: no live sim knows the episode ({'; '.join(unknown)[:200]})"
                if unknown
                else f"sim lost: no sim answers for the episode ({len(sims)} sim(s) alive)"
            )
            self.stats["lost"] += 1
            log.warning("episode lost with its sim", extra={"episode": ep, "reason": why})
            self.fail(ep, why)
            return EpisodeState.failed
