"""The analytic per-tick safety checks of both backends, compiled: one pass over the active UAVs."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .pairs import pairs_within

#: Bits of the per-UAV flags returned by :func:`tick_checks`.
NO_FLY, OUTSIDE, GROUND, REACHED, CONTACT = 1, 2, 4, 8, 16


@njit(cache=True, fastmath=False)
def tick_checks(
    pos: np.ndarray,  # (M, 3)
    quat: np.ndarray,  # (M, 4)
    active: np.ndarray,  # (M,) bool
    targets: np.ndarray,  # (M, 3)
    zones: np.ndarray,  # (Z, 4) centre x, centre y, radius, top
    bounds: np.ndarray,  # (3,) airspace extent
    half_extents: np.ndarray,  # (3,)
    pairs: np.ndarray,  # (K, 2) active pairs i < j closer than d_safe (pairs.pairs_within)
    dist: np.ndarray,  # (K,) their distances
    crash_d: float,
    target_r: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(flags (M,), min_sep (M,), touching (K,) bool) for the UAVs and the close pairs.

    flags use the bits above: inside a no-fly cylinder (horizontal distance < radius, below its top), outside
    [0, X] × [0, Y] horizontally or above Z, the lowest corner of the collision box at or below z = 1e-3
    (box centre z − Σ_j |R[2, j]|·h_j), within ``target_r`` of the target, in a pair closer than ``crash_d``
    (touching). min_sep is the distance to the nearest other active UAV among the close pairs (inf if none
    is closer than d_safe); only active UAVs are flagged."""
    m = pos.shape[0]
    flags = np.zeros(m, dtype=np.int64)
    min_sep = np.full(m, np.inf)
    touching = np.zeros(pairs.shape[0], dtype=np.bool_)
    for t in range(pairs.shape[0]):
        i, j, d = pairs[t, 0], pairs[t, 1], dist[t]
        min_sep[i] = min(min_sep[i], d)
        min_sep[j] = min(min_sep[j], d)
        if d < crash_d:
            touching[t] = True
            flags[i] |= CONTACT
            flags[j] |= CONTACT
    for i in range(m):
        if not active[i]:
            continue
        x, y, z = pos[i, 0], pos[i, 1], pos[i, 2]
        for k in range(zones.shape[0]):
            dxz, dyz = x - zones[k, 0], y - zones[k, 1]
            if dxz * dxz + dyz * dyz < zones[k, 2] * zones[k, 2] and z < zones[k, 3]:
                flags[i] |= NO_FLY
        if x < 0 or y < 0 or x > bounds[0] or y > bounds[1] or z > bounds[2]:
            flags[i] |= OUTSIDE
        qx, qy, qz, qw = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
        r20 = 2 * (qx * qz - qy * qw)
        r21 = 2 * (qy * qz + qx * qw)
        r22 = 1 - 2 * (qx * qx + qy * qy)
        reach = abs(r20) * half_extents[0] + abs(r21) * half_extents[1] + abs(r22) * half_extents[2]
        if z - reach <= 1e-3:
            flags[i] |= GROUND
        t0, t1, t2 = x - targets[i, 0], y - targets[i, 1], z - targets[i, 2]
        if t0 * t0 + t1 * t1 + t2 * t2 < target_r * target_r:
            flags[i] |= REACHED
    return flags, min_sep, touching


@njit(cache=True, fastmath=False)
def all_within(a: np.ndarray, lo: float, hi: float) -> bool:
    """Whether every value of ``a`` (M, 4) lies in [lo, hi] (False for a NaN)."""
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            v = a[i, j]
            if not (v >= lo and v <= hi):
                return False
    return True


@njit(cache=True, fastmath=False)
def distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M,) ‖a_i − b_i‖ of (M, 3) arrays, as ``np.linalg.norm(a − b, axis=1)`` computes it (the same bits:
    the differences, their squares summed in axis order, the square root)."""
    out = np.empty(a.shape[0])
    for i in range(a.shape[0]):
        d0, d1, d2 = a[i, 0] - b[i, 0], a[i, 1] - b[i, 1], a[i, 2] - b[i, 2]
        out[i] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    return out


@njit(cache=True, fastmath=False)
def step_checks(
    pos: np.ndarray,  # (M, 3)
    quat: np.ndarray,  # (M, 4)
    active: np.ndarray,  # (M,) bool
    targets: np.ndarray,  # (M, 3)
    zones: np.ndarray,  # (Z, 4)
    bounds: np.ndarray,  # (3,)
    half_extents: np.ndarray,  # (3,)
    d_safe: float,
    crash_d: float,
    target_r: float,
    flags: np.ndarray,  # out (M,) int64
    min_sep: np.ndarray,  # out (M,)
    target_dist: np.ndarray,  # out (M,)
) -> tuple[np.ndarray, np.ndarray]:
    """The world's checks at the end of a tick in one call: the pairs closer than ``d_safe``
    (:func:`.pairs.pairs_within`), :func:`tick_checks` on them, and every UAV's distance to its target
    (:func:`distances`). Writes flags, min_sep and target_dist; returns (pairs (K, 2), touching (K,))."""
    pairs, dist = pairs_within(pos, active, d_safe)
    f, sep, touching = tick_checks(
        pos, quat, active, targets, zones, bounds, half_extents, pairs, dist, crash_d, target_r
    )
    flags[:] = f
    min_sep[:] = sep
    target_dist[:] = distances(pos, targets)
    return pairs, touching
