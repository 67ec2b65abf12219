"""The agent host's per-tick arithmetic compiled with numba: the tele state and action mask of every UAV
(the layout documented in :mod:`.tele_state`), and the booking of a tick's reward vectors into the
directive epochs (:meth:`~skylane.uav_agent.host.AgentHost._book`).

Each was a dozen numpy calls on (n, …) arrays per tick, their cost almost all per-call overhead at n = 30;
one scalar loop over the rows replaces them. These kernels are the only code that computes these values.
Every function a kernel calls lives in this module: ``cache=True`` only notices edits to the defining file.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Rows of the ``link`` input of :func:`tele_rows`: SINR dB, rate b/s, weighted rate b/s, serving node, HAPS
#: SINR dB (the hint); NaN where the observation has None.
LINK_SINR, LINK_RATE, LINK_WR, LINK_NODE, LINK_HAPS_SINR = range(5)


@njit(cache=True)
def _sinr_scale(x: float) -> float:
    """clip((x + 10) / 40, 0, 1), with NaN (no link, no reading) → 0."""
    v = (x + 10.0) / 40.0
    if v != v:
        return 0.0
    return min(max(v, 0.0), 1.0)


@njit(cache=True)
def tele_rows(
    kin: np.ndarray,  # (n, 12) position, velocity, attitude, body rates
    kin_scale: np.ndarray,  # (12,) their divisors
    rpm: np.ndarray,  # (n, 4) the decoder's RPMs
    rpm_max: float,
    link: np.ndarray,  # (5, n) LINK_* rows
    offloaded: np.ndarray,  # (n,) bool
    n_bs: int,
    has_hints: bool,
    hint_sinr: np.ndarray,  # (n, B) best SINR per BS (dB), read when has_hints
    loads: np.ndarray,  # (B+1,) UAVs per node, read when has_hints
    quota: float,
    rate_scale: float,
    no_node: int,  # the serving node of a UAV in outage (NaN in link)
    haps_node: int,
    states: np.ndarray,  # (n, 25 + 3B) float32 out, zeroed by the caller
    mask: np.ndarray,  # (n, 2 + B) bool out
) -> None:
    n, b, last = kin.shape[0], n_bs, states.shape[1] - 1
    base = 19 + b + 2
    for i in range(n):
        for j in range(12):
            states[i, j] = kin[i, j] / kin_scale[j]
        for j in range(4):
            states[i, 12 + j] = rpm[i, j] / rpm_max
        states[i, 16] = _sinr_scale(link[LINK_SINR, i])
        for j in range(2):
            x = link[LINK_RATE + j, i]
            states[i, 17 + j] = (0.0 if x != x else x) / rate_scale
        x = link[LINK_NODE, i]
        node = no_node if x != x else int(x)
        # one-hot column: BS b → b, HAPS → B, outage → B+1
        if node == haps_node:
            col = b
        elif node < 0:
            col = b + 1
        else:
            col = min(node, b + 1)
        states[i, 19 + col] = 1.0
        if has_hints:
            for j in range(b):
                states[i, base + j] = _sinr_scale(hint_sinr[i, j])
            states[i, base + b] = _sinr_scale(link[LINK_HAPS_SINR, i])  # None → 0 as −40 dB
            for j in range(b + 1):
                states[i, base + b + 1 + j] = loads[j] / quota
            states[i, last] = 1.0
        states[i, last - 1] = 1.0 if offloaded[i] else 0.0
        # no 'handover' to the serving BS, no 'request HAPS' while on it or while offloaded
        for j in range(b + 2):
            mask[i, j] = True
        if 0 <= node < b:
            mask[i, 1 + node] = False
        if node == haps_node or offloaded[i]:
            mask[i, b + 1] = False


@njit(cache=True)
def book_rows(
    rows: np.ndarray,  # (n,) int64 host rows of the rewards
    r: np.ndarray,  # (n, 4) reward vectors
    scalar: np.ndarray,  # (n,) w·R
    rho: float,
    ep_tick: np.ndarray,  # (N,) int64 epoch start, −1 before the first
    ep_rsum: np.ndarray,  # (N, 4) in/out
    ep_n: np.ndarray,  # (N,) int64 in/out
    ep_reflected: np.ndarray,  # (N,) bool
    bad: np.ndarray,  # (n,) int64 out: indices b to reflect on, first ``return`` of them
) -> int:
    """Add r[b] to the open epoch of rows[b]; list the b with w·R < ρ whose epoch is open and unreflected."""
    n_bad = 0
    for b in range(rows.shape[0]):
        i = rows[b]
        if ep_tick[i] < 0:
            continue
        for j in range(4):
            ep_rsum[i, j] += r[b, j]
        ep_n[i] += 1
        if scalar[b] < rho and not ep_reflected[i]:
            bad[n_bad] = b
            n_bad += 1
    return n_bad


def warm_up(n_bs: int) -> None:
    """Load (or compile) both kernels with the argument types of a host's calls, at episode set-up rather
    than on its first tick (a cold compile takes seconds: past any decision deadline)."""
    book_rows(
        np.zeros(1, dtype=np.int64), np.zeros((1, 4)), np.zeros(1), -10.0, np.full(1, -1, dtype=np.int64),
        np.zeros((1, 4)), np.zeros(1, dtype=np.int64), np.zeros(1, dtype=bool), np.empty(1, dtype=np.int64),
    )  # fmt: skip
    tele_rows(
        np.zeros((1, 12)), np.ones(12), np.zeros((1, 4)), 1.0, np.zeros((5, 1)), np.zeros(1, dtype=bool), n_bs, True,
        np.zeros((1, n_bs)), np.zeros(n_bs + 1), 1.0, 1.0, -2, -1, np.zeros((1, 25 + 3 * n_bs), dtype=np.float32),
        np.empty((1, 2 + n_bs), dtype=bool),
    )  # fmt: skip
