"""The acting forward pass's elementwise steps and the greedy choice, compiled with numba: what runs between
and after the BLAS matmuls of :meth:`~skylane.uav_agent.ddqn.DdqnLearner.q_values` and in
:meth:`~skylane.uav_agent.qlearner.QLearner.epsilon_greedy`, every tick.

Each replaces two or three numpy calls whose cost on a tick's few rows is almost all per-call overhead, and
computes exactly what they computed: ``x += b`` is a float32 add, ``np.maximum(x, 0)`` keeps x when x > 0 or
x is NaN and gives +0.0 otherwise (−0.0 included), ``np.where(mask, q, −inf).argmax(1)`` takes the first
allowed maximum, the first NaN if an allowed value is NaN, and 0 when nothing is allowed. The matmuls stay
numpy's (OpenBLAS): the Q values are bit-identical to the all-numpy forward (``tests/uav_agent/test_ddqn.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def bias_relu(x: np.ndarray, b: np.ndarray, relu: bool) -> None:
    """x (n, h) += b (h,) in place, then max(x, 0) where ``relu``."""
    n, h = x.shape
    for i in range(n):
        for j in range(h):
            v = x[i, j] + b[j]  # a float32 add, as numpy's
            if relu and not (v > 0.0 or v != v):
                x[i, j] = 0.0
            else:
                x[i, j] = v


@njit(cache=True)
def masked_argmax(q: np.ndarray, mask: np.ndarray, out: np.ndarray) -> None:
    """out[i] = argmax_j of q[i, j] over the j with mask[i, j] (n, a) bool; −inf elsewhere."""
    n, a = q.shape
    for i in range(n):
        best = -np.inf
        arg = 0
        for j in range(a):
            if not mask[i, j]:
                continue  # −inf: never above the running best, which starts at −inf
            v = q[i, j]
            if v != v:
                arg = j
                break
            if v > best:
                best = v
                arg = j
        out[i] = arg


def warm_up() -> None:
    """Load (or compile) the kernels for the acting forward's float32 arrays, at set-up rather than on a tick."""
    x = np.zeros((1, 2), dtype=np.float32)
    bias_relu(x, np.zeros(2, dtype=np.float32), True)
    masked_argmax(x, np.ones((1, 2), dtype=bool), np.empty(1, dtype=np.int64))
