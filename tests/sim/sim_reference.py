"""Numpy references of the sim's compiled kernels (``skylane.sim.kernels``): the paper's equations written
once more as array code over (M, …) arrays, only to check the kernels (test_kernel.py). Production never
imports this module."""

from __future__ import annotations

import numpy as np

from skylane.schemas import SimConfig
from skylane.sim.dynamics import RotorModel, quat_to_rot

# -- physics -------------------------------------------------------------------------------------------


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of (M, 4) xyzw quaternions."""
    ax, ay, az, aw = a.T
    bx, by, bz, bw = b.T
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=1,
    )


def quat_integrate_body(q: np.ndarray, omega_body: np.ndarray, dt_s: float) -> np.ndarray:
    """Rotate q by the body-frame angular velocity (M, 3) held for dt_s (exact exponential map)."""
    angle = np.linalg.norm(omega_body, axis=1) * dt_s
    half = 0.5 * angle
    s = 0.5 * dt_s * np.sinc(half / np.pi)  # sin(half)/|ω|, well conditioned as ω → 0
    dq = np.concatenate([omega_body * s[:, None], np.cos(half)[:, None]], axis=1)
    out = quat_mul(q, dq)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def roll_pitch_arm(model: RotorModel) -> np.ndarray:
    """(4, 2): τx, τy = thrusts (M, 4) @ this; the paper's X-configuration rows."""
    a = model.drone.arm_length_m / np.sqrt(2.0)
    return a * np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])


def rotor_thrusts_n(model: RotorModel, rpm: np.ndarray, rot: np.ndarray, z_m: np.ndarray) -> np.ndarray:
    """Per-rotor thrust F_k + G_k (M, 4): kF·P² plus Shi et al.'s ground effect at each rotor's height, only
    while upright (body z up) and the rotor above the ground."""
    base = model.kf * rpm * rpm
    rotor_z = z_m[:, None] + rot[:, 2, :] @ model.rotors_body.T
    h = np.maximum(rotor_z, 1e-3)
    gain = np.minimum(model.ge_coeff / (h * h), model.ge_cap)
    gain = np.where((rot[:, 2, 2] > 0)[:, None] & (rotor_z > 0), gain, 0.0)
    return base * (1.0 + gain)


def body_wrench(model: RotorModel, thrusts_n: np.ndarray, rpm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Collective thrust (M,) along body z and body torque (M, 3) from rotor thrusts and RPMs (M, 4)."""
    tau = np.empty((thrusts_n.shape[0], 3))
    tau[:, :2] = thrusts_n @ roll_pitch_arm(model)
    tau[:, 2] = (model.km * rpm * rpm) @ model.spin
    return thrusts_n.sum(axis=1), tau


def drag_body_n(model: RotorModel, rot: np.ndarray, vel_world: np.ndarray) -> np.ndarray:
    """Drag −D·v in body axes (M, 3), D diagonal in body axes, v world velocity (M, 3)."""
    return -model.drag * np.einsum("mji,mj->mi", rot, vel_world)


def pybullet_wrench(
    model: RotorModel, pos: np.ndarray, vel: np.ndarray, quat: np.ndarray, rpm: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """Body-frame force (M, 3) = thrust + drag, torque (M, 3), and the altitude of the lowest box corner."""
    rot = quat_to_rot(quat)
    reach = np.abs(rot[:, 2, :]) @ np.asarray(model.drone.body_half_extents_m)
    thrusts = rotor_thrusts_n(model, rpm, rot, pos[:, 2])
    collective, tau = body_wrench(model, thrusts, rpm)
    force = drag_body_n(model, rot, vel)
    force[:, 2] += collective
    return force, tau, float(np.min(pos[:, 2] - reach))


def explicit_substep(
    model: RotorModel,
    pos: np.ndarray,
    vel: np.ndarray,
    quat: np.ndarray,
    omega_body: np.ndarray,
    rpm: np.ndarray,
    dt_s: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One semi-implicit Euler step of x'' = (R·F_T − F_g − D·ẋ)/M and J·ω' = τ − ω × Jω: velocities first,
    then poses from the new velocities. Returns new (pos, vel, quat, omega)."""
    rot = quat_to_rot(quat)
    thrusts = rotor_thrusts_n(model, rpm, rot, pos[:, 2])
    collective, tau = body_wrench(model, thrusts, rpm)
    force_body = drag_body_n(model, rot, vel)
    force_body[:, 2] += collective
    acc = np.einsum("mij,mj->mi", rot, force_body) / model.mass_kg
    acc[:, 2] -= model.g
    j_omega = omega_body * model.inertia
    omega_dot = (tau - np.cross(omega_body, j_omega)) / model.inertia
    vel = vel + acc * dt_s
    omega_body = omega_body + omega_dot * dt_s
    pos = pos + vel * dt_s
    quat = quat_integrate_body(quat, omega_body, dt_s)
    return pos, vel, quat, omega_body


# -- safety --------------------------------------------------------------------------------------------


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
    """(M,) bool: the lowest corner of the collision box is at or below z = 0 (1e-3); rot (M, 3, 3) body → world."""
    reach = np.abs(rot[:, 2, :]) @ half_extents_m
    return positions_m[:, 2] - reach <= 1e-3


# -- rewards -------------------------------------------------------------------------------------------


def uav_rewards(dist, length, rpm, euler, wr, collided, handover, cfg) -> np.ndarray:
    """[R_tran, R_tele, −C_safe, −C_HO] (M, 4) in numpy (the progress factor as rewards.transport_progress)."""
    a1, a2, a3 = cfg.alpha
    scaled = rpm * cfg.rpm_scale
    effort, tilt = np.einsum("ij,ij->i", scaled, scaled), np.einsum("ij,ij->i", euler, euler)
    p = np.exp(-dist) if cfg.transport_progress.value == "paper_exp" else np.clip(1.0 - dist / length, 0.0, 1.0)
    return np.stack(
        [
            a1 * p - a2 * effort - a3 * tilt,
            wr / cfg.rate_scale_bps,
            np.where(collided, cfg.rho_crash, 0.0),
            -cfg.beta_ho * handover.astype(np.float64),
        ],
        axis=1,
    )
