"""The motion decoder G: semantic directive → four rotor RPMs, every decision tick, for a pool of UAVs.

A cascade, vectorized over the n UAVs a host flies (all arrays are (n, …)):

1. guidance — the latched directive becomes a velocity command: follow the *lane* (a line through the
   goal along the latched track direction, shifted sideways by the lane offset) toward a carrot
   ``lookahead_m`` ahead, at the directive's speed, braking as √(2·decel·d) near the goal; altitude
   holds the latched lane altitude and glides to the goal's altitude on the final approach; every
   altitude reference is clipped into the altitude band. No-fly zones are hard constraints: a track that
   crosses one goes through a via point beside it, a waypoint inside one is moved out, the lane offset is
   narrowed (when asked, and every tick) wherever the lane would run into a zone's buffer, and a safety net
   turns a command that still points into a buffer onto its tangent on the side the UAV is passing;
2. velocity loop — a slew-limited velocity reference, P on velocity error (+ I on the vertical axis),
   model feed-forward of gravity and drag → a world force demand, tilt-limited to ``max_tilt_rad``;
3. attitude loop — desired roll/pitch from the force direction in the yaw frame (yaw held at 0: the
   corridor heading),
   a per-axis controller designed *in discrete time* for the zero-order hold the 20 Hz decision step
   imposes (pole placement on the exact ZOH double integrator), plus gyroscopic compensation;
4. mixer — the inverse of the paper's X-configuration equations with saturation priorities: roll/pitch
   torque first (scaled down, never distorted, when the rotors cannot deliver it), then collective
   thrust (shifted to fit), yaw last (scaled into the remaining headroom); RPMs clipped to
   [rpm_min, rpm_max].

It needs only the contract's :class:`~skylane.schemas.DroneModel` (the sim publishes it at episode
start); it never imports sim code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skylane.schemas import DroneModel, Maneuver, SemanticDirective


@dataclass(frozen=True)
class DecoderGains:
    """Tuning of the cascade for a ~1.5 kg quadrotor at a 20 Hz decision step."""

    att_omega_n_radps: float = 8.0
    """Natural frequency of the closed roll/pitch loop (discrete design at tick_s)."""
    att_zeta: float = 0.9
    """Damping ratio of the roll/pitch loop."""
    yaw_omega_n_radps: float = 3.0
    """Natural frequency of the yaw loop."""
    vel_gain_xy_per_s: float = 1.2
    """Horizontal velocity-error gain (acceleration per m/s of error)."""
    vel_gain_z_per_s: float = 2.0
    """Vertical velocity-error gain."""
    vel_int_z_per_s2: float = 0.3
    """Integral gain on the vertical velocity error (absorbs thrust-model mismatch)."""
    int_limit_mps2: float = 1.5
    """Clamp of the integral term (anti-windup)."""
    pos_gain_z_per_s: float = 0.8
    """Altitude error → climb-rate command."""
    pos_gain_xy_per_s: float = 0.5
    """Horizontal distance → speed command close to the goal."""
    max_tilt_rad: float = math.radians(12.0)
    """Tilt limit of the force demand; keeps roll and pitch inside the ±15° envelope."""
    max_accel_xy_mps2: float = 1.8
    """Horizontal acceleration command limit."""
    max_accel_z_mps2: float = 3.0
    """Vertical acceleration command limit."""
    slew_xy_mps2: float = 1.5
    """Rate limit of the horizontal velocity reference."""
    slew_z_mps2: float = 2.0
    """Rate limit of the vertical velocity reference."""
    max_climb_mps: float = 4.0
    max_descent_mps: float = 3.0
    decel_mps2: float = 1.2
    """Braking profile toward the goal."""
    hold_speed_mps: float = 3.0
    """Speed cap of 'hold' (returning to the hold point)."""
    climb_speed_max_mps: float = 8.0
    """Horizontal speed cap while climbing/descending ('cruising slowly')."""
    lookahead_m: float = 40.0
    """Carrot distance along the lane; sets how briskly a lane change is flown."""
    approach_m: float = 120.0
    """Final approach: the lane offset fades and the altitude glides to the goal within this distance."""
    max_lane_offset_m: float = 60.0
    """Accumulated lane offsets are clipped to ± this."""
    band_margin_m: float = 5.0
    """Altitude references stay this far inside the altitude band (its top may be the airspace ceiling)."""
    position_blend: float = 0.08
    """Complementary filter: share of the measured position mixed into the velocity-predicted one each tick."""
    velocity_blend: float = 0.3
    """Complementary filter on velocity: share of the measurement mixed into the acceleration-predicted one."""
    geofence_margin_m: float = 20.0
    """Buffer kept around every no-fly cylinder."""
    geofence_lookahead_m: float = 120.0
    """A zone whose buffer lies farther ahead than this does not bend the command yet."""
    via_clearance_m: float = 15.0
    """Via points sit this far outside a zone's buffer."""
    lane_clearance_m: float = 0.0
    """A lane (the track shifted by the lane offset) stays this far outside a zone's buffer: lane changes
    toward a zone are clipped there (0: lanes may run along the buffer's edge)."""
    via_reached_m: float = 30.0
    """A via point counts as passed within this distance (or once the UAV is beyond it)."""
    accel_feedforward: float = 0.0
    """Share of the velocity reference's rate of change fed forward as acceleration. 0 by default: with
    0.5 m position noise its differentiated reference doubled the hover attitude jitter (step_response)."""


def _discrete_pd_gains(omega_n: float, zeta: float, tick_s: float) -> tuple[float, float]:
    """Gains (k_angle, k_rate) placing the poles of the ZOH double integrator at exp(s·T)."""
    t = tick_s
    a = np.array([[1.0, t], [0.0, 1.0]])
    b = np.array([[t * t / 2.0], [t]])
    wd = omega_n * math.sqrt(max(1.0 - zeta * zeta, 0.0))
    z1 = complex(math.exp(-zeta * omega_n * t) * math.cos(wd * t), math.exp(-zeta * omega_n * t) * math.sin(wd * t))
    s1, p1 = (2 * z1.real), abs(z1) ** 2
    phi = a @ a - s1 * a + p1 * np.eye(2)
    ctrb = np.hstack([b, a @ b])
    k = np.array([[0.0, 1.0]]) @ np.linalg.inv(ctrb) @ phi
    return float(k[0, 0]), float(k[0, 1])


class MotionDecoder:
    """Flies n UAVs of one drone model; ``set_directive`` latches references, ``act`` returns RPMs (n, 4).

    ``no_fly_zones``: (centre x m, centre y m, radius m, height m) of each static cylinder to keep out of.
    The per-directive planning (latching, via points, lane bounds) runs here on scalars; the per-tick law
    (stages 1–4 of the module docstring) is the compiled :func:`.decoder_kernel.step`.
    """

    def __init__(
        self,
        drone: DroneModel,
        n_uavs: int,
        tick_s: float,
        altitude_band_m: tuple[float, float] = (100.0, 300.0),
        gains: DecoderGains | None = None,
        no_fly_zones: list[tuple[float, float, float, float]] | None = None,
    ) -> None:
        if n_uavs < 1:
            raise ValueError(f"n_uavs must be ≥ 1, got {n_uavs}")
        if not tick_s > 0:
            raise ValueError(f"tick_s must be positive, got {tick_s}")
        lo, hi = altitude_band_m
        if not 0 <= lo <= hi:
            raise ValueError(f"altitude_band_m must be (low, high) with 0 ≤ low ≤ high, got {altitude_band_m}")
        self.drone = drone
        self.n = n_uavs
        self.tick_s = tick_s
        self.gains = gains or DecoderGains()
        g = self.gains
        margin = min(g.band_margin_m, (hi - lo) / 2.0)
        self.band = (float(lo) + margin, float(hi) - margin)
        self._inertia = np.asarray(drone.inertia_kgm2, dtype=float)
        self._drag = np.asarray(drone.drag_coeff_n_s_per_m, dtype=float)
        k_rp = _discrete_pd_gains(g.att_omega_n_radps, g.att_zeta, tick_s)
        k_yaw = _discrete_pd_gains(g.yaw_omega_n_radps, 1.0, tick_s)
        self._k_angle = np.array([k_rp[0], k_rp[0], k_yaw[0]])
        self._k_rate = np.array([k_rp[1], k_rp[1], k_yaw[1]])
        arm = drone.arm_length_m / math.sqrt(2.0)
        c_yaw = drone.km_nm_per_rpm2 / drone.kf_n_per_rpm2
        # Inverse of the paper's X mixing: F_k = T/4 + s_x,k τx/(4a) + s_y,k τy/(4a) + s_z,k τz/(4c).
        self._mix_rp = np.array([[1.0, -1.0, -1.0, 1.0], [1.0, 1.0, -1.0, -1.0]]) / (4.0 * arm)  # (2, 4)
        self._mix_yaw = np.asarray(drone.rotor_spin, dtype=float) / (4.0 * c_yaw)  # (4,)
        self._f_min = drone.kf_n_per_rpm2 * drone.rpm_min**2
        self._f_max = drone.kf_n_per_rpm2 * drone.rpm_max**2
        self._inv_kf = 1.0 / drone.kf_n_per_rpm2
        self._neg_k_angle = -self._k_angle
        self._tan_tilt = math.tan(g.max_tilt_rad)
        self._glide_per_mps = 1.0 / (0.75 * g.max_climb_mps)
        # (Z, 4): centre x, centre y, buffered radius, top altitude
        zones = np.asarray(no_fly_zones or [], dtype=float).reshape(-1, 4)
        self._zones = zones.copy()
        self._zones[:, 2] += g.geofence_margin_m
        # the same rows as Python floats, for the per-directive planning (set_directive runs on scalars)
        self._zone_list = [tuple(map(float, z)) for z in self._zones]
        self._params = self._kernel_params()
        self.reset()
        # Load (or compile) the kernel now, at episode set-up, not on the first tick of the episode; with
        # column views of one (n, 12) array, the layout the host passes (numba compiles one per layout).
        z = np.zeros((n_uavs, 12))
        self._act_compiled(z[:, 0:3], z[:, 3:6], z[:, 6:9], z[:, 9:12])
        self.reset()

    def _kernel_params(self) -> np.ndarray:
        """The kernel's parameter vector (:data:`.decoder_kernel.LAYOUT`): every field named like a gain
        carries that gain; the derived ones are given here."""
        from .decoder_kernel import LAYOUT

        g, d = self.gains, self.drone
        derived = {
            "glide_per_mps": self._glide_per_mps,
            "band_lo_m": self.band[0],
            "band_hi_m": self.band[1],
            "mass_kg": d.mass_kg,
            "weight_n": d.mass_kg * d.gravity_mps2,
            "tan_tilt": self._tan_tilt,
            "f_min_n": self._f_min,
            "f_max_n": self._f_max,
            "tick_s": self.tick_s,
            "inv_kf": self._inv_kf,
            "rpm_min": d.rpm_min,
            "rpm_max": d.rpm_max,
            "inertia": self._inertia,
            "drag": self._drag,
            "neg_k_angle": self._neg_k_angle,
            "k_rate": self._k_rate,
            "mix_rp": self._mix_rp,
            "mix_yaw": self._mix_yaw,
        }
        gains = {f: getattr(g, f) for f, _ in LAYOUT.fields if f not in derived}
        return LAYOUT.pack(**gains, **derived)

    @property
    def hover_rpm(self) -> float:
        d = self.drone
        return math.sqrt(d.mass_kg * d.gravity_mps2 / (4.0 * d.kf_n_per_rpm2))

    def reset(self) -> None:
        """Forget every latched directive (new episode); each UAV holds where it is first seen."""
        n = self.n
        self.goal_m = np.zeros((n, 3))
        self.target_goal_m = np.zeros((n, 3))
        self.via_active = np.zeros(n, dtype=bool)
        self._extra_m = np.zeros(n)
        self.track_dir = np.tile([1.0, 0.0], (n, 1))
        self.lane_offset_m = np.zeros(n)
        self.alt_ref_m = np.zeros(n)
        self.speed_mps = np.zeros(n)
        self.hold = np.ones(n, dtype=bool)
        self.altitude_only = np.zeros(n, dtype=bool)
        self._pos_est = np.zeros((n, 3))
        self._vel_est = np.zeros((n, 3))
        self._acc_cmd = np.zeros((n, 3))
        self.latched = np.zeros(n, dtype=bool)
        self._v_ref = np.zeros((n, 3))
        self._int_z = np.zeros(n)
        self._via_done = np.zeros(n, dtype=bool)
        self._warm = False
        self._all_latched = False
        #: per UAV, the (directive, target) of its last cruise latch, None after any other: the same cruise
        #: directive toward the same target again (every LLM tick, for most UAVs) is a fixed point of the latch
        self._cruise: list[tuple | None] = [None] * n

    # -- directives ------------------------------------------------------------------------
    def set_directive(self, i: int, directive: SemanticDirective, position_m, target_m) -> None:
        """Latch UAV i's references from a directive, its current position and its mission target."""
        if not 0 <= i < self.n:
            raise ValueError(f"UAV index {i} out of range 0..{self.n - 1}")
        pos = np.asarray(position_m, dtype=float).reshape(3)
        target = np.asarray(target_m, dtype=float).reshape(3)
        target_list = target.tolist()
        # math and min/max on the three floats: numpy's isfinite/all/clip are per-call overhead on scalars,
        # ×30 UAVs per LLM tick
        if not all(map(math.isfinite, (*pos.tolist(), *target_list))):
            raise ValueError("position_m and target_m must be finite")
        kind = directive.maneuver
        last = self._cruise[i]
        if last is not None and last[0] is directive and last[1] == target_list:
            return  # latched by this very cruise directive toward this target: latching again changes nothing
        self._cruise[i] = (directive, target_list) if kind == Maneuver.cruise else None
        lo, hi = self.band
        g = self.gains
        self.altitude_only[i] = kind in (Maneuver.climb, Maneuver.descend)
        if not self.latched[i]:
            self.alt_ref_m[i] = _clip1(pos[2], lo, hi)
        self.latched[i] = True
        if kind == Maneuver.hold:
            self._latch_goal(i, pos, pos)
            self.hold[i] = True
            self.lane_offset_m[i] = 0.0
            self.alt_ref_m[i] = _clip1(pos[2], lo, hi)
            self.speed_mps[i] = g.hold_speed_mps
            return
        if kind == Maneuver.waypoint:
            if directive.waypoint_m is None:
                raise ValueError("a 'waypoint' directive needs waypoint_m")
            wp = np.asarray(directive.waypoint_m, dtype=float)
            wp[2] = _clip1(wp[2], lo, hi)
            self._out_of_zones(wp)
            self._latch_goal(i, wp, pos)
            self.lane_offset_m[i] = 0.0
            self.alt_ref_m[i] = wp[2]
            self.hold[i] = False
            self.speed_mps[i] = directive.speed_mps
            return
        target = target.copy()
        target[2] = _clip1(target[2], lo, hi)
        # np.allclose's rule (|a − b| ≤ atol + rtol·|b|) in plain Python: on three floats far cheaper than the call
        goal = self.target_goal_m[i].tolist()
        same = all(abs(a - b) <= 1e-8 + 1e-5 * abs(b) for a, b in zip(goal, target.tolist(), strict=True))
        if self.hold[i] or not same:
            self._latch_goal(i, target, pos)
            self.lane_offset_m[i] = 0.0
        self.hold[i] = False
        self.speed_mps[i] = directive.speed_mps
        if kind in (Maneuver.lane_change_left, Maneuver.lane_change_right):
            side = 1.0 if kind == Maneuver.lane_change_left else -1.0
            offset = _clip1(
                self.lane_offset_m[i] + side * directive.lane_offset_m, -g.max_lane_offset_m, g.max_lane_offset_m
            )
            if self._zone_list:  # a lane change never carries the lane into a zone's buffer (_clip_lane_offsets)
                offset = _clip1(offset, *self._lane_offset_bounds(i, pos))
            self.lane_offset_m[i] = offset
        elif kind in (Maneuver.climb, Maneuver.descend):
            step = abs(directive.altitude_change_m)
            if kind == Maneuver.climb:
                self.alt_ref_m[i] = hi if step == 0 else min(pos[2] + step, hi)
            else:
                self.alt_ref_m[i] = lo if step == 0 else max(pos[2] - step, lo)
            self.speed_mps[i] = min(directive.speed_mps, g.climb_speed_max_mps)

    def _latch_goal(self, i: int, goal: np.ndarray, pos: np.ndarray) -> None:
        """Make ``goal`` UAV i's goal, through a via point if the straight track crosses a no-fly zone."""
        self.target_goal_m[i] = goal
        via = self._via_point(i, pos, goal)
        if via is None:
            self.via_active[i] = False
            self._extra_m[i] = 0.0
            self._set_goal(i, goal, pos)
            return
        self.via_active[i] = True
        self._extra_m[i] = float(np.hypot(*(goal[:2] - via)))
        self._set_goal(i, np.array([via[0], via[1], goal[2]]), pos)

    def _lane_offset_bounds(self, i: int, pos: np.ndarray) -> tuple[float, float]:
        """(low, high) of the lane offsets UAV i may fly from ``pos`` without a no-fly zone ahead (the scalar
        form of the per-tick rule in :meth:`_clip_lane_offsets`; both always contain 0)."""
        g = self.gains
        gx, gy = float(self.goal_m[i, 0]), float(self.goal_m[i, 1])
        dx, dy = float(self.track_dir[i, 0]), float(self.track_dir[i, 1])
        along_uav = (float(pos[0]) - gx) * dx + (float(pos[1]) - gy) * dy
        lo, hi = -math.inf, math.inf
        for cx, cy, r, top in self._zone_list:
            if float(pos[2]) >= top + g.geofence_margin_m:
                continue
            ex, ey = cx - gx, cy - gy
            reach = r + g.lane_clearance_m
            along = ex * dx + ey * dy
            ahead = along - along_uav
            if along >= reach or ahead <= -reach or ahead >= g.geofence_lookahead_m + reach:
                continue
            c = -ex * dy + ey * dx  # the centre's lateral position, left of the lane > 0
            if c >= 0.0:
                hi = min(hi, max(c - reach, 0.0))
            else:
                lo = max(lo, min(c + reach, 0.0))
        return lo, hi

    def _out_of_zones(self, point: np.ndarray) -> None:
        """Move a commanded point (3,) that lies inside a zone's buffer (below its top) radially out of it,
        to the via clearance beyond the buffer, in place."""
        g = self.gains
        for cx, cy, r, top in self._zone_list:
            if point[2] >= top + g.geofence_margin_m:
                continue
            rx, ry = float(point[0]) - cx, float(point[1]) - cy
            rho = math.hypot(rx, ry)
            if rho < r:
                reach = r + g.via_clearance_m
                ux, uy = (rx / rho, ry / rho) if rho > 1e-6 else (1.0, 0.0)
                point[0], point[1] = cx + ux * reach, cy + uy * reach

    def _via_point(self, i: int, pos: np.ndarray, goal: np.ndarray) -> np.ndarray | None:
        """The via point (2,) abeam the first buffered zone the track pos → goal crosses, or None."""
        z = self._zones
        if not len(z):
            return None
        d = goal[:2] - pos[:2]
        length = float(np.hypot(d[0], d[1]))
        if length < 1.0:
            return None
        u = d / length
        rel = z[:, :2] - pos[:2]
        along = rel @ u
        lateral = rel[:, 0] * -u[1] + rel[:, 1] * u[0]  # > 0: the centre lies left of the track
        low = min(pos[2], goal[2])
        crossing = (
            (np.abs(lateral) < z[:, 2])
            & (along > 0)
            & (along < length)
            & (low < z[:, 3] + self.gains.geofence_margin_m)
        )
        if not crossing.any():
            return None
        k = int(np.flatnonzero(crossing)[np.argmin(along[crossing])])
        # pass on the side away from the centre; a track through the centre splits traffic by UAV index
        side = -np.sign(lateral[k]) if abs(lateral[k]) > 1.0 else (1.0 if i % 2 == 0 else -1.0)
        left = np.array([-u[1], u[0]])
        return z[k, :2] + side * left * (z[k, 2] + self.gains.via_clearance_m)

    def _set_goal(self, i: int, goal: np.ndarray, pos: np.ndarray) -> None:
        self.goal_m[i] = goal
        d = goal[:2] - pos[:2]
        norm = float(np.hypot(d[0], d[1]))
        if norm > 1.0:
            self.track_dir[i] = d / norm

    # -- control -----------------------------------------------------------------------------
    def act(self, positions_m, velocities_mps, euler_rad, angular_velocity_radps) -> np.ndarray:
        """RPMs (n, 4) for this tick from the UAVs' (n, 3) position, velocity, roll-pitch-yaw and body rates."""
        pos, vel, euler, rates = self._readings(positions_m, velocities_mps, euler_rad, angular_velocity_radps)
        return self._act_compiled(pos, vel, euler, rates)

    def _readings(self, positions_m, velocities_mps, euler_rad, angular_velocity_radps) -> tuple:
        """The readings as (n, 3) float arrays; UAVs never given a directive latch a hold where they are."""
        pos = np.asarray(positions_m, dtype=float).reshape(self.n, 3)
        vel = np.asarray(velocities_mps, dtype=float).reshape(self.n, 3)
        euler = np.asarray(euler_rad, dtype=float).reshape(self.n, 3)
        rates = np.asarray(angular_velocity_radps, dtype=float).reshape(self.n, 3)
        if not self._all_latched:
            fresh = ~self.latched
            self.goal_m[fresh] = pos[fresh]
            self.target_goal_m[fresh] = pos[fresh]
            self.alt_ref_m[fresh] = np.clip(pos[fresh, 2], *self.band)
            self.speed_mps[fresh] = self.gains.hold_speed_mps
            self.latched[:] = True
            self._all_latched = True
        return pos, vel, euler, rates

    def _act_compiled(self, pos: np.ndarray, vel: np.ndarray, euler: np.ndarray, rates: np.ndarray) -> np.ndarray:
        """One tick (filters, via points, control law) in one kernel call; a via point passed re-latches the
        goal in Python, then the control law runs."""
        from .decoder_kernel import step

        out = np.empty((self.n, 4))
        args = (
            self._pos_est, self._vel_est, self.goal_m, self.target_goal_m, self.via_active, self._via_done,
            self.track_dir, self.alt_ref_m, self.speed_mps, self.hold, self.altitude_only, self.lane_offset_m,
            self._extra_m, self._zones, self._v_ref, self._int_z, self._acc_cmd, self._params, out,
        )  # fmt: skip
        if step(pos, vel, euler, rates, 0, self._warm, *args):
            for i in np.flatnonzero(self._via_done).tolist():
                self._latch_goal(i, self.target_goal_m[i].copy(), self._pos_est[i])
            step(pos, vel, euler, rates, 1, True, *args)
        self._warm = True
        return out


def _clip1(x: float, lo: float, hi: float) -> float:
    """np.clip of one finite number (the same value, without numpy's per-call overhead)."""
    return min(max(x, lo), hi)
