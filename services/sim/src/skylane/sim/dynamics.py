"""The paper's rigid-body quadrotor equations as pure numpy functions over (M, …) arrays.

Both backends use these: the vectorized backend integrates them itself, the PyBullet backend hands the
resulting body-frame force and torque to PyBullet. Quaternions are (x, y, z, w) like PyBullet's; Euler
angles are roll, pitch, yaw with R = Rz(yaw)·Ry(pitch)·Rx(roll) (PyBullet's getEulerFromQuaternion).
"""

from __future__ import annotations

import numpy as np

from skylane.schemas import DroneModel

from .drone import rotor_positions_m
from .kernel import euler_args


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (body → world) from unit quaternions (M, 4) xyzw; returns (M, 3, 3)."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r = np.empty((q.shape[0], 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - z * w)
    r[:, 0, 2] = 2 * (x * z + y * w)
    r[:, 1, 0] = 2 * (x * y + z * w)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - x * w)
    r[:, 2, 0] = 2 * (x * z - y * w)
    r[:, 2, 1] = 2 * (y * z + x * w)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (M, 3) from quaternions (M, 4) xyzw."""
    a = euler_args(np.ascontiguousarray(q, dtype=np.float64))  # the algebra compiled, one call a tick
    out = np.empty((q.shape[0], 3))
    np.arctan2(a[0], a[1], out=out[:, 0])
    np.arcsin(a[2], out=out[:, 1])
    np.arctan2(a[3], a[4], out=out[:, 2])
    return out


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
    # sin(half)/|ω| via sinc keeps ω → 0 well conditioned.
    s = 0.5 * dt_s * np.sinc(half / np.pi)
    dq = np.concatenate([omega_body * s[:, None], np.cos(half)[:, None]], axis=1)
    out = quat_mul(q, dq)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


class RotorModel:
    """Precomputed constants of one drone model for the force/torque equations."""

    def __init__(self, drone: DroneModel) -> None:
        self.drone = drone
        self.kf = drone.kf_n_per_rpm2
        self.km = drone.km_nm_per_rpm2
        self.mass_kg = drone.mass_kg
        self.g = drone.gravity_mps2
        self.inertia = np.asarray(drone.inertia_kgm2, dtype=float)
        self.drag = np.asarray(drone.drag_coeff_n_s_per_m, dtype=float)
        self.spin = np.asarray(drone.rotor_spin, dtype=float)
        self.rotors_body = rotor_positions_m(drone)  # (4, 3)
        a = drone.arm_length_m / np.sqrt(2.0)
        #: τx, τy = thrusts (M, 4) @ roll_pitch_arm (4, 2); the paper's X-configuration rows.
        self.roll_pitch_arm = a * np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
        self.ge_coeff = drone.ground_effect_coeff * (drone.prop_radius_m / 4.0) ** 2
        self.ge_cap = drone.ground_effect_max_gain

    def rotor_thrusts_n(self, rpm: np.ndarray, rot: np.ndarray, z_m: np.ndarray) -> np.ndarray:
        """Per-rotor thrust F_k + G_k (M, 4): kF·P² plus Shi et al.'s ground effect at each rotor's height.

        rpm (M, 4); rot (M, 3, 3) body → world; z_m (M,) body-centre altitude. Ground effect applies
        only while the drone is upright (body z pointing up) and the rotor is above the ground.
        """
        base = self.kf * rpm * rpm
        rotor_z = z_m[:, None] + rot[:, 2, :] @ self.rotors_body.T
        h = np.maximum(rotor_z, 1e-3)
        gain = np.minimum(self.ge_coeff / (h * h), self.ge_cap)
        gain = np.where((rot[:, 2, 2] > 0)[:, None] & (rotor_z > 0), gain, 0.0)
        return base * (1.0 + gain)

    def body_wrench(self, thrusts_n: np.ndarray, rpm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Collective thrust (M,) along body z and body torque (M, 3) from rotor thrusts and RPMs (M, 4)."""
        tau = np.empty((thrusts_n.shape[0], 3))
        tau[:, :2] = thrusts_n @ self.roll_pitch_arm
        tau[:, 2] = (self.km * rpm * rpm) @ self.spin
        return thrusts_n.sum(axis=1), tau

    def drag_body_n(self, rot: np.ndarray, vel_world: np.ndarray) -> np.ndarray:
        """Drag −D·v in body axes (M, 3), D diagonal in body axes, v world velocity (M, 3)."""
        v_body = np.einsum("mji,mj->mi", rot, vel_world)
        return -self.drag * v_body


def pybullet_wrench_numpy(
    model: RotorModel, pos: np.ndarray, vel: np.ndarray, quat: np.ndarray, rpm: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """The PyBullet backend's per-tick inputs: body-frame force (M, 3) = thrust + drag, torque (M, 3), and the
    altitude of the lowest corner of any collision box (the ground plane's trigger).

    The reference :func:`.kernel.pybullet_wrench` is tested against (the backend runs the kernel).
    """
    rot = quat_to_rot(quat)
    reach = np.abs(rot[:, 2, :]) @ np.asarray(model.drone.body_half_extents_m)
    thrusts = model.rotor_thrusts_n(rpm, rot, pos[:, 2])
    collective, tau = model.body_wrench(thrusts, rpm)
    force = model.drag_body_n(rot, vel)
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
    """One semi-implicit Euler step of x'' = (R·F_T − F_g − D·ẋ)/M and J·ω' = τ − ω × Jω.

    Shapes: pos, vel, omega_body (M, 3); quat (M, 4); rpm (M, 4). Velocities update first, then poses
    from the new velocities (the same order as Bullet's integrator). Returns new (pos, vel, quat, omega).
    """
    rot = quat_to_rot(quat)
    thrusts = model.rotor_thrusts_n(rpm, rot, pos[:, 2])
    collective, tau = model.body_wrench(thrusts, rpm)
    force_body = model.drag_body_n(rot, vel)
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
