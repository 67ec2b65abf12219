"""Neighbour search: the pairs of active UAVs closer than a radius, found through a uniform grid of cells at
least one radius wide, so the work grows with the UAVs and the pairs near each other, not with M².

Each active UAV is binned by its cell (a counting sort into a cell table over the UAVs' bounding box); a
UAV's partners can only lie in its own cell or the 26 around it, so only those are visited. The pairs come
out in the order of the all-pairs double loop they replace (i ascending, then j), distances as
``sqrt(Σ (p_i − p_j)²)`` compared with ``< radius`` (tested equal to the numpy distance matrix).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: The grid has at most this many cells per binned UAV (at least 64 cells in all): where the UAVs are spread
#: so thinly that radius-wide cells would be more, the cells are widened (a cell may always be wider than
#: the radius), so the cell table stays O(M).
_CELLS_PER_UAV = 8


@njit(cache=True, fastmath=False)
def pairs_within(pos: np.ndarray, active: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(pairs (K, 2) int64 rows (i, j), i < j, both active, in lexicographic order; distances (K,)) of the
    pairs closer than ``radius`` among positions (M, 3)."""
    ids = np.empty(pos.shape[0], dtype=np.int64)
    n = 0
    for i in range(pos.shape[0]):  # a non-finite position is near nothing (its distances compare False)
        if active[i] and np.isfinite(pos[i, 0]) and np.isfinite(pos[i, 1]) and np.isfinite(pos[i, 2]):
            ids[n] = i
            n += 1
    if n < 2 or not radius > 0.0:
        return np.empty((0, 2), dtype=np.int64), np.empty(0)
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for a in range(n):
        for c in range(3):
            x = pos[ids[a], c]
            lo[c] = min(lo[c], x)
            hi[c] = max(hi[c], x)
    # cells of one radius, widened until the table has at most max(64, 8n) cells
    limit = max(64, _CELLS_PER_UAV * n)
    cell = radius
    dims = np.empty(3, dtype=np.int64)
    while True:
        total = 1.0
        for c in range(3):
            total *= math.floor((hi[c] - lo[c]) / cell) + 1.0
        if total <= limit:
            break
        cell *= 1.26
    for c in range(3):
        dims[c] = int((hi[c] - lo[c]) / cell) + 1
    n_cells = dims[0] * dims[1] * dims[2]
    coords = np.empty((n, 3), dtype=np.int64)
    start = np.zeros(n_cells + 1, dtype=np.int64)
    cell_of = np.empty(n, dtype=np.int64)
    for a in range(n):
        for c in range(3):
            coords[a, c] = min(int((pos[ids[a], c] - lo[c]) / cell), dims[c] - 1)
        key = (coords[a, 0] * dims[1] + coords[a, 1]) * dims[2] + coords[a, 2]
        cell_of[a] = key
        start[key + 1] += 1
    for k in range(n_cells):
        start[k + 1] += start[k]
    # members of each cell in ascending UAV order (a counting sort, filled in index order)
    members = np.empty(n, dtype=np.int64)
    fill = start[:-1].copy()
    for a in range(n):
        members[fill[cell_of[a]]] = ids[a]
        fill[cell_of[a]] += 1
    cap = max(16, 4 * n)
    out_i = np.empty(cap, dtype=np.int64)
    out_j = np.empty(cap, dtype=np.int64)
    out_d = np.empty(cap)
    row_j = np.empty(n, dtype=np.int64)
    row_d = np.empty(n)
    # a squared distance below this may be a pair (the exact test, sqrt(d²) < radius, follows); above, never
    r2_hi = radius * radius * (1.0 + 1e-9)
    k = 0
    for a in range(n):
        i = ids[a]
        p0, p1, p2 = pos[i, 0], pos[i, 1], pos[i, 2]
        # offsets of the UAV inside its cell, from the cell's low corner: a neighbouring cell whose box is
        # farther than the radius is skipped
        q0 = p0 - lo[0] - coords[a, 0] * cell
        q1 = p1 - lo[1] - coords[a, 1] * cell
        q2 = p2 - lo[2] - coords[a, 2] * cell
        cnt = 0
        for ox in range(-1, 2):
            cx = coords[a, 0] + ox
            if cx < 0 or cx >= dims[0]:
                continue
            g0 = q0 if ox < 0 else (cell - q0 if ox > 0 else 0.0)
            for oy in range(-1, 2):
                cy = coords[a, 1] + oy
                if cy < 0 or cy >= dims[1]:
                    continue
                g1 = q1 if oy < 0 else (cell - q1 if oy > 0 else 0.0)
                for oz in range(-1, 2):
                    cz = coords[a, 2] + oz
                    if cz < 0 or cz >= dims[2]:
                        continue
                    g2 = q2 if oz < 0 else (cell - q2 if oz > 0 else 0.0)
                    if g0 * g0 + g1 * g1 + g2 * g2 > r2_hi:
                        continue
                    key = (cx * dims[1] + cy) * dims[2] + cz
                    b, e = start[key], start[key + 1]
                    while b < e and members[b] <= i:  # only the partners after i (ascending in the cell)
                        b += 1
                    for t in range(b, e):
                        j = members[t]
                        e0 = p0 - pos[j, 0]
                        e1 = p1 - pos[j, 1]
                        e2 = p2 - pos[j, 2]
                        d2 = e0 * e0 + e1 * e1 + e2 * e2
                        if d2 < r2_hi:
                            d = math.sqrt(d2)
                            if d < radius:
                                row_j[cnt] = j
                                row_d[cnt] = d
                                cnt += 1
        if cnt == 0:
            continue
        if k + cnt > cap:
            cap = max(2 * cap, k + cnt)
            out_i = np.concatenate((out_i[:k], np.empty(cap - k, dtype=np.int64)))
            out_j = np.concatenate((out_j[:k], np.empty(cap - k, dtype=np.int64)))
            out_d = np.concatenate((out_d[:k], np.empty(cap - k)))
        if cnt > 24:  # ascending j (the partners arrive as ascending runs, one per cell)
            srt = np.argsort(row_j[:cnt], kind="mergesort")
            for t in range(cnt):
                out_i[k] = i
                out_j[k] = row_j[srt[t]]
                out_d[k] = row_d[srt[t]]
                k += 1
            continue
        for u in range(1, cnt):  # a few partners: an insertion sort
            vj, vd = row_j[u], row_d[u]
            w = u - 1
            while w >= 0 and row_j[w] > vj:
                row_j[w + 1] = row_j[w]
                row_d[w + 1] = row_d[w]
                w -= 1
            row_j[w + 1] = vj
            row_d[w + 1] = vd
        for t in range(cnt):
            out_i[k] = i
            out_j[k] = row_j[t]
            out_d[k] = row_d[t]
            k += 1
    pairs = np.empty((k, 2), dtype=np.int64)
    pairs[:, 0] = out_i[:k]
    pairs[:, 1] = out_j[:k]
    return pairs, out_d[:k].copy()


@njit(cache=True, fastmath=False)
def neighbour_lists(pos: np.ndarray, active: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Each active UAV's active neighbours closer than ``radius`` (M, 3 positions): (offsets (M+1,), ids (P,)).

    UAV i's neighbours are ``ids[offsets[i]:offsets[i + 1]]`` in ascending order (both directions of every
    pair of :func:`pairs_within`: in lexicographic pair order a row receives its lower partners first)."""
    m = pos.shape[0]
    pairs, _ = pairs_within(pos, active, radius)
    offsets = np.zeros(m + 1, dtype=np.int64)
    for t in range(pairs.shape[0]):
        offsets[pairs[t, 0] + 1] += 1
        offsets[pairs[t, 1] + 1] += 1
    for i in range(m):
        offsets[i + 1] += offsets[i]
    cursor = offsets[:-1].copy()
    ids = np.empty(offsets[m], dtype=np.int64)
    for t in range(pairs.shape[0]):
        i, j = pairs[t, 0], pairs[t, 1]
        ids[cursor[i]] = j
        cursor[i] += 1
        ids[cursor[j]] = i
        cursor[j] += 1
    return offsets, ids


@njit(cache=True, fastmath=False)
def neighbour_ids(pos: np.ndarray, active: np.ndarray, radius: float, offsets: np.ndarray) -> np.ndarray:
    """:func:`neighbour_lists` with its offsets written into ``offsets`` (M+1,) int64; returns the ids (P,)
    (one array handed back to Python instead of two)."""
    o, ids = neighbour_lists(pos, active, radius)
    offsets[:] = o
    return ids


@njit(cache=True, fastmath=False)
def pair_list(pos: np.ndarray, active: np.ndarray, radius: float) -> np.ndarray:
    """The pairs (K, 2) of :func:`pairs_within`, without their distances."""
    return pairs_within(pos, active, radius)[0]
