"""Compiled per-tick kernels of the sim: the same equations as the numpy references they are tested against.

At 30 UAVs a numpy sub-step costs ~100 µs of per-call overhead, so the 12 sub-steps of a tick would cap
the vectorized backend near 35× real time; :func:`integrate_tick` runs the identical semi-implicit Euler
step (tested equal to :func:`.dynamics.explicit_substep` to 1e-9) for all UAVs and all sub-steps of a
tick in one call. :func:`pybullet_wrench` and :func:`body_rates` are the PyBullet backend's per-tick
force/torque maths and state conversion: the :mod:`.dynamics` numpy code's equations, adding in the order
OpenBLAS's FMA kernels do on x86-64 (bit-equal to it on this project's machines when they replaced it;
tested to 1e-12 anywhere, since numpy's summation order depends on the CPU and BLAS build).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic


@njit(cache=True, fastmath=False)
def integrate_tick(
    pos: np.ndarray,  # (M, 3) in/out
    vel: np.ndarray,  # (M, 3) in/out
    quat: np.ndarray,  # (M, 4) xyzw in/out
    omega: np.ndarray,  # (M, 3) body rates in/out
    rpm: np.ndarray,  # (M, 4)
    idx: np.ndarray,  # (K,) int rows to integrate
    params: np.ndarray,  # packed, see pack_params
    rotors: np.ndarray,  # (4, 3) body-frame rotor positions
    substeps: int,
    dt: float,
) -> None:
    kf, km, mass, g = params[0], params[1], params[2], params[3]
    ix, iy, iz = params[4], params[5], params[6]
    dx, dy, dz = params[7], params[8], params[9]
    ge_coeff, ge_cap, arm = params[10], params[11], params[12]
    spin = params[13:17]
    for n in range(idx.shape[0]):
        m = idx[n]
        p0, p1, p2 = pos[m, 0], pos[m, 1], pos[m, 2]
        v0, v1, v2 = vel[m, 0], vel[m, 1], vel[m, 2]
        qx, qy, qz, qw = quat[m, 0], quat[m, 1], quat[m, 2], quat[m, 3]
        w0, w1, w2 = omega[m, 0], omega[m, 1], omega[m, 2]
        base = np.empty(4)
        yaw_tau = 0.0
        for k in range(4):
            base[k] = kf * rpm[m, k] * rpm[m, k]
            yaw_tau += spin[k] * km * rpm[m, k] * rpm[m, k]
        for _ in range(substeps):
            r00 = 1 - 2 * (qy * qy + qz * qz)
            r01 = 2 * (qx * qy - qz * qw)
            r02 = 2 * (qx * qz + qy * qw)
            r10 = 2 * (qx * qy + qz * qw)
            r11 = 1 - 2 * (qx * qx + qz * qz)
            r12 = 2 * (qy * qz - qx * qw)
            r20 = 2 * (qx * qz - qy * qw)
            r21 = 2 * (qy * qz + qx * qw)
            r22 = 1 - 2 * (qx * qx + qy * qy)
            f1 = f2 = f3 = f4 = 0.0
            for k in range(4):
                rz = p2 + r20 * rotors[k, 0] + r21 * rotors[k, 1] + r22 * rotors[k, 2]
                gain = 0.0
                if r22 > 0 and rz > 0:
                    h = max(rz, 1e-3)
                    gain = min(ge_coeff / (h * h), ge_cap)
                f = base[k] * (1.0 + gain)
                if k == 0:
                    f1 = f
                elif k == 1:
                    f2 = f
                elif k == 2:
                    f3 = f
                else:
                    f4 = f
            thrust = f1 + f2 + f3 + f4
            tx = arm * (f1 - f2 - f3 + f4)
            ty = arm * (f1 + f2 - f3 - f4)
            tz = yaw_tau
            # drag −D·v in body axes, v_body = Rᵀ v
            b0 = -dx * (r00 * v0 + r10 * v1 + r20 * v2)
            b1 = -dy * (r01 * v0 + r11 * v1 + r21 * v2)
            b2 = -dz * (r02 * v0 + r12 * v1 + r22 * v2) + thrust
            a0 = (r00 * b0 + r01 * b1 + r02 * b2) / mass
            a1 = (r10 * b0 + r11 * b1 + r12 * b2) / mass
            a2 = (r20 * b0 + r21 * b1 + r22 * b2) / mass - g
            j0, j1, j2 = ix * w0, iy * w1, iz * w2
            wd0 = (tx - (w1 * j2 - w2 * j1)) / ix
            wd1 = (ty - (w2 * j0 - w0 * j2)) / iy
            wd2 = (tz - (w0 * j1 - w1 * j0)) / iz
            v0 += a0 * dt
            v1 += a1 * dt
            v2 += a2 * dt
            w0 += wd0 * dt
            w1 += wd1 * dt
            w2 += wd2 * dt
            p0 += v0 * dt
            p1 += v1 * dt
            p2 += v2 * dt
            wn = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
            half = 0.5 * wn * dt
            s = 0.5 * dt if half < 1e-12 else math.sin(half) / wn
            ex, ey, ez, ew = w0 * s, w1 * s, w2 * s, math.cos(half)
            nx = qw * ex + qx * ew + qy * ez - qz * ey
            ny = qw * ey - qx * ez + qy * ew + qz * ex
            nz = qw * ez + qx * ey - qy * ex + qz * ew
            nw = qw * ew - qx * ex - qy * ey - qz * ez
            norm = math.sqrt(nx * nx + ny * ny + nz * nz + nw * nw)
            qx, qy, qz, qw = nx / norm, ny / norm, nz / norm, nw / norm
        pos[m, 0], pos[m, 1], pos[m, 2] = p0, p1, p2
        vel[m, 0], vel[m, 1], vel[m, 2] = v0, v1, v2
        quat[m, 0], quat[m, 1], quat[m, 2], quat[m, 3] = qx, qy, qz, qw
        omega[m, 0], omega[m, 1], omega[m, 2] = w0, w1, w2


@intrinsic
def _fma(typingctx, a, b, c):  # type: ignore[no-untyped-def]
    """a·b + c rounded once (LLVM's fma: the hardware instruction where there is one, exact everywhere)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


@njit(inline="always")
def _rot(x: float, y: float, z: float, w: float) -> tuple:
    """The rotation matrix of unit quaternion (x, y, z, w), row by row: ``dynamics.quat_to_rot``'s elements,
    the same operations in the same order."""
    return (
        1 - 2 * (y * y + z * z),
        2 * (x * y - z * w),
        2 * (x * z + y * w),
        2 * (x * y + z * w),
        1 - 2 * (x * x + z * z),
        2 * (y * z - x * w),
        2 * (x * z - y * w),
        2 * (y * z + x * w),
        1 - 2 * (x * x + y * y),
    )


@njit(cache=True, fastmath=False)
def pybullet_wrench(
    pos: np.ndarray,  # (M, 3)
    vel: np.ndarray,  # (M, 3) world frame
    quat: np.ndarray,  # (M, 4) xyzw
    rpm: np.ndarray,  # (M, 4)
    idx: np.ndarray,  # (K,) int rows
    params: np.ndarray,  # packed, see pack_params
    rotors: np.ndarray,  # (4, 3) body-frame rotor positions
    arm_rows: np.ndarray,  # (4, 2) RotorModel.roll_pitch_arm
    half_extents: np.ndarray,  # (3,)
    force: np.ndarray,  # (K, 3) out: body-frame thrust + drag
    tau: np.ndarray,  # (K, 3) out: body-frame torque
) -> float:
    """The PyBullet backend's per-tick wrench for rows idx; returns the lowest box corner's altitude.

    Bit for bit what ``quat_to_rot``, ``RotorModel.rotor_thrusts_n``, ``body_wrench`` and ``drag_body_n``
    compute in numpy on x86-64 with OpenBLAS (episodes did not change when it replaced that code): the
    matrix products there run in OpenBLAS, whose kernels accumulate with fused multiply-adds (gemm: a chain
    over the inner index; gemv: the length-4 dot as four products summed pairwise (0+2)+(1+3), the length-3 one as
    fma(a2, b2, fma(a0, b0, a1·b1))), and the sums and einsums add in index order from zero. The test
    ``test_pybullet_wrench_equals_the_numpy_reference`` holds it to 1e-12 relative (bits depend on the BLAS).
    """
    kf, km = params[0], params[1]
    dx, dy, dz = params[7], params[8], params[9]
    ge_coeff, ge_cap = params[10], params[11]
    s0, s1, s2, s3 = params[13], params[14], params[15], params[16]
    h0, h1, h2 = half_extents[0], half_extents[1], half_extents[2]
    lowest = np.inf
    f = np.empty(4)
    y = np.empty(4)
    for n in range(idx.shape[0]):
        m = idx[n]
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rot(quat[m, 0], quat[m, 1], quat[m, 2], quat[m, 3])
        pz = pos[m, 2]
        reach = _fma(abs(r22), h2, _fma(abs(r20), h0, abs(r21) * h1))
        if pz - reach < lowest:
            lowest = pz - reach
        upright = r22 > 0
        for k in range(4):
            rz = pz + _fma(r22, rotors[k, 2], _fma(r21, rotors[k, 1], r20 * rotors[k, 0]))
            h = max(rz, 1e-3)
            gain = min(ge_coeff / (h * h), ge_cap)
            if not (upright and rz > 0):
                gain = 0.0
            f[k] = kf * rpm[m, k] * rpm[m, k] * (1.0 + gain)
            y[k] = km * rpm[m, k] * rpm[m, k]
        for c in range(2):
            acc = f[0] * arm_rows[0, c]
            acc = _fma(f[1], arm_rows[1, c], acc)
            acc = _fma(f[2], arm_rows[2, c], acc)
            tau[n, c] = _fma(f[3], arm_rows[3, c], acc)
        tau[n, 2] = (y[0] * s0 + y[2] * s2) + (y[1] * s1 + y[3] * s3)
        v0, v1, v2 = vel[m, 0], vel[m, 1], vel[m, 2]
        force[n, 0] = -dx * (((0.0 + r00 * v0) + r10 * v1) + r20 * v2)
        force[n, 1] = -dy * (((0.0 + r01 * v0) + r11 * v1) + r21 * v2)
        force[n, 2] = -dz * (((0.0 + r02 * v0) + r12 * v1) + r22 * v2) + (((f[0] + f[1]) + f[2]) + f[3])
    return lowest


@njit(cache=True, fastmath=False)
def body_rates(quat: np.ndarray, omega: np.ndarray, idx: np.ndarray) -> None:
    """Rows idx of omega (M, 3), world-frame angular velocity, turned in place into body rates Rᵀ·ω.

    Bit for bit ``einsum("mji,mj->mi", quat_to_rot(quat[idx]), omega[idx])`` (index order from zero).
    """
    for n in range(idx.shape[0]):
        m = idx[n]
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rot(quat[m, 0], quat[m, 1], quat[m, 2], quat[m, 3])
        w0, w1, w2 = omega[m, 0], omega[m, 1], omega[m, 2]
        omega[m, 0] = ((0.0 + r00 * w0) + r10 * w1) + r20 * w2
        omega[m, 1] = ((0.0 + r01 * w0) + r11 * w1) + r21 * w2
        omega[m, 2] = ((0.0 + r02 * w0) + r12 * w1) + r22 * w2


@njit(cache=True, fastmath=False)
def store_states(
    s: np.ndarray, idx: np.ndarray, pos: np.ndarray, quat: np.ndarray, vel: np.ndarray, omega: np.ndarray
) -> None:
    """Rows ``s[n]`` = (x, y, z, qx, qy, qz, qw, vx, vy, vz, wx, wy, wz), PyBullet's world-frame state of
    UAV ``idx[n]``, into rows idx of pos, quat, vel and omega, omega turned into body rates (:func:`body_rates`).

    One pass instead of four fancy-index assignments and a call: copies only, so the values are the same."""
    for n in range(idx.shape[0]):
        m = idx[n]
        for c in range(3):
            pos[m, c] = s[n, c]
            vel[m, c] = s[n, 7 + c]
            omega[m, c] = s[n, 10 + c]
        for c in range(4):
            quat[m, c] = s[n, 3 + c]
    body_rates(quat, omega, idx)


def pack_params(model: object) -> np.ndarray:
    """Flatten a :class:`.dynamics.RotorModel` into the kernel's parameter vector."""
    d = model.drone  # type: ignore[attr-defined]
    return np.array(
        [
            d.kf_n_per_rpm2,
            d.km_nm_per_rpm2,
            d.mass_kg,
            d.gravity_mps2,
            *d.inertia_kgm2,
            *d.drag_coeff_n_s_per_m,
            model.ge_coeff,  # type: ignore[attr-defined]
            model.ge_cap,  # type: ignore[attr-defined]
            d.arm_length_m / math.sqrt(2.0),
            *d.rotor_spin,
        ],
        dtype=np.float64,
    )


#: Bits of the per-UAV flags returned by :func:`tick_checks`.
NO_FLY, OUTSIDE, GROUND, REACHED, CONTACT = 1, 2, 4, 8, 16


@njit(inline="always")
def _sq_dist(pos: np.ndarray, i: int, j: int) -> float:
    """Squared distance between rows i and j of (M, 3) positions (one owner of the pair arithmetic)."""
    e0 = pos[i, 0] - pos[j, 0]
    e1 = pos[i, 1] - pos[j, 1]
    e2 = pos[i, 2] - pos[j, 2]
    return e0 * e0 + e1 * e1 + e2 * e2


@njit(cache=True)
def tick_checks(
    pos: np.ndarray,  # (M, 3)
    quat: np.ndarray,  # (M, 4)
    active: np.ndarray,  # (M,) bool
    targets: np.ndarray,  # (M, 3)
    zones: np.ndarray,  # (Z, 4) centre x, centre y, radius, top
    bounds: np.ndarray,  # (3,) airspace extent
    half_extents: np.ndarray,  # (3,)
    d_safe: float,
    crash_d: float,
    target_r: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The analytic safety checks of :mod:`.safety` in one pass: (flags (M,), min_sep (M,), pairs (K, 3)).

    pairs rows are (i, j, touching) for active i < j closer than d_safe; flags use the bits above.
    """
    m = pos.shape[0]
    flags = np.zeros(m, dtype=np.int64)
    min_sep = np.full(m, np.inf)
    d2_safe = d_safe * d_safe
    count = 0
    for i in range(m):
        if not active[i]:
            continue
        for j in range(i + 1, m):
            if not active[j]:
                continue
            d2 = _sq_dist(pos, i, j)
            if d2 < min_sep[i]:
                min_sep[i] = d2
            if d2 < min_sep[j]:
                min_sep[j] = d2
            if d2 < d2_safe:
                count += 1
    pairs = np.empty((count, 3), dtype=np.int64)
    n = 0
    if count:
        for i in range(m):
            if not active[i]:
                continue
            for j in range(i + 1, m):
                if not active[j]:
                    continue
                d = math.sqrt(_sq_dist(pos, i, j))
                if d < d_safe:
                    touching = 1 if d < crash_d else 0
                    pairs[n, 0], pairs[n, 1], pairs[n, 2] = i, j, touching
                    n += 1
                    if touching:
                        flags[i] |= CONTACT
                        flags[j] |= CONTACT
    for i in range(m):
        min_sep[i] = math.sqrt(min_sep[i])
        if not active[i]:
            continue
        x, y, z = pos[i, 0], pos[i, 1], pos[i, 2]
        for k in range(zones.shape[0]):
            dxz, dyz = x - zones[k, 0], y - zones[k, 1]
            if dxz * dxz + dyz * dyz < zones[k, 2] * zones[k, 2] and z < zones[k, 3]:
                flags[i] |= NO_FLY
        if x < 0 or y < 0 or x > bounds[0] or y > bounds[1] or z > bounds[2]:
            flags[i] |= OUTSIDE
        qx, qy, qz, qw = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
        r20 = 2 * (qx * qz - qy * qw)
        r21 = 2 * (qy * qz + qx * qw)
        r22 = 1 - 2 * (qx * qx + qy * qy)
        reach = abs(r20) * half_extents[0] + abs(r21) * half_extents[1] + abs(r22) * half_extents[2]
        if z - reach <= 1e-3:
            flags[i] |= GROUND
        t0, t1, t2 = x - targets[i, 0], y - targets[i, 1], z - targets[i, 2]
        if t0 * t0 + t1 * t1 + t2 * t2 < target_r * target_r:
            flags[i] |= REACHED
    return flags, min_sep, pairs


@njit(cache=True, fastmath=False)
def neighbour_lists(pos: np.ndarray, active: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Each active UAV's active neighbours closer than ``radius`` (M, 3 positions): (offsets (M+1,), ids (P,)).

    UAV i's neighbours are ``ids[offsets[i]:offsets[i + 1]]`` in ascending order: the row-major
    ``np.nonzero(safety.pairwise_distances(pos, active) < radius)`` (tested equal), each pair's distance
    computed once (an (M, M) bool scratch, no float matrices).
    """
    m = pos.shape[0]
    near = np.zeros((m, m), dtype=np.bool_)
    total = 0
    for i in range(m):
        if not active[i]:
            continue
        for j in range(i + 1, m):
            if active[j] and math.sqrt(_sq_dist(pos, i, j)) < radius:
                near[i, j] = near[j, i] = True
                total += 2
    offsets = np.zeros(m + 1, dtype=np.int64)
    ids = np.empty(total, dtype=np.int64)
    n = 0
    for i in range(m):
        for j in range(m):
            if near[i, j]:
                ids[n] = j
                n += 1
        offsets[i + 1] = n
    return offsets, ids


@njit(cache=True, fastmath=False)
def noisy_readings(
    pos: np.ndarray,  # (M, 3) true state, as the rest
    vel: np.ndarray,
    euler: np.ndarray,
    rates: np.ndarray,
    rpm: np.ndarray,  # (M, 4)
    active: np.ndarray,  # (M,) bool
    z: np.ndarray,  # (16·M,) standard normal draws
    stds: np.ndarray,  # (5,) position, velocity, attitude, rate, rpm noise std
    radius: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`.observation.observe`'s arithmetic in one call (yaw is wrapped by the caller).

    ``z`` holds the draws of the five ``rng.normal(0, std, (M, k))`` calls it replaces, in their order; each
    reading is ``true + (0.0 + std·z)``, what ``Generator.normal`` computes, so the bits are the same.
    Returns (pos, vel, euler, rates, rpm, nb_offsets, nb_ids, nb_rel_pos, nb_rel_vel) like ``Observations``.
    """
    m = pos.shape[0]
    out = []
    o = 0
    for q, arr in enumerate((pos, vel, euler, rates)):
        s = stds[q]
        r = np.empty((m, 3))
        for i in range(m):
            for k in range(3):
                r[i, k] = arr[i, k] + (0.0 + s * z[o])
                o += 1
        out.append(r)
    s = stds[4]
    rpm_n = np.empty((m, 4))
    for i in range(m):
        for k in range(4):
            v = rpm[i, k] + (0.0 + s * z[o])
            o += 1
            rpm_n[i, k] = 0.0 if v < 0.0 else v  # np.maximum(v, 0): v is never −0 (noise is 0.0 + …)
    offsets, ids = neighbour_lists(pos, active, radius)
    p_n, v_n = out[0], out[1]
    rel_p = np.empty((ids.shape[0], 3))
    rel_v = np.empty((ids.shape[0], 3))
    for i in range(m):
        for n in range(offsets[i], offsets[i + 1]):
            j = ids[n]
            for k in range(3):
                rel_p[n, k] = p_n[j, k] - p_n[i, k]
                rel_v[n, k] = v_n[j, k] - v_n[i, k]
    return out[0], out[1], out[2], out[3], rpm_n, offsets, ids, rel_p, rel_v


@njit(cache=True, fastmath=False)
def euler_args(q: np.ndarray) -> np.ndarray:
    """(5, M): the arguments of :func:`.dynamics.quat_to_euler`'s arctan2 (roll), arcsin (pitch, clipped to
    [−1, 1]) and arctan2 (yaw) for quaternions (M, 4) xyzw. The trigonometry stays numpy's: its SIMD
    arctan2/arcsin round differently from libm's, which is what compiled code would call."""
    m = q.shape[0]
    out = np.empty((5, m))
    for i in range(m):
        x, y, z, w = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        out[0, i] = 2 * (w * x + y * z)
        out[1, i] = 1 - 2 * (x * x + y * y)
        s = 2 * (w * y - z * x)
        if s < -1.0:
            s = -1.0
        elif s > 1.0:
            s = 1.0
        out[2, i] = s
        out[3, i] = 2 * (w * z + x * y)
        out[4, i] = 1 - 2 * (y * y + z * z)
    return out


@njit(cache=True, fastmath=False)
def reward_rows(
    progress: np.ndarray,  # (M,) R_tran's progress factor (rewards.transport_progress; numpy's exp, see euler_args)
    rpm: np.ndarray,  # (M, 4)
    euler: np.ndarray,  # (M, 3)
    wr_bps: np.ndarray,  # (M,)
    collided: np.ndarray,  # (M,) bool
    handover: np.ndarray,  # (M,) bool
    consts: np.ndarray,  # (7,) α1, α2, α3, rpm_scale, rate_scale_bps, ρ_crash, β_ho
) -> np.ndarray:
    """:func:`.rewards.uav_rewards` after its progress factor, bit for bit: numpy's row einsums add in two lanes,
    (0 + 2) + (1 + 3) for four terms and (0 + 2) + 1 for three, and −β·0 is −0."""
    a1, a2, a3, scale = consts[0], consts[1], consts[2], consts[3]
    rate_scale, rho, neg_beta = consts[4], consts[5], -consts[6]
    m = rpm.shape[0]
    out = np.empty((m, 4))
    for i in range(m):
        s0, s1, s2, s3 = rpm[i, 0] * scale, rpm[i, 1] * scale, rpm[i, 2] * scale, rpm[i, 3] * scale
        effort = (s0 * s0 + s2 * s2) + (s1 * s1 + s3 * s3)
        e0, e1, e2 = euler[i, 0], euler[i, 1], euler[i, 2]
        tilt = (e0 * e0 + e2 * e2) + e1 * e1
        out[i, 0] = a1 * progress[i] - a2 * effort - a3 * tilt
        out[i, 1] = wr_bps[i] / rate_scale
        out[i, 2] = rho if collided[i] else 0.0
        out[i, 3] = neg_beta * (1.0 if handover[i] else 0.0)
    return out
