"""Tele selectors: which a_tele each UAV takes this tick (AgentConfig.tele_selector = ddqn | greedy | stay)."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from skylane.schemas import HAPS_NODE_ID, ObservationBatch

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
        haps = np.array(batch.haps_sinr_db, dtype=np.float64)
        cand[:, b] = np.where(np.isnan(haps), -np.inf, haps)
        cand[np.asarray(offloaded, dtype=bool), b] = -np.inf
        node = serving_nodes(batch)
        sinr = np.array(batch.sinr_db, dtype=np.float64)
        serving = np.where(np.isnan(sinr) | (node == -2), -np.inf, sinr)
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

    def select(self, uav_ids, states, mask, batch, offloaded) -> np.ndarray:
        out = np.zeros(len(uav_ids), dtype=np.int64)
        for learner, rows in self.pool.groups(uav_ids):
            out[rows] = learner.act(states[rows], mask[rows])
        return out
