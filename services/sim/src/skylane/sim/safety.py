"""Analytic per-tick safety checks over (M, 3) positions; the same code serves both backends."""

from __future__ import annotations

import numpy as np

from skylane.schemas import SimConfig


def pairwise_distances(positions_m: np.ndarray, active: np.ndarray) -> np.ndarray:
    """(M, M) distances; pairs involving an inactive UAV, and the diagonal, are +inf."""
    diff = positions_m[:, None, :] - positions_m[None, :, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    mask = active[:, None] & active[None, :]
    np.fill_diagonal(mask, False)
    return np.where(mask, dist, np.inf)


def close_pairs(dist: np.ndarray, threshold_m: float) -> np.ndarray:
    """(K, 2) int pairs i < j with dist < threshold_m."""
    i, j = np.nonzero(np.triu(dist < threshold_m, k=1))
    return np.stack([i, j], axis=1).astype(np.int64)


def in_no_fly(positions_m: np.ndarray, config: SimConfig) -> np.ndarray:
    """(M,) bool: inside any static cylinder (horizontal distance < radius and below its top)."""
    inside = np.zeros(positions_m.shape[0], dtype=bool)
    if not config.no_fly_zones:
        return inside
    centres = np.array([z.center_xy_m for z in config.no_fly_zones])  # (Z, 2)
    radii = np.array([z.radius_m for z in config.no_fly_zones])
    tops = np.array([z.height_m for z in config.no_fly_zones])
    d = np.linalg.norm(positions_m[:, None, :2] - centres[None, :, :], axis=2)  # (M, Z)
    return np.any((d < radii) & (positions_m[:, 2:3] < tops), axis=1)


def out_of_airspace(positions_m: np.ndarray, config: SimConfig) -> np.ndarray:
    """(M,) bool: outside [0, X] × [0, Y] horizontally or above Z (the ground is a separate check)."""
    hi = np.asarray(config.airspace_m)
    xy = positions_m[:, :2]
    return np.any(xy < 0.0, axis=1) | np.any(xy > hi[:2], axis=1) | (positions_m[:, 2] > hi[2])


def touching_ground(positions_m: np.ndarray, rot: np.ndarray, half_extents_m: np.ndarray) -> np.ndarray:
    """(M,) bool: the lowest corner of the collision box is at or below z = 0.

    rot (M, 3, 3) body → world; the box's lowest point is centre_z − Σ_j |R[2, j]|·h_j.
    """
    reach = np.abs(rot[:, 2, :]) @ half_extents_m
    return positions_m[:, 2] - reach <= 1e-3
