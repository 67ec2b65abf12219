"""The rigid-body quadrotor law compiled: rotor wrench, one decision tick of semi-implicit Euler sub-steps,
and the PyBullet backend's per-tick wrench and state read-back.

One wrench law serves both backends (:func:`_wrench`): per rotor k the thrust F_k = kF·P_k² times
(1 + Shi et al.'s ground-effect gain at the rotor's height, while upright and above ground), the paper's
X-configuration torques τx = a(F1 − F2 − F3 + F4), τy = a(F1 + F2 − F3 − F4) (a = L/√2), τz = Σ spin_k·kT·P_k²,
and drag −D·v in body axes. :func:`integrate_tick` integrates x'' = (R·F − F_g)/M, J·ω' = τ − ω × Jω for all
UAVs and all sub-steps of a tick in one call (tested equal to the numpy sub-step of the reference to 1e-9);
:func:`pybullet_wrench` hands the same wrench to PyBullet. Quaternions are (x, y, z, w) like PyBullet's.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from skylane.runtime.packed import ParamLayout

#: The parameter vector of :func:`integrate_tick` and :func:`pybullet_wrench`, built by :func:`pack_params`.
LAYOUT = ParamLayout(
    "PhysicsParam",
    (
        ("kf", 1),  # N/RPM²
        ("km", 1),  # N·m/RPM²
        ("mass", 1),  # kg
        ("g", 1),  # m/s²
        ("inertia", 3),  # kg·m², body axes
        ("drag", 3),  # N·s/m, body axes
        ("ge_coeff", 1),  # ground_effect_coeff·(r_P/4)², m²
        ("ge_cap", 1),  # largest ground-effect gain
        ("arm", 1),  # L/√2, m
        ("spin", 4),  # rotor spin signs
    ),
)
P = LAYOUT.index


def pack_params(model: object) -> np.ndarray:
    """The kernels' parameter vector of a :class:`..dynamics.RotorModel`."""
    d = model.drone  # type: ignore[attr-defined]
    return LAYOUT.pack(
        kf=d.kf_n_per_rpm2,
        km=d.km_nm_per_rpm2,
        mass=d.mass_kg,
        g=d.gravity_mps2,
        inertia=d.inertia_kgm2,
        drag=d.drag_coeff_n_s_per_m,
        ge_coeff=model.ge_coeff,  # type: ignore[attr-defined]
        ge_cap=model.ge_cap,  # type: ignore[attr-defined]
        arm=d.arm_length_m / math.sqrt(2.0),
        spin=d.rotor_spin,
    )


@njit(inline="always")
def _rot(x: float, y: float, z: float, w: float) -> tuple:
    """The rotation matrix (body → world) of unit quaternion (x, y, z, w), row by row."""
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


@njit(inline="always")
def _wrench(
    pz: float,
    r: tuple,
    v0: float,
    v1: float,
    v2: float,
    base: np.ndarray,  # (4,) kF·P² per rotor
    yaw_tau: float,  # Σ spin·kT·P²
    rotors: np.ndarray,  # (4, 3) body-frame rotor positions
    params: np.ndarray,
) -> tuple:
    """Body-frame force (thrust + drag) and torque of one UAV at altitude pz, attitude r, world velocity v."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    ge_coeff, ge_cap, arm = params[P.ge_coeff], params[P.ge_cap], params[P.arm]
    f1 = f2 = f3 = f4 = 0.0
    for k in range(4):
        rz = pz + r20 * rotors[k, 0] + r21 * rotors[k, 1] + r22 * rotors[k, 2]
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
    # drag −D·v in body axes, v_body = Rᵀ v
    b0 = -params[P.drag] * (r00 * v0 + r10 * v1 + r20 * v2)
    b1 = -params[P.drag + 1] * (r01 * v0 + r11 * v1 + r21 * v2)
    b2 = -params[P.drag + 2] * (r02 * v0 + r12 * v1 + r22 * v2) + thrust
    return b0, b1, b2, tx, ty, yaw_tau


@njit(inline="always")
def _rotor_terms(rpm: np.ndarray, m: int, params: np.ndarray, base: np.ndarray) -> float:
    """base[k] = kF·P_k² of UAV m's rotors (in place); returns the yaw torque Σ spin_k·kT·P_k²."""
    kf, km = params[P.kf], params[P.km]
    yaw_tau = 0.0
    for k in range(4):
        base[k] = kf * rpm[m, k] * rpm[m, k]
        yaw_tau += params[P.spin + k] * km * rpm[m, k] * rpm[m, k]
    return yaw_tau


@njit(cache=True, fastmath=False)
def integrate_tick(
    pos: np.ndarray,  # (M, 3) in/out
    vel: np.ndarray,  # (M, 3) in/out
    quat: np.ndarray,  # (M, 4) xyzw in/out
    omega: np.ndarray,  # (M, 3) body rates in/out
    rpm: np.ndarray,  # (M, 4)
    idx: np.ndarray,  # (K,) int rows to integrate
    params: np.ndarray,  # LAYOUT
    rotors: np.ndarray,  # (4, 3) body-frame rotor positions
    substeps: int,
    dt: float,
) -> None:
    """``substeps`` semi-implicit Euler steps of dt for rows idx (velocities first, then poses from the new
    velocities, Bullet's order), RPMs held."""
    mass, g = params[P.mass], params[P.g]
    ix, iy, iz = params[P.inertia], params[P.inertia + 1], params[P.inertia + 2]
    base = np.empty(4)
    for n in range(idx.shape[0]):
        m = idx[n]
        p0, p1, p2 = pos[m, 0], pos[m, 1], pos[m, 2]
        v0, v1, v2 = vel[m, 0], vel[m, 1], vel[m, 2]
        qx, qy, qz, qw = quat[m, 0], quat[m, 1], quat[m, 2], quat[m, 3]
        w0, w1, w2 = omega[m, 0], omega[m, 1], omega[m, 2]
        yaw_tau = _rotor_terms(rpm, m, params, base)
        for _ in range(substeps):
            r = _rot(qx, qy, qz, qw)
            b0, b1, b2, tx, ty, tz = _wrench(p2, r, v0, v1, v2, base, yaw_tau, rotors, params)
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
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


@njit(cache=True, fastmath=False)
def pybullet_wrench(
    pos: np.ndarray,  # (M, 3)
    vel: np.ndarray,  # (M, 3) world frame
    quat: np.ndarray,  # (M, 4) xyzw
    rpm: np.ndarray,  # (M, 4)
    idx: np.ndarray,  # (K,) int rows
    params: np.ndarray,  # LAYOUT
    rotors: np.ndarray,  # (4, 3) body-frame rotor positions
    half_extents: np.ndarray,  # (3,)
    force: np.ndarray,  # (K, 3) out: body-frame thrust + drag
    tau: np.ndarray,  # (K, 3) out: body-frame torque
) -> float:
    """The PyBullet backend's per-tick wrench (:func:`_wrench`) for rows idx; returns the altitude of the lowest
    corner of any of their collision boxes (the ground plane's trigger)."""
    h0, h1, h2 = half_extents[0], half_extents[1], half_extents[2]
    lowest = np.inf
    base = np.empty(4)
    for n in range(idx.shape[0]):
        m = idx[n]
        r = _rot(quat[m, 0], quat[m, 1], quat[m, 2], quat[m, 3])
        pz = pos[m, 2]
        reach = abs(r[6]) * h0 + abs(r[7]) * h1 + abs(r[8]) * h2
        if pz - reach < lowest:
            lowest = pz - reach
        yaw_tau = _rotor_terms(rpm, m, params, base)
        b0, b1, b2, tx, ty, tz = _wrench(pz, r, vel[m, 0], vel[m, 1], vel[m, 2], base, yaw_tau, rotors, params)
        force[n, 0], force[n, 1], force[n, 2] = b0, b1, b2
        tau[n, 0], tau[n, 1], tau[n, 2] = tx, ty, tz
    return lowest


@njit(cache=True, fastmath=False)
def body_rates(quat: np.ndarray, omega: np.ndarray, idx: np.ndarray) -> None:
    """Rows idx of omega (M, 3), world-frame angular velocity, turned in place into body rates Rᵀ·ω."""
    for n in range(idx.shape[0]):
        m = idx[n]
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rot(quat[m, 0], quat[m, 1], quat[m, 2], quat[m, 3])
        w0, w1, w2 = omega[m, 0], omega[m, 1], omega[m, 2]
        omega[m, 0] = r00 * w0 + r10 * w1 + r20 * w2
        omega[m, 1] = r01 * w0 + r11 * w1 + r21 * w2
        omega[m, 2] = r02 * w0 + r12 * w1 + r22 * w2


@njit(cache=True, fastmath=False)
def store_states(
    s: np.ndarray, idx: np.ndarray, pos: np.ndarray, quat: np.ndarray, vel: np.ndarray, omega: np.ndarray
) -> None:
    """Rows ``s[n]`` = (x, y, z, qx, qy, qz, qw, vx, vy, vz, wx, wy, wz), PyBullet's world-frame state of
    UAV ``idx[n]``, into rows idx of pos, quat, vel and omega, omega turned into body rates (:func:`body_rates`)."""
    for n in range(idx.shape[0]):
        m = idx[n]
        for c in range(3):
            pos[m, c] = s[n, c]
            vel[m, c] = s[n, 7 + c]
            omega[m, c] = s[n, 10 + c]
        for c in range(4):
            quat[m, c] = s[n, 3 + c]
    body_rates(quat, omega, idx)


@njit(cache=True, fastmath=False)
def euler_args(q: np.ndarray, out: np.ndarray) -> None:
    """Writes ``out`` (5, M): the arguments of :func:`..dynamics.quat_to_euler`'s arctan2 (roll), arcsin (pitch,
    clipped to [−1, 1]) and arctan2 (yaw) for quaternions (M, 4) xyzw. The trigonometry stays numpy's (one
    vectorized call per angle a tick)."""
    for i in range(q.shape[0]):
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
