"""The per-UAV vector reward of the paper, [R_tran, R_tele, −C_safe, −C_HO], for all UAVs at once.

R_tran = α1·P − α2·‖s·a_mot‖₂² − α3·‖θ‖₂²,   P = clip(1 − d/L, 0, 1) ('normalised', default) or exp(−d) ('paper_exp')
R_tele = WR / rate_scale                        (WR in b/s; rate_scale 1e6 → Mb/s)
C_safe = ρ_crash if the closest other UAV is nearer than d_safe, else 0   (enters as ρ_crash ≤ 0)
C_HO   = β·I(c_t ≠ c_{t−1})                                               (enters as −β)

``s`` = ``rpm_scale``: the paper squares raw RPMs (~10⁴), which would make the effort term ~10⁸ and
drown every other term; scaling RPM by 1e-4 keeps it O(1) (see docs/metrics.md).

``P`` (``transport_progress``): d = ‖x − x_target‖₂ in metres, L the mission's straight-line length. The
paper's exp(−d) is ≈ 0 until the last few metres (exp(−10) ≈ 4.5e-5), so R_tran would measure rotor effort
and tilt only; the default normalises the distance by the mission length so the term grows from 0 at the
origin to 1 at the target (a documented deviation, docs/metrics.md).

The reward for tick k is known once the network state of k+1 is computed: a_mot(k) moves the UAV to
x(k+1), a_tele(k) sets the association c(k+1), so R(k) uses positions after the physics of k and the
WR / handover flags of k+1. That is the MDP's (s_k, a_k) → (r_k, s_{k+1}).
"""

from __future__ import annotations

import functools

import numpy as np

from skylane.schemas import RewardConfig
from skylane.schemas.agent_config import TransportProgress

from .kernels.rewards import LAYOUT, progress_normalised, reward_rows


def transport_progress(distance_m: np.ndarray, mission_length_m: np.ndarray | None, cfg: RewardConfig) -> np.ndarray:
    """R_tran's progress factor P (M,), dimensionless: exp(−d) or clip(1 − d/L, 0, 1) (see the module docstring)."""
    d = np.asarray(distance_m, dtype=np.float64)
    if cfg.transport_progress is TransportProgress.paper_exp:
        return np.exp(-d)
    if mission_length_m is None:
        raise ValueError(
            "rewards.transport_progress 'normalised' needs each UAV's mission length (mission_length_m): pass it, "
            "or set rewards.transport_progress: paper_exp"
        )
    return progress_normalised(d, np.asarray(mission_length_m, dtype=np.float64))


def mission_lengths(origins_m: np.ndarray, targets_m: np.ndarray, target_radius_m: float) -> np.ndarray:
    """L (M,): each mission's straight-line length origin → target in metres, at least ``target_radius_m``."""
    length = np.linalg.norm(np.asarray(targets_m, dtype=float) - np.asarray(origins_m, dtype=float), axis=1)
    return np.maximum(length, target_radius_m)


def uav_rewards(
    distance_m: np.ndarray,
    rpm: np.ndarray,
    euler_rad: np.ndarray,
    weighted_rate_bps: np.ndarray,
    collided: np.ndarray,
    handover: np.ndarray,
    cfg: RewardConfig,
    mission_length_m: np.ndarray | None = None,
) -> np.ndarray:
    """Reward vectors, shape (M, 4).

    distance_m (M,), rpm (M, 4), euler_rad (M, 3), weighted_rate_bps (M,), collided (M,) bool,
    handover (M,) bool, mission_length_m (M,) (:func:`mission_lengths`; needed by the 'normalised' progress).
    """
    consts = _consts(tuple(cfg.alpha), cfg.rpm_scale, cfg.rate_scale_bps, cfg.rho_crash, cfg.beta_ho)
    return reward_rows(
        transport_progress(distance_m, mission_length_m, cfg),
        np.ascontiguousarray(rpm, dtype=np.float64),
        np.ascontiguousarray(euler_rad, dtype=np.float64),
        np.asarray(weighted_rate_bps, dtype=np.float64),
        np.asarray(collided, dtype=bool),
        np.asarray(handover, dtype=bool),
        consts,
    )


@functools.lru_cache(maxsize=64)
def _consts(alpha: tuple, rpm_scale: float, rate_scale_bps: float, rho_crash: float, beta_ho: float) -> np.ndarray:
    """The kernel's constant vector (:data:`.kernels.rewards.LAYOUT`), packed once per set of values (the
    kernel only reads it)."""
    return LAYOUT.pack(
        alpha=alpha, rpm_scale=rpm_scale, rate_scale_bps=rate_scale_bps, rho_crash=rho_crash, beta_ho=beta_ho
    )


def collided_mask(n_uavs: int, pairs) -> np.ndarray:
    """(M,) bool: UAVs that are part of at least one pair closer than d_safe. ``pairs``: (K, 2) ints."""
    mask = np.zeros(n_uavs, dtype=bool)
    if len(pairs):
        idx = np.asarray(pairs, dtype=np.int64).reshape(-1)
        mask[idx] = True
    return mask
