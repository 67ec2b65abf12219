"""The per-UAV reward vectors compiled (:func:`..rewards.uav_rewards` after its progress factor)."""

from __future__ import annotations

import numpy as np
from numba import njit

from skylane.runtime.packed import ParamLayout

#: The constants of :func:`reward_rows`.
LAYOUT = ParamLayout(
    "RewardParam",
    (
        ("alpha", 3),  # α1, α2, α3 of R_tran
        ("rpm_scale", 1),  # s of ‖s·a_mot‖², 1/RPM
        ("rate_scale_bps", 1),  # R_tele = WR / this
        ("rho_crash", 1),  # C_safe when closer than d_safe (≤ 0)
        ("beta_ho", 1),  # C_HO per handover
    ),
)
P = LAYOUT.index


@njit(cache=True, fastmath=False)
def reward_rows(
    progress: np.ndarray,  # (M,) R_tran's progress factor (rewards.transport_progress)
    rpm: np.ndarray,  # (M, 4)
    euler: np.ndarray,  # (M, 3)
    wr_bps: np.ndarray,  # (M,)
    collided: np.ndarray,  # (M,) bool
    handover: np.ndarray,  # (M,) bool
    params: np.ndarray,  # LAYOUT
) -> np.ndarray:
    """(M, 4): [α1·P − α2·‖s·rpm‖² − α3·‖θ‖², WR / rate_scale, ρ_crash·collided, −β·handover]."""
    a1, a2, a3, scale = params[P.alpha], params[P.alpha + 1], params[P.alpha + 2], params[P.rpm_scale]
    rate_scale, rho, neg_beta = params[P.rate_scale_bps], params[P.rho_crash], -params[P.beta_ho]
    m = rpm.shape[0]
    out = np.empty((m, 4))
    for i in range(m):
        s0, s1, s2, s3 = rpm[i, 0] * scale, rpm[i, 1] * scale, rpm[i, 2] * scale, rpm[i, 3] * scale
        effort = s0 * s0 + s1 * s1 + s2 * s2 + s3 * s3
        e0, e1, e2 = euler[i, 0], euler[i, 1], euler[i, 2]
        tilt = e0 * e0 + e1 * e1 + e2 * e2
        out[i, 0] = a1 * progress[i] - a2 * effort - a3 * tilt
        out[i, 1] = wr_bps[i] / rate_scale
        out[i, 2] = rho if collided[i] else 0.0
        out[i, 3] = neg_beta * (1.0 if handover[i] else 0.0)
    return out


@njit(cache=True, fastmath=False)
def progress_normalised(distance_m: np.ndarray, mission_length_m: np.ndarray) -> np.ndarray:
    """(M,) clip(1 − d/L, 0, 1), as ``np.clip`` computes it (NaN stays NaN)."""
    out = np.empty(distance_m.shape[0])
    for i in range(distance_m.shape[0]):
        x = 1.0 - distance_m[i] / mission_length_m[i]
        out[i] = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
    return out
