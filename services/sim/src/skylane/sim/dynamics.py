"""A drone model's constants for the rigid-body equations, and the attitude conversions over (M, …) arrays.

The equations themselves are compiled, one implementation for both backends (:mod:`.kernels.physics`).
Quaternions are (x, y, z, w) like PyBullet's; Euler angles are roll, pitch, yaw with
R = Rz(yaw)·Ry(pitch)·Rx(roll) (PyBullet's getEulerFromQuaternion).
"""

from __future__ import annotations

import numpy as np

from skylane.schemas import DroneModel

from .drone import rotor_positions_m
from .kernels.physics import euler_args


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
    a = np.empty((5, q.shape[0]))
    euler_args(np.ascontiguousarray(q, dtype=np.float64), a)  # the algebra compiled, one call a tick
    out = np.empty((q.shape[0], 3))
    np.arctan2(a[0], a[1], out=out[:, 0])
    np.arcsin(a[2], out=out[:, 1])
    np.arctan2(a[3], a[4], out=out[:, 2])
    return out


class RotorModel:
    """Precomputed constants of one drone model for the force/torque equations (:mod:`.kernels.physics`)."""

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
        self.ge_coeff = drone.ground_effect_coeff * (drone.prop_radius_m / 4.0) ** 2
        self.ge_cap = drone.ground_effect_max_gain
