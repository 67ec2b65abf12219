"""Tele selectors: which a_tele each UAV takes this tick (AgentConfig.tele_selector = ddqn | greedy | stay |
external)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from skylane.schemas import ObservationBatch
from skylane.schemas.nodes import HAPS, NO_NODE

from .ddqn import DdqnPool
from .tele_state import hint_sinr, serving_nodes


class TeleSelector(Protocol):
    label: str

    def select(
        self, uav_ids: list[int], states: np.ndarray, mask: np.ndarray, batch: ObservationBatch, offloaded: np.ndarray
    ) -> np.ndarray:
        """Action indices (n,) for states (n, d) with allowed-action mask (n, 2+B)."""
        ...


class StaySelector:
    """Never asks for a switch: the channel's own association (and the HAPS directives) decide."""

    label = "stay"

    def select(self, uav_ids, states, mask, batch, offloaded) -> np.ndarray:
        return np.zeros(len(uav_ids), dtype=np.int64)


class GreedySelector:
    """Switch to the best-SINR node (BSs, and the HAPS unless offloaded) when it beats the serving link by
    ``hysteresis_db``; in outage, take the best node. Without TeleHints it stays."""

    label = "greedy"

    def __init__(self, n_bs: int, hysteresis_db: float = 3.0) -> None:
        self.n_bs, self.hysteresis_db = n_bs, hysteresis_db

    def select(self, uav_ids, states, mask, batch: ObservationBatch, offloaded) -> np.ndarray:
        n, b = len(uav_ids), self.n_bs
        if not batch.has_hints or n == 0:
            return np.zeros(n, dtype=np.int64)
        cand = np.full((n, b + 1), -np.inf)
        cand[:, :b] = hint_sinr(batch, b, pad=-np.inf)
        haps = batch.haps_sinr_db
        cand[:, b] = np.where(np.isnan(haps), -np.inf, haps)
        cand[np.asarray(offloaded, dtype=bool), b] = -np.inf
        node = serving_nodes(batch)
        sinr = batch.sinr_db
        serving = np.where(np.isnan(sinr) | (node == NO_NODE), -np.inf, sinr)
        best = cand.argmax(axis=1)
        best_val = cand[np.arange(n), best]
        on_best = np.where(best == b, node == HAPS, node == best)
        switch = np.isfinite(best_val) & ~on_best & (best_val > serving + self.hysteresis_db)
        action = np.where(best == b, b + 1, best + 1)
        return np.where(switch, action, 0).astype(np.int64)


class DdqnSelector:
    """argmax_a Q(s, a) (ε-greedy in train mode) over the allowed actions; one forward per learner."""

    label = "ddqn"

    def __init__(self, pool: DdqnPool) -> None:
        self.pool = pool

    def select(self, uav_ids, states, mask, batch, offloaded) -> np.ndarray:
        if self.pool.shared and uav_ids:  # one learner for every row: no gather and scatter
            return np.asarray(self.pool.learner(uav_ids[0]).act(states, mask), dtype=np.int64)
        out = np.zeros(len(uav_ids), dtype=np.int64)
        for learner, rows in self.pool.groups(uav_ids):
            out[rows] = learner.act(states[rows], mask[rows])
        return out


@dataclass(frozen=True)
class TeleRequest:
    """One tick's tele decision, handed from the thread inside ``AgentHost.act`` to whoever decides.

    ``states``: (n, tele_state_dim(B)) float32; ``mask``: (n, 2+B) bool; rows follow ``batch.uav_ids``."""

    batch: ObservationBatch
    states: np.ndarray
    mask: np.ndarray


class ExternalSelector:
    """The actions come from outside the host (an RL environment's ``step()``, skylane.lab.env).

    ``select`` hands a :class:`TeleRequest` to ``deliver`` and blocks until :meth:`answer` gives that tick's
    actions: the episode runner's thread is inside ``AgentHost.act`` meanwhile, so the closed loop waits for
    the decision exactly as it waits for a DDQN forward. Only the episode named by :meth:`open` is served;
    any other batch, and every tick after :meth:`release` or after an answer took longer than ``timeout_s``
    (``expired``), gets 'stay' at once, so a stopped or abandoned episode can always run to its end.
    """

    label = "external"

    def __init__(self, deliver: Callable[[TeleRequest], None], timeout_s: float) -> None:
        self.deliver, self.timeout_s = deliver, timeout_s
        self._cv = threading.Condition()
        self._episode: str | None = None
        self._pending: int | None = None  # the tick whose answer select() waits for
        self._answer: np.ndarray | None = None
        self.expired = False

    def open(self, episode_id: str) -> None:
        """Serve ``episode_id`` from now on."""
        with self._cv:
            self._episode, self._pending, self._answer, self.expired = episode_id, None, None, False

    def release(self) -> None:
        """Stop serving: a select() waiting now, and every later one, returns 'stay'."""
        with self._cv:
            self._episode = None
            self._cv.notify_all()

    def answer(self, tick: int, actions: np.ndarray) -> None:
        """The actions (n,) int64 for the request of ``tick``; RuntimeError when none is waiting for them."""
        with self._cv:
            if self._pending != tick:
                raise RuntimeError(f"no tele decision pending for tick {tick} (pending: {self._pending})")
            self._answer = np.asarray(actions, dtype=np.int64)
            self._cv.notify_all()

    def finals(self, batch: ObservationBatch) -> None:
        """A batch with only the last rewards of UAVs that stopped flying (the episode's end): handed on
        as a request with no rows, answered by nobody (there is nothing to decide)."""
        with self._cv:
            if batch.episode_id != self._episode or self.expired:
                return
        self.deliver(TeleRequest(batch, np.zeros((0, 0), dtype=np.float32), np.zeros((0, 0), dtype=bool)))

    def select(self, uav_ids, states, mask, batch: ObservationBatch, offloaded) -> np.ndarray:
        stay = np.zeros(len(uav_ids), dtype=np.int64)
        with self._cv:
            if batch.episode_id != self._episode or self.expired:
                return stay
            self._pending, self._answer = batch.tick, None
        self.deliver(TeleRequest(batch, states, mask))
        with self._cv:
            served = batch.episode_id
            got = self._cv.wait_for(lambda: self._answer is not None or self._episode != served, self.timeout_s)
            actions, self._pending, self._answer = self._answer, None, None
            if not got:
                self.expired = True
        return stay if actions is None else actions
