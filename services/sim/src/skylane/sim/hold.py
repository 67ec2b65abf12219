"""The sim's own safe fallback for a UAV that has no controller: hold a position, away from no-fly zones.

A UAV whose agent host is lost, frozen or keeps missing its deadlines has nobody computing its RPMs.
Open-loop hover RPMs are not safe (the UAV keeps its velocity, drifts, tilts and falls: issue 18, fault 4),
so the sim flies it with this small law until a host takes it over again. It is the sim's own law, written
for this purpose on the sim's rotor model (:class:`.dynamics.RotorModel`); it is not the agent's motion
decoder, which the sim does not import, and not a copy of it: the decoder follows lanes toward a goal with
a discrete-time Euler-angle attitude loop and a priority mixer, this law is a position hold with a
geometric (rotation-matrix) attitude error and an exact inverse of the mixing matrix, so no law is
written twice.

The law, per UAV, evaluated once per tick (the RPMs are then held for the tick, like any host's):

1. **Hold point** p*, fixed when the UAV starts flying the law: where it would come to rest braking at
   ``A_MAX_MPS2`` from its velocity then (p + v·|v| / (2·A_MAX)), pushed horizontally out of every no-fly
   cylinder it is inside or within ``ZONE_MARGIN_M`` of (to radius + margin), then clamped into the
   airspace ``AIRSPACE_MARGIN_M`` from its walls and ground (z at least ``MIN_ALT_M``).
2. **Acceleration** a = KP·(p* − p) − KD·v (KP = ω², KD = 2ζω, ω = ``POS_OMEGA``, ζ = ``POS_ZETA``); its
   horizontal part limited to ``A_MAX_MPS2``, its vertical part to ±``A_MAX_MPS2``.
3. **Thrust direction** b3 = (a + g·e_z)/|a + g·e_z|, tilted at most ``TILT_MAX_RAD`` from vertical; collective
   thrust T = m·(a + g·e_z)·R·e_z (the demand projected on the body z axis); yaw held at its value at capture.
4. **Attitude**: the desired rotation R_d from b3 and the yaw (x_c = (cos ψ, sin ψ, 0), y = b3 × x_c, x = y × b3);
   e_R = ½·vee(R_dᵀR − RᵀR_d); torque τ = J·(−KR·e_R − KW·ω) with ω the body rates (KR = ω_a², KW = 2ζ_a·ω_a,
   ω_a = ``ATT_OMEGA``, ζ_a = ``ATT_ZETA``: slow enough for a law sampled at 20 Hz).
5. **Mixing**: the four rotor thrusts solving [T, τx, τy, τz] = A·F for the X configuration (τx = a(F1 − F2 −
   F3 + F4), τy = a(F1 + F2 − F3 − F4), τz = Σ spin_k·(km/kF)·F_k), clipped to [kF·rpm_min², kF·rpm_max²];
   RPM = √(F / kF).

Tested in tests/sim/test_hold.py: a UAV captured at cruise speed heading into a no-fly zone stops outside it
and stays within a few metres of its hold point, on both physics backends.
"""

from __future__ import annotations

import numpy as np

from skylane.schemas import DroneModel, SimConfig

from .dynamics import RotorModel, quat_to_rot
from .state import KinematicState

#: Braking and manoeuvring acceleration limit, m/s² (horizontal, and each way vertically).
A_MAX_MPS2 = 4.0
#: Largest tilt of the thrust from vertical, rad (30°: tan 30° · g = 5.7 m/s² > A_MAX_MPS2).
TILT_MAX_RAD = np.radians(30.0)
#: Position loop: natural frequency (rad/s) and damping ratio.
POS_OMEGA, POS_ZETA = 0.8, 1.0
#: Attitude loop: natural frequency (rad/s) and damping ratio (the RPMs are held for a 0.05 s tick).
ATT_OMEGA, ATT_ZETA = 6.0, 0.9
#: Clearance kept from a no-fly cylinder's wall, m.
ZONE_MARGIN_M = 15.0
#: Clearance kept from the airspace's walls and ceiling, m.
AIRSPACE_MARGIN_M = 10.0
#: Lowest hold altitude, m.
MIN_ALT_M = 10.0


class HoldLaw:
    """Hold-position RPMs for any subset of UAVs; ``capture`` fixes their hold points, ``release`` drops them."""

    def __init__(self, drone: DroneModel, config: SimConfig, n_uavs: int) -> None:
        self.model = RotorModel(drone)
        self.drone = drone
        self.bounds = np.asarray(config.airspace_m, dtype=float)
        self.zones = np.array(
            [(*z.center_xy_m, z.radius_m, z.height_m) for z in config.no_fly_zones], dtype=float
        ).reshape(-1, 4)
        self.points = np.full((n_uavs, 3), np.nan)  # NaN: not holding
        self.any_holding = False  # whether some UAV has a hold point (kept with ``points``)
        self.yaw = np.zeros(n_uavs)
        a = drone.arm_length_m / np.sqrt(2.0)
        c = drone.km_nm_per_rpm2 / drone.kf_n_per_rpm2
        mix = np.array(
            [
                [1.0, 1.0, 1.0, 1.0],
                [a, -a, -a, a],
                [a, a, -a, -a],
                list(c * np.asarray(drone.rotor_spin, dtype=float)),
            ]
        )
        self._unmix = np.linalg.inv(mix)
        self._f_min = drone.kf_n_per_rpm2 * drone.rpm_min**2
        self._f_max = drone.kf_n_per_rpm2 * drone.rpm_max**2

    # ------------------------------------------------------------------------------------------
    def holding(self) -> np.ndarray:
        """Ids of the UAVs with a hold point."""
        return np.flatnonzero(~np.isnan(self.points[:, 0]))

    def release(self, ids) -> None:
        self.points[np.asarray(ids, dtype=np.int64)] = np.nan
        self.any_holding = bool(self.holding().size)

    def hold_point(self, pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """Where UAVs at ``pos`` moving at ``vel`` (K, 3) hold: stopping point, out of no-fly zones, in the airspace."""
        speed = np.linalg.norm(vel, axis=1, keepdims=True)
        p = pos + vel * speed / (2.0 * A_MAX_MPS2)
        for cx, cy, r, h in self.zones:
            d = p[:, :2] - (cx, cy)
            dist = np.linalg.norm(d, axis=1)
            near = (dist < r + ZONE_MARGIN_M) & (p[:, 2] < h + ZONE_MARGIN_M)
            if near.any():
                # radially outwards (from where the UAV is when the stopping point is the centre itself)
                away = np.where(dist[:, None] > 1e-6, d, pos[:, :2] - (cx, cy) + 1e-3)
                away /= np.linalg.norm(away, axis=1, keepdims=True)
                p[near, :2] = np.asarray((cx, cy)) + away[near] * (r + ZONE_MARGIN_M)
        lo = np.array([AIRSPACE_MARGIN_M, AIRSPACE_MARGIN_M, MIN_ALT_M])
        hi = self.bounds - AIRSPACE_MARGIN_M
        return np.clip(p, lo, np.maximum(hi, lo))

    def capture(self, ids, state: KinematicState) -> np.ndarray:
        """Fix hold points for the UAVs ``ids`` not holding yet; return the ids newly captured."""
        ids = np.asarray(ids, dtype=np.int64)
        new = ids[np.isnan(self.points[ids, 0])]
        if new.size:
            self.points[new] = self.hold_point(state.positions_m[new], state.velocities_mps[new])
            self.yaw[new] = state.euler_rad[new, 2]
            self.any_holding = True
        return new

    def rpm(self, ids, state: KinematicState) -> np.ndarray:
        """RPMs (K, 4) for the UAVs ``ids`` (captured first if they were not holding)."""
        ids = np.asarray(ids, dtype=np.int64)
        if ids.size == 0:
            return np.zeros((0, 4))
        self.capture(ids, state)
        m, g = self.model.mass_kg, self.model.g
        pos, vel = state.positions_m[ids], state.velocities_mps[ids]
        rot = quat_to_rot(np.asarray(state.quaternions_xyzw[ids], dtype=float))
        omega = state.angular_velocity_radps[ids]
        kp, kd = POS_OMEGA**2, 2.0 * POS_ZETA * POS_OMEGA
        acc = kp * (self.points[ids] - pos) - kd * vel
        horiz = np.linalg.norm(acc[:, :2], axis=1, keepdims=True)
        acc[:, :2] *= np.minimum(1.0, A_MAX_MPS2 / np.maximum(horiz, 1e-9))
        acc[:, 2] = np.clip(acc[:, 2], -A_MAX_MPS2, A_MAX_MPS2)
        force = m * (acc + np.array([0.0, 0.0, g]))
        # tilt limit: keep the vertical part, shorten the horizontal part
        h = np.linalg.norm(force[:, :2], axis=1, keepdims=True)
        h_max = force[:, 2:3] * np.tan(TILT_MAX_RAD)
        force[:, :2] *= np.minimum(1.0, h_max / np.maximum(h, 1e-9))
        b3 = force / np.linalg.norm(force, axis=1, keepdims=True)
        thrust = np.einsum("ki,ki->k", force, rot[:, :, 2])  # demand on the body z axis
        yaw = self.yaw[ids]
        xc = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
        b2 = np.cross(b3, xc)
        b2 /= np.linalg.norm(b2, axis=1, keepdims=True)
        b1 = np.cross(b2, b3)
        rd = np.stack([b1, b2, b3], axis=2)  # columns: desired body axes in world
        e = np.einsum("kji,kjl->kil", rd, rot) - np.einsum("kji,kjl->kil", rot, rd)  # R_dᵀR − RᵀR_d
        e_r = 0.5 * np.stack([e[:, 2, 1], e[:, 0, 2], e[:, 1, 0]], axis=1)
        kr, kw = ATT_OMEGA**2, 2.0 * ATT_ZETA * ATT_OMEGA
        tau = self.model.inertia * (-kr * e_r - kw * omega)
        wrench = np.concatenate([thrust[:, None], tau], axis=1)
        f = np.clip(wrench @ self._unmix.T, self._f_min, self._f_max)
        return np.sqrt(f / self.drone.kf_n_per_rpm2)
