"""Association bookkeeping: quota-limited grants (compiled), attaching unserved UAVs, overflow.

Nodes inside the library are slots of the loads layout (:mod:`skylane.schemas.nodes`): 0..B−1 the BSs, B the
HAPS, ``NO_NODE`` no node.
Quota rule used everywhere: a request for node c is granted only while c has a free slot counted at the
start of the operation (Q_c − n_c); a slot freed by a UAV leaving c in the same operation becomes free
for the next tick. That keeps n_c ≤ Q_c exactly, with no order-dependent reuse of freed slots.
"""

from __future__ import annotations

import numpy as np

from .compiled import grant_by_quota_kernel


def grant_by_quota(targets: np.ndarray, priority: np.ndarray, free_slots: np.ndarray) -> np.ndarray:
    """Which of K requests are granted: per target node, the ``free_slots[c]`` highest-priority ones (equal
    priorities in request order). targets: (K,) node indices; priority: (K,) float, higher first; free_slots:
    (C,) int ≥ 0. Returns (K,) bool. Compiled (:func:`.compiled.grant_by_quota_kernel`, which the tele kernel
    calls too)."""
    return grant_by_quota_kernel(
        np.asarray(targets, dtype=np.int64),
        np.asarray(priority, dtype=np.float64),
        np.asarray(free_slots, dtype=np.int64),
    )


def node_loads(serving: np.ndarray, n_nodes: int) -> np.ndarray:
    """(n_nodes,) number of UAVs per node slot; ``serving`` (M,) slots, NO_NODE (< 0) for none."""
    return np.bincount(serving[serving >= 0], minlength=n_nodes)


def attach_to_bs(
    serving: np.ndarray, pending: np.ndarray, bs_score: np.ndarray, loads: np.ndarray, quota: int
) -> np.ndarray:
    """Attach ``pending`` UAVs to their best BS that has room, in rounds; updates ``serving``/``loads`` in place.

    bs_score: (M, B) higher = better (SINR). Each round either places every pending UAV or fills at least
    one BS, so there are at most B rounds. Returns the UAVs still pending.
    """
    n_bs = bs_score.shape[1]
    for _ in range(n_bs):
        if pending.size == 0:
            break
        free = np.maximum(quota - loads[:n_bs], 0)
        if not free.any():
            break
        sc = np.where(free > 0, bs_score[pending], -np.inf)
        tgt = np.argmax(sc, axis=1)
        ok = grant_by_quota(tgt, sc[np.arange(pending.size), tgt], free)
        serving[pending[ok]] = tgt[ok]
        loads[:n_bs] += np.bincount(tgt[ok], minlength=n_bs)
        pending = pending[~ok]
    return pending


def attach_to_haps(
    serving: np.ndarray, pending: np.ndarray, eligible: np.ndarray, loads: np.ndarray, quota: int, haps: int
) -> np.ndarray:
    """Attach eligible pending UAVs (in the given order) to the HAPS while it has room. Returns the rest."""
    free = max(quota - int(loads[haps]), 0)
    if free == 0:
        return pending
    ok = eligible[pending]
    ok &= np.cumsum(ok) <= free
    serving[pending[ok]] = haps
    loads[haps] += int(ok.sum())
    return pending[~ok]


def attach_overflow(
    serving: np.ndarray, pending: np.ndarray, node_score: np.ndarray, allowed: np.ndarray, loads: np.ndarray
) -> None:
    """Soft quota: each pending UAV joins the least-loaded allowed node (ties: best score), beyond Q_c.

    node_score, allowed: (M, C). Only reached when every node is full, so the loop is over the few UAVs
    that overflow, not over all UAVs.
    """
    for m in pending:
        cand = np.flatnonzero(allowed[m])
        if cand.size == 0:
            continue
        least = cand[loads[cand] == loads[cand].min()]
        c = least[np.argmax(node_score[m, least])]
        serving[m] = c
        loads[c] += 1
