"""The motion decoder's per-tick law as numpy array code: the reference the compiled law
(``skylane.uav_agent.decoder_kernel``) is tested against (test_decoder_kernel.py, test_decoder_geofence.py).

:class:`NumpyDecoder` is a :class:`~skylane.uav_agent.decoder.MotionDecoder` (the same planning on
directives) whose ``act`` runs these stages instead of the kernel. Production never imports this module.
"""

from __future__ import annotations

import math

import numpy as np

from skylane.uav_agent.decoder import MotionDecoder


class NumpyDecoder(MotionDecoder):
    """MotionDecoder with the per-tick law in numpy (complementary filters, vias, guidance, geofence net,
    velocity loop, attitude loop, mixer)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        g = self.gains
        self._vel_gain = np.array([g.vel_gain_xy_per_s, g.vel_gain_xy_per_s, g.vel_gain_z_per_s])

    def act(self, positions_m, velocities_mps, euler_rad, angular_velocity_radps) -> np.ndarray:
        pos, vel, euler, rates = self._readings(positions_m, velocities_mps, euler_rad, angular_velocity_radps)
        # Readings are noisy (GNSS-like); blend them into model-propagated estimates (complementary filters).
        g, t = self.gains, self.tick_s
        if self._warm:
            v_pred = self._vel_est + self._acc_cmd * t
            self._vel_est = v_pred + g.velocity_blend * (vel - v_pred)
            p_pred = self._pos_est + self._vel_est * t
            self._pos_est = p_pred + g.position_blend * (pos - p_pred)
        else:
            self._vel_est, self._pos_est, self._v_ref = vel.copy(), pos.copy(), vel.copy()
            self._warm = True
        if self.via_active.any():
            self._advance_vias(self._pos_est)
        v_cmd = self._guidance(self._pos_est)
        force = self._force_demand(self._vel_est, v_cmd)
        collective, torque = self._attitude(force, euler, rates)
        return self._mix(collective, torque)

    def _advance_vias(self, pos: np.ndarray) -> None:
        """Switch UAVs that have passed their via point back to their real goal."""
        rel = pos[:, :2] - self.goal_m[:, :2]
        dist = np.hypot(rel[:, 0], rel[:, 1])
        to_goal = self.target_goal_m[:, :2] - self.goal_m[:, :2]
        beyond = np.einsum("ij,ij->i", rel, to_goal) > 0.0
        done = self.via_active & ((dist < self.gains.via_reached_m) | beyond)
        for i in np.flatnonzero(done).tolist():
            self._latch_goal(i, self.target_goal_m[i].copy(), pos[i])

    def _guidance(self, pos: np.ndarray) -> np.ndarray:
        g = self.gains
        d = self.track_dir
        dx, dy = d[:, 0], d[:, 1]
        goal = self.goal_m
        rx, ry = pos[:, 0] - goal[:, 0], pos[:, 1] - goal[:, 1]
        dist_xy = np.hypot(rx, ry) + self._extra_m  # through a via point: brake for the real goal
        dz_lane = np.abs(self.alt_ref_m - goal[:, 2])
        glide_m = np.maximum(g.approach_m, dz_lane * np.maximum(self.speed_mps, 1.0) * self._glide_per_mps)
        blend = np.where(self.hold, 0.0, np.minimum(dist_xy / glide_m, 1.0))
        blend = np.where(self.altitude_only, 1.0, blend)
        offset = self.lane_offset_m * np.minimum(dist_xy / g.approach_m, 1.0)
        if len(self._zones):
            offset = self._clip_lane_offsets(pos, rx * dx + ry * dy, offset)
        carrot_along = np.minimum(rx * dx + ry * dy + g.lookahead_m, 0.0)
        # carrot = goal + along·d + offset·left, left = (−dy, dx); relative to the UAV:
        cx = carrot_along * dx - offset * dy - rx
        cy = carrot_along * dy + offset * dx - ry
        n_carrot = np.hypot(cx, cy)
        speed = np.minimum(
            np.minimum(self.speed_mps, np.sqrt(2.0 * g.decel_mps2 * dist_xy)), g.pos_gain_xy_per_s * n_carrot
        )
        scale = speed / np.maximum(n_carrot, 1e-6)
        lo, hi = self.band
        z_ref = _clip(goal[:, 2] + (self.alt_ref_m - goal[:, 2]) * blend, lo, hi)
        out = np.empty((self.n, 3))
        out[:, 0] = cx * scale
        out[:, 1] = cy * scale
        out[:, 2] = _clip(g.pos_gain_z_per_s * (z_ref - pos[:, 2]), -g.max_descent_mps, g.max_climb_mps)
        if len(self._zones):
            self._geofence(pos, out)
        return out

    def _clip_lane_offsets(self, pos: np.ndarray, along_uav: np.ndarray, offset: np.ndarray) -> np.ndarray:
        """The lane offsets (n,) clipped so that no lane runs into a no-fly zone's buffer (+ lane_clearance_m).

        Per zone below the UAV's altitude (+ margin) whose centre lies between ``geofence_lookahead_m`` ahead
        of the UAV (plus the buffer) and the goal, with c its lateral position left of the lane: c ≥ 0 caps
        the offset at max(c − R, 0), c < 0 floors it at min(c + R, 0). A lane that clears the buffer may move
        up to its edge; one whose track already runs inside it (the UAV beside the zone) may not move closer;
        the lane never jumps to the zone's far side. Every tick, so an offset taken far from a zone is
        narrowed as the zone comes near, whatever set it."""
        g = self.gains
        z = self._zones
        goal, d = self.goal_m, self.track_dir
        ex = z[None, :, 0] - goal[:, None, 0]  # (n, Z) zone centre relative to the goal
        ey = z[None, :, 1] - goal[:, None, 1]
        dx, dy = d[:, 0:1], d[:, 1:2]
        along = ex * dx + ey * dy
        ahead = along - along_uav[:, None]
        c = ey * dx - ex * dy
        reach = z[None, :, 2] + g.lane_clearance_m
        near = (
            (pos[:, None, 2] < z[None, :, 3] + g.geofence_margin_m)
            & (along < reach)
            & (ahead > -reach)
            & (ahead < g.geofence_lookahead_m + reach)
        )
        hi = np.where(near & (c >= 0.0), np.maximum(c - reach, 0.0), np.inf).min(axis=1)
        lo = np.where(near & (c < 0.0), np.minimum(c + reach, 0.0), -np.inf).max(axis=1)
        return np.minimum(np.maximum(offset, lo), hi)

    def _geofence(self, pos: np.ndarray, v: np.ndarray) -> None:
        """Bend the horizontal commands v[:, :2] (in place) around the buffered no-fly circles."""
        z = self._zones
        to_c = z[None, :, :2] - pos[:, None, :2]  # (n, Z, 2) UAV → zone centre
        rho = np.maximum(np.hypot(to_c[..., 0], to_c[..., 1]), 1e-6)
        r = z[None, :, 2]
        speed = np.hypot(v[:, 0], v[:, 1])
        vx, vy = v[:, 0] / np.maximum(speed, 1e-9), v[:, 1] / np.maximum(speed, 1e-9)
        ux, uy = to_c[..., 0] / rho, to_c[..., 1] / rho
        ahead = ux * vx[:, None] + uy * vy[:, None]  # cos of the angle between heading and centre
        cross = ux * vy[:, None] - uy * vx[:, None]  # > 0: the heading passes the centre on the left
        miss = rho * np.abs(cross)  # distance of the centre from the heading line
        below_top = pos[:, None, 2] < z[None, :, 3] + self.gains.geofence_margin_m
        inside = rho < r
        blocking = below_top & (inside | ((ahead > 0) & (miss < r) & (rho - r < self.gains.geofence_lookahead_m)))
        if not blocking.any():
            return
        # the most urgent zone per UAV: the one whose buffer is closest
        gap = np.where(blocking, rho - r, np.inf)
        k = np.argmin(gap, axis=1)
        rows = np.flatnonzero(np.isfinite(gap[np.arange(len(k)), k]))
        kk = k[rows]
        side = np.where(cross[rows, kk] >= 0.0, 1.0, -1.0)  # keep passing on the side already chosen
        # tangent: the direction to the centre turned by asin(r/ρ) toward the heading's side (cross > 0: the
        # heading lies counter-clockwise of the centre, so turn counter-clockwise); inside the buffer, turn
        # past 90° to exit
        ratio = r[0, kk] / rho[rows, kk]
        turn = np.where(
            ratio < 1.0, np.arcsin(np.minimum(ratio, 1.0)), 0.5 * np.pi + 0.5 * np.minimum(ratio - 1.0, 1.0)
        )
        ang = np.arctan2(uy[rows, kk], ux[rows, kk]) + side * turn
        spd = np.maximum(speed[rows], self.gains.hold_speed_mps)
        v[rows, 0] = spd * np.cos(ang)
        v[rows, 1] = spd * np.sin(ang)

    def _force_demand(self, vel: np.ndarray, v_cmd: np.ndarray) -> np.ndarray:
        g, t = self.gains, self.tick_s
        d = self.drone
        prev = self._v_ref
        step = v_cmd - prev
        n_xy = np.hypot(step[:, 0], step[:, 1])
        step[:, :2] *= np.minimum(1.0, (g.slew_xy_mps2 * t) / np.maximum(n_xy, 1e-9))[:, None]
        step[:, 2] = _clip(step[:, 2], -g.slew_z_mps2 * t, g.slew_z_mps2 * t)
        v_ref = prev + step
        self._v_ref = v_ref
        err = v_ref - vel
        self._int_z = _clip(self._int_z + (g.vel_int_z_per_s2 * t) * err[:, 2], -g.int_limit_mps2, g.int_limit_mps2)
        acc = step * (g.accel_feedforward / t) + err * self._vel_gain
        acc[:, 2] += self._int_z
        a_xy = np.hypot(acc[:, 0], acc[:, 1])
        acc[:, :2] *= np.minimum(1.0, g.max_accel_xy_mps2 / np.maximum(a_xy, 1e-9))[:, None]
        acc[:, 2] = _clip(acc[:, 2], -g.max_accel_z_mps2, g.max_accel_z_mps2)
        self._acc_cmd = acc
        force = d.mass_kg * acc + self._drag * vel
        weight = d.mass_kg * d.gravity_mps2
        force[:, 2] = np.maximum(force[:, 2] + weight, 0.3 * weight)
        f_xy = np.hypot(force[:, 0], force[:, 1])
        limit = force[:, 2] * self._tan_tilt
        force[:, :2] *= np.minimum(1.0, limit / np.maximum(f_xy, 1e-9))[:, None]
        return force

    def _attitude(self, force: np.ndarray, euler: np.ndarray, rates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # Roll/pitch set-points from the force expressed in the yaw frame (yaw itself is held at 0).
        cy, sy = np.cos(euler[:, 2]), np.sin(euler[:, 2])
        fx = cy * force[:, 0] + sy * force[:, 1]
        fy = cy * force[:, 1] - sy * force[:, 0]
        fz = force[:, 2]
        err = euler.copy()
        err[:, 0] -= np.arctan2(-fy, np.hypot(fx, fz))
        err[:, 1] -= np.arctan2(fx, fz)
        err[:, 2] = (err[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
        u = err * self._neg_k_angle - rates * self._k_rate
        jw = rates * self._inertia
        torque = self._inertia * u
        # gyroscopic compensation ω × Jω
        torque[:, 0] += rates[:, 1] * jw[:, 2] - rates[:, 2] * jw[:, 1]
        torque[:, 1] += rates[:, 2] * jw[:, 0] - rates[:, 0] * jw[:, 2]
        torque[:, 2] += rates[:, 0] * jw[:, 1] - rates[:, 1] * jw[:, 0]
        cr, sr = np.cos(euler[:, 0]), np.sin(euler[:, 0])
        # collective = force · body z, body z in the yaw frame = (cos r sin p, −sin r, cos r cos p)
        along_z = cr * (fx * np.sin(euler[:, 1]) + fz * np.cos(euler[:, 1])) - fy * sr
        return np.maximum(along_z, 4.0 * self._f_min), torque

    def _mix(self, collective: np.ndarray, torque: np.ndarray) -> np.ndarray:
        f_min, f_max = self._f_min, self._f_max
        d_rp = torque[:, :2] @ self._mix_rp  # (n, 4)
        hi, lo = _row_max(d_rp), _row_min(d_rp)
        shrink = np.minimum(1.0, (f_max - f_min) / np.maximum(hi - lo, 1e-12))
        d_rp *= shrink[:, None]
        hi, lo = hi * shrink, lo * shrink
        base = _clip(collective * 0.25, f_min - lo, f_max - hi)
        f = base[:, None] + d_rp
        d_yaw = torque[:, 2:3] * self._mix_yaw[None, :]
        room = np.where(d_yaw > 0, f_max - f, f - f_min)
        lam = _clip(_row_min(room / np.maximum(np.abs(d_yaw), 1e-12)), 0.0, 1.0)
        f = _clip(f + lam[:, None] * d_yaw, f_min, f_max)
        return _clip(np.sqrt(f * self._inv_kf), self.drone.rpm_min, self.drone.rpm_max)


def _clip(x: np.ndarray, lo, hi) -> np.ndarray:
    """np.clip without its Python-level overhead (this runs ~20× per tick)."""
    return np.minimum(np.maximum(x, lo), hi)


def _row_max(a: np.ndarray) -> np.ndarray:
    return np.maximum(np.maximum(a[:, 0], a[:, 1]), np.maximum(a[:, 2], a[:, 3]))


def _row_min(a: np.ndarray) -> np.ndarray:
    return np.minimum(np.minimum(a[:, 0], a[:, 1]), np.minimum(a[:, 2], a[:, 3]))
