"""The motion decoder's per-tick law (:class:`~skylane.uav_agent.decoder.MotionDecoder`), compiled: the
complementary filters, the via-point check, guidance, the geofence safety net, the velocity loop, the
attitude loop and the mixer, one scalar loop over the UAVs. It is the law's only implementation in
production; ``tests/uav_agent/decoder_reference.py`` writes the same stages as numpy array code and
``tests/uav_agent/test_decoder_kernel.py`` holds the two to the same RPMs.

:func:`step` is the one entry point a tick calls: a numba call's overhead grows with its array arguments,
so the filters and the via check run in the same call as the control law, and the constants travel in
one parameter vector (:data:`LAYOUT`, named fields).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from skylane.runtime.packed import ParamLayout

#: The parameter vector ``p`` of :func:`step`, packed by ``MotionDecoder._kernel_params``: a field named like
#: a :class:`~skylane.uav_agent.decoder.DecoderGains` field carries that gain; the others are derived there.
LAYOUT = ParamLayout(
    "DecoderParam",
    (
        ("approach_m", 1),
        ("lookahead_m", 1),
        ("decel_mps2", 1),
        ("pos_gain_xy_per_s", 1),
        ("pos_gain_z_per_s", 1),
        ("max_descent_mps", 1),
        ("max_climb_mps", 1),
        ("glide_per_mps", 1),  # 1 / (0.75 · max_climb_mps)
        ("band_lo_m", 1),  # the altitude band inside its margins
        ("band_hi_m", 1),
        ("geofence_margin_m", 1),
        ("geofence_lookahead_m", 1),
        ("hold_speed_mps", 1),
        ("slew_xy_mps2", 1),
        ("slew_z_mps2", 1),
        ("vel_int_z_per_s2", 1),
        ("int_limit_mps2", 1),
        ("accel_feedforward", 1),
        ("vel_gain_xy_per_s", 1),
        ("vel_gain_z_per_s", 1),
        ("max_accel_xy_mps2", 1),
        ("max_accel_z_mps2", 1),
        ("mass_kg", 1),
        ("weight_n", 1),
        ("tan_tilt", 1),  # tan(max_tilt_rad)
        ("f_min_n", 1),  # kF·rpm_min², per rotor
        ("f_max_n", 1),
        ("tick_s", 1),
        ("inv_kf", 1),  # 1 / kF
        ("rpm_min", 1),
        ("rpm_max", 1),
        ("position_blend", 1),
        ("velocity_blend", 1),
        ("via_reached_m", 1),
        ("inertia", 3),  # kg·m²
        ("drag", 3),  # N·s/m
        ("neg_k_angle", 3),  # −(discrete angle gains) roll, pitch, yaw
        ("k_rate", 3),  # discrete rate gains
        ("mix_rp", 8),  # (2, 4) row-major: τx, τy → per-rotor thrust
        ("mix_yaw", 4),  # τz → per-rotor thrust
        ("lane_clearance_m", 1),
    ),
)
P = LAYOUT.index


@njit(cache=True)
def _clip(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


@njit(cache=True)
def step(
    pos_meas: np.ndarray,  # (n, 3) measured position
    vel_meas: np.ndarray,  # (n, 3) measured velocity
    euler: np.ndarray,  # (n, 3)
    rates: np.ndarray,  # (n, 3)
    stage: int,  # 0: filters and via check first (a fresh estimate when warm is False); 1: control only
    warm: bool,
    pos: np.ndarray,  # (n, 3) filtered position, in/out
    vel: np.ndarray,  # (n, 3) filtered velocity, in/out
    goal: np.ndarray,  # (n, 3)
    target_goal: np.ndarray,  # (n, 3)
    via_active: np.ndarray,  # (n,) bool
    done: np.ndarray,  # (n,) bool out: the via points passed this tick
    track_dir: np.ndarray,
    alt_ref: np.ndarray,
    speed_ref: np.ndarray,
    hold: np.ndarray,
    altitude_only: np.ndarray,
    lane_offset: np.ndarray,
    extra: np.ndarray,
    zones: np.ndarray,
    v_ref: np.ndarray,
    int_z: np.ndarray,
    acc_cmd: np.ndarray,
    p: np.ndarray,  # LAYOUT
    out: np.ndarray,
) -> int:
    """One tick. Returns the number of via points passed: when > 0 the control law has not run (the caller
    re-latches those UAVs' goals, then calls again with stage 1); 0 means ``out`` holds the RPMs."""
    if stage == 0:
        t = p[P.tick_s]
        pb, vb, reached = p[P.position_blend], p[P.velocity_blend], p[P.via_reached_m]
        n = pos.shape[0]
        for i in range(n):
            for a in range(3):
                if warm:
                    # Readings are noisy (GNSS-like): blend them into model-propagated estimates.
                    v_pred = vel[i, a] + acc_cmd[i, a] * t
                    v = v_pred + vb * (vel_meas[i, a] - v_pred)
                    vel[i, a] = v
                    p_pred = pos[i, a] + v * t
                    pos[i, a] = p_pred + pb * (pos_meas[i, a] - p_pred)
                else:
                    vel[i, a], pos[i, a], v_ref[i, a] = vel_meas[i, a], pos_meas[i, a], vel_meas[i, a]
        n_done = 0
        for i in range(n):
            done[i] = False
            if via_active[i]:
                rx, ry = pos[i, 0] - goal[i, 0], pos[i, 1] - goal[i, 1]
                beyond = rx * (target_goal[i, 0] - goal[i, 0]) + ry * (target_goal[i, 1] - goal[i, 1]) > 0.0
                if math.hypot(rx, ry) < reached or beyond:
                    done[i] = True
                    n_done += 1
        if n_done:
            return n_done
    control(
        pos, vel, euler, rates, goal, track_dir, alt_ref, speed_ref, hold, altitude_only, lane_offset, extra,
        zones, v_ref, int_z, acc_cmd, p, p[P.inertia : P.inertia + 3], p[P.drag : P.drag + 3],
        p[P.neg_k_angle : P.neg_k_angle + 3], p[P.k_rate : P.k_rate + 3], p[P.mix_rp : P.mix_rp + 8].reshape(2, 4),
        p[P.mix_yaw : P.mix_yaw + 4], out,
    )  # fmt: skip
    return 0


@njit(cache=True)
def control(
    pos: np.ndarray,  # (n, 3) filtered position
    vel: np.ndarray,  # (n, 3) filtered velocity
    euler: np.ndarray,  # (n, 3)
    rates: np.ndarray,  # (n, 3)
    goal: np.ndarray,  # (n, 3)
    track_dir: np.ndarray,  # (n, 2)
    alt_ref: np.ndarray,  # (n,)
    speed_ref: np.ndarray,  # (n,)
    hold: np.ndarray,  # (n,) bool
    altitude_only: np.ndarray,  # (n,) bool
    lane_offset: np.ndarray,  # (n,)
    extra: np.ndarray,  # (n,)
    zones: np.ndarray,  # (Z, 4) cx, cy, buffered radius, top
    v_ref: np.ndarray,  # (n, 3) in/out
    int_z: np.ndarray,  # (n,) in/out
    acc_cmd: np.ndarray,  # (n, 3) out
    p: np.ndarray,  # LAYOUT
    inertia: np.ndarray,  # (3,)
    drag: np.ndarray,  # (3,)
    k_angle: np.ndarray,  # (3,) negated angle gains
    k_rate: np.ndarray,  # (3,)
    mix_rp: np.ndarray,  # (2, 4)
    mix_yaw: np.ndarray,  # (4,)
    out: np.ndarray,  # (n, 4) RPMs
) -> None:
    approach, lookahead, decel = p[P.approach_m], p[P.lookahead_m], p[P.decel_mps2]
    pos_xy, pos_z = p[P.pos_gain_xy_per_s], p[P.pos_gain_z_per_s]
    max_descent, max_climb, glide_per_mps = p[P.max_descent_mps], p[P.max_climb_mps], p[P.glide_per_mps]
    band_lo, band_hi = p[P.band_lo_m], p[P.band_hi_m]
    geo_margin, geo_lookahead, hold_speed = p[P.geofence_margin_m], p[P.geofence_lookahead_m], p[P.hold_speed_mps]
    slew_xy, slew_z = p[P.slew_xy_mps2], p[P.slew_z_mps2]
    vel_int_z, int_limit, accel_ff = p[P.vel_int_z_per_s2], p[P.int_limit_mps2], p[P.accel_feedforward]
    vel_gain_xy, vel_gain_z = p[P.vel_gain_xy_per_s], p[P.vel_gain_z_per_s]
    max_acc_xy, max_acc_z = p[P.max_accel_xy_mps2], p[P.max_accel_z_mps2]
    mass, weight, tan_tilt = p[P.mass_kg], p[P.weight_n], p[P.tan_tilt]
    f_min, f_max = p[P.f_min_n], p[P.f_max_n]
    t, inv_kf, rpm_min, rpm_max = p[P.tick_s], p[P.inv_kf], p[P.rpm_min], p[P.rpm_max]
    lane_clearance = p[P.lane_clearance_m]
    n = pos.shape[0]
    for i in range(n):
        # 1. guidance
        dx, dy = track_dir[i, 0], track_dir[i, 1]
        gx, gy, gz = goal[i, 0], goal[i, 1], goal[i, 2]
        rx, ry = pos[i, 0] - gx, pos[i, 1] - gy
        dist_xy = math.hypot(rx, ry) + extra[i]
        dz_lane = abs(alt_ref[i] - gz)
        glide = max(approach, dz_lane * max(speed_ref[i], 1.0) * glide_per_mps)
        blend = 0.0 if hold[i] else min(dist_xy / glide, 1.0)
        if altitude_only[i]:
            blend = 1.0
        offset = lane_offset[i] * min(dist_xy / approach, 1.0)
        if zones.shape[0] > 0:
            # no lane into a zone's buffer (MotionDecoder._clip_lane_offsets)
            along_uav = rx * dx + ry * dy
            lo_o, hi_o = -math.inf, math.inf
            for k in range(zones.shape[0]):
                zx, zy = zones[k, 0] - gx, zones[k, 1] - gy
                reach = zones[k, 2] + lane_clearance
                along_c = zx * dx + zy * dy
                ahead_c = along_c - along_uav
                if (
                    pos[i, 2] < zones[k, 3] + geo_margin
                    and along_c < reach
                    and ahead_c > -reach
                    and ahead_c < geo_lookahead + reach
                ):
                    c = zy * dx - zx * dy
                    if c >= 0.0:
                        hi_o = min(hi_o, max(c - reach, 0.0))
                    else:
                        lo_o = max(lo_o, min(c + reach, 0.0))
            offset = min(max(offset, lo_o), hi_o)
        along = min(rx * dx + ry * dy + lookahead, 0.0)
        cx = along * dx - offset * dy - rx
        cy = along * dy + offset * dx - ry
        n_carrot = math.hypot(cx, cy)
        spd = min(min(speed_ref[i], math.sqrt(2.0 * decel * dist_xy)), pos_xy * n_carrot)
        scale = spd / max(n_carrot, 1e-6)
        z_ref = _clip(gz + (alt_ref[i] - gz) * blend, band_lo, band_hi)
        vcx, vcy = cx * scale, cy * scale
        vcz = _clip(pos_z * (z_ref - pos[i, 2]), -max_descent, max_climb)
        # geofence safety net: turn a command pointing into a buffered circle onto its tangent
        if zones.shape[0] > 0:
            sp = math.hypot(vcx, vcy)
            vx, vy = vcx / max(sp, 1e-9), vcy / max(sp, 1e-9)
            best, kbest, ux_b, uy_b, cross_b, ratio_b = math.inf, -1, 0.0, 0.0, 0.0, 0.0
            for k in range(zones.shape[0]):
                tx, ty = zones[k, 0] - pos[i, 0], zones[k, 1] - pos[i, 1]
                rho = max(math.hypot(tx, ty), 1e-6)
                r = zones[k, 2]
                ux, uy = tx / rho, ty / rho
                ahead = ux * vx + uy * vy
                cross = ux * vy - uy * vx
                miss = rho * abs(cross)
                below_top = pos[i, 2] < zones[k, 3] + geo_margin
                blocking = below_top and (rho < r or (ahead > 0 and miss < r and rho - r < geo_lookahead))
                if blocking and rho - r < best:
                    best, kbest, ux_b, uy_b, cross_b, ratio_b = rho - r, k, ux, uy, cross, r / rho
            if kbest >= 0:
                side = 1.0 if cross_b >= 0.0 else -1.0
                turn = math.asin(ratio_b) if ratio_b < 1.0 else 0.5 * math.pi + 0.5 * min(ratio_b - 1.0, 1.0)
                ang = math.atan2(uy_b, ux_b) + side * turn
                s2 = max(sp, hold_speed)
                vcx, vcy = s2 * math.cos(ang), s2 * math.sin(ang)
        # 2. velocity loop → world force demand
        s0, s1, s2_ = vcx - v_ref[i, 0], vcy - v_ref[i, 1], vcz - v_ref[i, 2]
        f = min(1.0, (slew_xy * t) / max(math.hypot(s0, s1), 1e-9))
        s0, s1 = s0 * f, s1 * f
        s2_ = _clip(s2_, -slew_z * t, slew_z * t)
        vr0, vr1, vr2 = v_ref[i, 0] + s0, v_ref[i, 1] + s1, v_ref[i, 2] + s2_
        v_ref[i, 0], v_ref[i, 1], v_ref[i, 2] = vr0, vr1, vr2
        e0, e1, e2 = vr0 - vel[i, 0], vr1 - vel[i, 1], vr2 - vel[i, 2]
        iz = _clip(int_z[i] + (vel_int_z * t) * e2, -int_limit, int_limit)
        int_z[i] = iz
        ff = accel_ff / t
        a0, a1, a2 = s0 * ff + e0 * vel_gain_xy, s1 * ff + e1 * vel_gain_xy, s2_ * ff + e2 * vel_gain_z
        a2 += iz
        f = min(1.0, max_acc_xy / max(math.hypot(a0, a1), 1e-9))
        a0, a1 = a0 * f, a1 * f
        a2 = _clip(a2, -max_acc_z, max_acc_z)
        acc_cmd[i, 0], acc_cmd[i, 1], acc_cmd[i, 2] = a0, a1, a2
        F0, F1 = mass * a0 + drag[0] * vel[i, 0], mass * a1 + drag[1] * vel[i, 1]
        F2 = max(mass * a2 + drag[2] * vel[i, 2] + weight, 0.3 * weight)
        f = min(1.0, (F2 * tan_tilt) / max(math.hypot(F0, F1), 1e-9))
        F0, F1 = F0 * f, F1 * f
        # 3. attitude loop
        roll, pitch, yaw = euler[i, 0], euler[i, 1], euler[i, 2]
        cyw, syw = math.cos(yaw), math.sin(yaw)
        fx, fy, fz = cyw * F0 + syw * F1, cyw * F1 - syw * F0, F2
        er = roll - math.atan2(-fy, math.hypot(fx, fz))
        ep = pitch - math.atan2(fx, fz)
        ey = (yaw + math.pi) % (2.0 * math.pi) - math.pi
        p_, q_, r_ = rates[i, 0], rates[i, 1], rates[i, 2]
        u0 = er * k_angle[0] - p_ * k_rate[0]
        u1 = ep * k_angle[1] - q_ * k_rate[1]
        u2 = ey * k_angle[2] - r_ * k_rate[2]
        jw0, jw1, jw2 = p_ * inertia[0], q_ * inertia[1], r_ * inertia[2]
        t0 = inertia[0] * u0 + q_ * jw2 - r_ * jw1
        t1 = inertia[1] * u1 + r_ * jw0 - p_ * jw2
        t2 = inertia[2] * u2 + p_ * jw1 - q_ * jw0
        along_z = math.cos(roll) * (fx * math.sin(pitch) + fz * math.cos(pitch)) - fy * math.sin(roll)
        collective = max(along_z, 4.0 * f_min)
        # 4. mixer with saturation priorities
        _mix_row(collective, t0, t1, t2, mix_rp, mix_yaw, f_min, f_max, inv_kf, rpm_min, rpm_max, out, i)


@njit(cache=True)
def _mix_row(
    collective: float,
    t0: float,
    t1: float,
    t2: float,
    mix_rp: np.ndarray,  # (2, 4)
    mix_yaw: np.ndarray,  # (4,)
    f_min: float,
    f_max: float,
    inv_kf: float,
    rpm_min: float,
    rpm_max: float,
    out: np.ndarray,  # (n, 4) RPMs, row i written
    i: int,
) -> None:
    """The inverse X mixing of collective thrust and torque (t0, t1, t2) into RPMs with saturation
    priorities: roll/pitch torque first (scaled down, never distorted, when the rotors cannot deliver it),
    then collective thrust (shifted to fit), yaw last (scaled into the remaining headroom)."""
    d0 = t0 * mix_rp[0, 0] + t1 * mix_rp[1, 0]
    d1 = t0 * mix_rp[0, 1] + t1 * mix_rp[1, 1]
    d2 = t0 * mix_rp[0, 2] + t1 * mix_rp[1, 2]
    d3 = t0 * mix_rp[0, 3] + t1 * mix_rp[1, 3]
    hi = max(max(max(max(-math.inf, d0), d1), d2), d3)
    lo = min(min(min(min(math.inf, d0), d1), d2), d3)
    shrink = min(1.0, (f_max - f_min) / max(hi - lo, 1e-12))
    hi, lo = hi * shrink, lo * shrink
    base = _clip(collective * 0.25, f_min - lo, f_max - hi)
    d0, d1, d2, d3 = base + d0 * shrink, base + d1 * shrink, base + d2 * shrink, base + d3 * shrink
    lam = math.inf
    for dj, yj in ((d0, mix_yaw[0]), (d1, mix_yaw[1]), (d2, mix_yaw[2]), (d3, mix_yaw[3])):
        dy_ = t2 * yj
        room = f_max - dj if dy_ > 0 else dj - f_min
        lam = min(lam, room / max(abs(dy_), 1e-12))
    lam = _clip(lam, 0.0, 1.0)
    for j, dj in enumerate((d0, d1, d2, d3)):
        fj = _clip(dj + lam * (t2 * mix_yaw[j]), f_min, f_max)
        out[i, j] = _clip(math.sqrt(fj * inv_kf), rpm_min, rpm_max)


@njit(cache=True)
def mix(collective: np.ndarray, torque: np.ndarray, p: np.ndarray) -> np.ndarray:
    """RPMs (n, 4) of the mixer (:func:`_mix_row`) for collective thrusts (n,) and torques (n, 3)."""
    n = collective.shape[0]
    out = np.empty((n, 4))
    mix_rp = p[P.mix_rp : P.mix_rp + 8].reshape(2, 4)
    mix_yaw = p[P.mix_yaw : P.mix_yaw + 4]
    for i in range(n):
        _mix_row(
            collective[i], torque[i, 0], torque[i, 1], torque[i, 2], mix_rp, mix_yaw, p[P.f_min_n], p[P.f_max_n],
            p[P.inv_kf], p[P.rpm_min], p[P.rpm_max], out, i,
        )  # fmt: skip
    return out
