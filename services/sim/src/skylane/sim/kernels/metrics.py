"""The metrics' per-tick reductions compiled: one call a tick instead of a dozen numpy reductions.

The sums are numpy's own (``np.add.reduce`` of float64: the identity 0.0 plus numpy's pairwise summation,
eight accumulators in blocks of up to 128 elements), so the episode metrics are the same bits as the numpy
code they replace (``tests/sim/test_metrics_kernel.py`` compares them with ``np.sum`` for every length up
to a few thousand, contiguous and strided).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: numpy's PW_BLOCKSIZE: below it the pairwise sum is one block of eight accumulators.
_BLOCK = 128


@njit(cache=True, fastmath=False)
def _block(a: np.ndarray, lo: int, n: int) -> float:
    """numpy's ``pairwise_sum`` of ``a[lo:lo + n]`` for n ≤ 128: one block of eight accumulators."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    stop = n - n % 8
    while i < stop:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True, fastmath=False)
def _pairwise(a: np.ndarray, lo: int, n: int) -> float:
    """numpy's ``pairwise_sum`` of ``a[lo:lo + n]`` (1-D float64): halves (a multiple of 8 on the left) down to
    blocks of ≤ 128, summed as left + right. The recursion walked with an explicit stack (numba's cache does
    not load recursive functions safely)."""
    if n <= _BLOCK:
        return _block(a, lo, n)
    st_lo = np.empty(64, dtype=np.int64)
    st_n = np.empty(64, dtype=np.int64)
    st_phase = np.empty(64, dtype=np.int64)  # 0: left half next, 1: right half next, 2: both summed
    vals = np.empty(64)
    sp = vp = 0
    st_lo[0], st_n[0], st_phase[0] = lo, n, 0
    sp = 1
    while sp > 0:
        t = sp - 1
        b, m = st_lo[t], st_n[t]
        if m <= _BLOCK:
            vals[vp] = _block(a, b, m)
            vp += 1
            sp -= 1
            continue
        n2 = m // 2
        n2 -= n2 % 8
        if st_phase[t] == 0:
            st_phase[t] = 1
            st_lo[sp], st_n[sp], st_phase[sp] = b, n2, 0
            sp += 1
        elif st_phase[t] == 1:
            st_phase[t] = 2
            st_lo[sp], st_n[sp], st_phase[sp] = b + n2, m - n2, 0
            sp += 1
        else:
            vals[vp - 2] = vals[vp - 2] + vals[vp - 1]
            vp -= 1
            sp -= 1
    return vals[0]


@njit(cache=True, fastmath=False)
def np_sum(a: np.ndarray) -> float:
    """``float(np.sum(a))`` of a 1-D float64 array, the same bits (the identity 0.0, then the pairwise sum)."""
    return 0.0 + _pairwise(a, 0, a.shape[0])


@njit(cache=True, fastmath=False)
def tick_sums(
    rewards: np.ndarray,  # (M, 4)
    active: np.ndarray,  # (M,) bool
    rate_bps: np.ndarray,  # (M,)
    wr_bps: np.ndarray,  # (M,)
    handover: np.ndarray,  # (M,) bool
    returns: np.ndarray,  # (M, 4) the episode's returns so far: the tick's rewards are added in place
) -> tuple[int, float, float, float, float, int]:
    """(active UAVs, Σ R_tran, Σ R_tele, Σ rate, Σ WR, handovers) over the active UAVs, each sum as numpy
    sums the active rows in index order; ``returns += rewards`` where active (+0.0 elsewhere)."""
    m = active.shape[0]
    buf = np.empty((4, m))
    n = 0
    n_ho = 0
    for i in range(m):
        if active[i]:
            buf[0, n] = rewards[i, 0]
            buf[1, n] = rewards[i, 1]
            buf[2, n] = rate_bps[i]
            buf[3, n] = wr_bps[i]
            n += 1
            if handover[i]:
                n_ho += 1
            for c in range(4):
                returns[i, c] += rewards[i, c]
        else:
            for c in range(4):
                returns[i, c] += 0.0
    return (
        n,
        0.0 + _pairwise(buf[0], 0, n),
        0.0 + _pairwise(buf[1], 0, n),
        0.0 + _pairwise(buf[2], 0, n),
        0.0 + _pairwise(buf[3], 0, n),
        n_ho,
    )


@njit(cache=True, fastmath=False)
def node_changes(serving: np.ndarray, prev: np.ndarray, active: np.ndarray, no_node: int, haps: int) -> tuple[int, int]:
    """(handovers, vertical handovers): active UAVs whose serving node code changed between two states, both
    served (not ``no_node``); vertical when exactly one of the two is the HAPS."""
    n_all = 0
    n_vertical = 0
    for i in range(serving.shape[0]):
        s, p = serving[i], prev[i]
        if s != p and s != no_node and p != no_node and active[i]:
            n_all += 1
            if (s == haps) != (p == haps):
                n_vertical += 1
    return n_all, n_vertical
