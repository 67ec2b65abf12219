"""Tele selectors: which a_tele each UAV takes this tick (AgentConfig.tele_selector = ddqn | greedy | stay)."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from skylane.schemas import HAPS_NODE_ID, UavObservation
from skylane.schemas.agent import TeleHints

from .ddqn import DdqnPool


class TeleSelector(Protocol):
    label: str

    def select(
        self,
        uav_ids: list[int],
        states: np.ndarray,
        mask: np.ndarray,
        observations: list[UavObservation],
        hints: list[TeleHints] | None,
        offloaded: np.ndarray,
    ) -> np.ndarray:
        """Action indices (n,) for states (n, d) with allowed-action mask (n, 2+B)."""
        ...


class StaySelector:
    """Never asks for a switch: the channel's own association (and the HAPS directives) decide."""

    label = "stay"

    def select(self, uav_ids, states, mask, observations, hints, offloaded) -> np.ndarray:
        return np.zeros(len(uav_ids), dtype=np.int64)


class GreedySelector:
    """Switch to the best-SINR node (BSs, and the HAPS unless offloaded) when it beats the serving link by
    ``hysteresis_db``; in outage, take the best node. Without TeleHints it stays."""

    label = "greedy"

    def __init__(self, n_bs: int, hysteresis_db: float = 3.0) -> None:
        self.n_bs, self.hysteresis_db = n_bs, hysteresis_db

    def select(self, uav_ids, states, mask, observations, hints, offloaded) -> np.ndarray:
        n, b = len(uav_ids), self.n_bs
        if hints is None or n == 0:
            return np.zeros(n, dtype=np.int64)
        cand = np.full((n, b + 1), -np.inf)
        for i, h in enumerate(hints):
            k = min(len(h.best_sinr_db_per_bs), b)
            cand[i, :k] = h.best_sinr_db_per_bs[:k]
            if h.haps_sinr_db is not None:
                cand[i, b] = h.haps_sinr_db
        cand[np.asarray(offloaded, dtype=bool), b] = -np.inf
        serving = np.asarray(
            [-np.inf if o.sinr_db is None or o.serving_node is None else o.sinr_db for o in observations]
        )
        node = np.asarray([-2 if o.serving_node is None else o.serving_node for o in observations])
        best = cand.argmax(axis=1)
        best_val = cand[np.arange(n), best]
        on_best = np.where(best == b, node == HAPS_NODE_ID, node == best)
        switch = np.isfinite(best_val) & ~on_best & (best_val > serving + self.hysteresis_db)
        action = np.where(best == b, b + 1, best + 1)
        return np.where(switch, action, 0).astype(np.int64)


class DdqnSelector:
    """argmax_a Q(s, a) (ε-greedy in train mode) over the allowed actions; one forward per learner."""

    label = "ddqn"

    def __init__(self, pool: DdqnPool) -> None:
        self.pool = pool

    def select(self, uav_ids, states, mask, observations, hints, offloaded) -> np.ndarray:
        out = np.zeros(len(uav_ids), dtype=np.int64)
        for learner, rows in self.pool.groups(uav_ids):
            out[rows] = learner.act(states[rows], mask[rows])
        return out
