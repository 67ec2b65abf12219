"""The observations' arithmetic compiled: noisy readings of every UAV and the neighbours' relative readings."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, fastmath=False)
def noisy_readings(
    pos: np.ndarray,  # (M, 3) true state, as the rest
    vel: np.ndarray,
    euler: np.ndarray,
    rates: np.ndarray,
    rpm: np.ndarray,  # (M, 4)
    z: np.ndarray,  # (16·M,) standard normal draws
    stds: np.ndarray,  # (5,) position, velocity, attitude, rate, rpm noise std
    offsets: np.ndarray,  # (M+1,) neighbour lists (pairs.neighbour_lists)
    ids: np.ndarray,  # (P,)
    out: np.ndarray,  # (4, M, 3) written: noisy pos, vel, euler, rates
    rpm_n: np.ndarray,  # (M, 4) written: noisy rpm
    rel: np.ndarray,  # (2, P, 3) written: neighbour − observer position, velocity
) -> None:
    """:func:`..observation.observe`'s arithmetic in one call, into the arrays given (cheaper than arrays
    handed back by the kernel).

    ``z`` holds the draws of the five ``rng.normal(0, std, (M, k))`` calls it replaces, in their order; each
    reading is ``true + (0.0 + std·z)``, what ``Generator.normal`` computes. The noisy yaw is wrapped into
    (−π, π] as ``np.angle(np.exp(1j·ψ))`` computes it: exp(i·ψ) is (cos ψ, sin(0.0 + ψ)) (the complex product's
    imaginary part is 0·0 + 1·ψ, and exp(±0) = 1 exactly), its angle atan2 of the two; the same libm calls, so
    the same bits (``tests/sim/test_kernel.py``). Noisy RPMs are floored at 0.
    """
    m = pos.shape[0]
    o = 0
    for q, arr in enumerate((pos, vel, euler, rates)):
        s = stds[q]
        r = out[q]
        for i in range(m):
            for k in range(3):
                r[i, k] = arr[i, k] + (0.0 + s * z[o])
                o += 1
    s = stds[4]
    for i in range(m):
        for k in range(4):
            v = rpm[i, k] + (0.0 + s * z[o])
            o += 1
            rpm_n[i, k] = 0.0 if v < 0.0 else v  # np.maximum(v, 0): v is never −0 (noise is 0.0 + …)
    e_n = out[2]
    for i in range(m):
        y = 0.0 + e_n[i, 2]
        e_n[i, 2] = math.atan2(math.sin(y), math.cos(y))
    p_n, v_n = out[0], out[1]
    rel_p, rel_v = rel[0], rel[1]
    for i in range(m):
        for n in range(offsets[i], offsets[i + 1]):
            j = ids[n]
            for k in range(3):
                rel_p[n, k] = p_n[j, k] - p_n[i, k]
                rel_v[n, k] = v_n[j, k] - v_n[i, k]
