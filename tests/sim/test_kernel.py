"""The compiled kernels (skylane.sim.kernels) equal the numpy references of sim_reference.py."""

from __future__ import annotations

import numpy as np
import pytest

from skylane.schemas import NoFlyZone, SimConfig
from skylane.sim.drone import hover_rpm, load_drone_model
from skylane.sim.dynamics import RotorModel, quat_to_euler, quat_to_rot
from skylane.sim.kernels.pairs import neighbour_lists, pairs_within
from skylane.sim.kernels.physics import LAYOUT, P, body_rates, integrate_tick, pack_params, store_states
from skylane.sim.kernels.safety import CONTACT, GROUND, NO_FLY, OUTSIDE, REACHED, tick_checks

from . import sim_reference as ref


def _random_state(rng: np.random.Generator, m: int):
    pos = rng.uniform([0, 0, 0.05], [1000, 1000, 300], (m, 3))
    pos[:3, 2] = [0.1, 0.3, 0.8]  # some rotors inside the ground-effect range
    vel = rng.normal(0, 5, (m, 3))
    q = rng.normal(0, 1, (m, 4))
    q[:, 3] += 6.0  # mostly upright
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    omega = rng.normal(0, 1, (m, 3))
    return pos, vel, q, omega


def test_integrate_tick_equals_numpy_substeps() -> None:
    rng = np.random.default_rng(3)
    model = RotorModel(load_drone_model())
    m = 40
    pos, vel, q, omega = _random_state(rng, m)
    rpm = hover_rpm(model.drone) + rng.normal(0, 800, (m, 4))
    want = (pos.copy(), vel.copy(), q.copy(), omega.copy())
    for _ in range(12):
        want = ref.explicit_substep(model, *want, rpm, 1 / 240)
    out = [a.copy() for a in (pos, vel, q, omega)]
    integrate_tick(*out, rpm, np.arange(m), pack_params(model), model.rotors_body, 12, 1 / 240)
    for a, b in zip(out, want, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)


def test_integrate_tick_leaves_rows_outside_idx_untouched() -> None:
    model = RotorModel(load_drone_model())
    rng = np.random.default_rng(1)
    pos, vel, q, omega = _random_state(rng, 5)
    before = pos.copy()
    integrate_tick(
        pos,
        vel,
        q,
        omega,
        np.full((5, 4), 9000.0),
        np.array([1, 3]),
        pack_params(model),
        model.rotors_body,
        12,
        1 / 240,
    )
    np.testing.assert_array_equal(pos[[0, 2, 4]], before[[0, 2, 4]])
    assert not np.allclose(pos[[1, 3]], before[[1, 3]])


def test_pack_params_follows_the_named_layout() -> None:
    model = RotorModel(load_drone_model())
    p = pack_params(model)
    d = model.drone
    assert p.shape == (LAYOUT.size,) == (int(P.LEN),)
    assert p[P.mass] == d.mass_kg and p[P.g] == d.gravity_mps2
    assert list(p[P.inertia : P.inertia + 3]) == list(d.inertia_kgm2)
    assert list(p[P.spin : P.spin + 4]) == list(d.rotor_spin)
    with pytest.raises(ValueError, match="missing fields"):
        LAYOUT.pack(kf=1.0)


def test_tick_checks_equal_the_numpy_safety_functions() -> None:
    rng = np.random.default_rng(5)
    cfg = SimConfig(no_fly_zones=[NoFlyZone(center_xy_m=(500, 500), radius_m=80, height_m=200)])
    m = 60
    pos = rng.uniform([-20, -20, -1], [1020, 1020, 310], (m, 3))
    pos[10:20] = pos[10] + rng.normal(0, 3, (10, 3))  # a tight cluster: close pairs and contacts
    pos[30] = [500, 510, 100]
    q = np.tile([0, 0, 0, 1.0], (m, 1))
    active = rng.random(m) > 0.1
    targets = pos + rng.normal(0, 8, (m, 3))
    half = np.array(load_drone_model().body_half_extents_m)
    zones = np.array([[500, 500, 80, 200.0]])
    pairs, d = pairs_within(pos, active, cfg.d_safe_m)
    flags, min_sep, touching = tick_checks(
        pos, q, active, targets, zones, np.array(cfg.airspace_m), half, pairs, d, 1.0, 10.0
    )
    dist = ref.pairwise_distances(pos, active)
    np.testing.assert_array_equal(pairs, ref.close_pairs(dist, cfg.d_safe_m))
    np.testing.assert_allclose(d, dist[pairs[:, 0], pairs[:, 1]], rtol=1e-15)
    np.testing.assert_array_equal(pairs[touching], ref.close_pairs(dist, 1.0))
    nearest = dist.min(axis=1)
    np.testing.assert_allclose(min_sep, np.where(nearest < cfg.d_safe_m, nearest, np.inf), rtol=1e-15)
    a = active
    assert np.array_equal((flags & NO_FLY) != 0, ref.in_no_fly(pos, cfg) & a)
    assert np.array_equal((flags & OUTSIDE) != 0, ref.out_of_airspace(pos, cfg) & a)
    assert np.array_equal((flags & GROUND) != 0, ref.touching_ground(pos, quat_to_rot(q), half) & a)
    assert np.array_equal((flags & REACHED) != 0, (np.linalg.norm(pos - targets, axis=1) < 10) & a)
    contact = np.zeros(m, bool)
    contact[ref.close_pairs(dist, 1.0).ravel()] = True
    assert np.array_equal((flags & CONTACT) != 0, contact)
    assert len(pairs) > 0 and (flags & NO_FLY).any() and (flags & OUTSIDE).any()


def test_neighbour_lists_equal_the_numpy_distance_matrix() -> None:
    rng = np.random.default_rng(11)
    cases = [(1, 50.0), (2, 50.0), (30, 120.0), (60, 250.0), (45, 1e-6), (300, 60.0), (400, 2000.0), (200, 5.0)]
    for m, radius in cases:
        pos = rng.uniform([0, 0, 100], [1000, 1000, 300], (m, 3))
        if m > 10:
            pos[3:9] = pos[3] + rng.normal(0, 40, (6, 3))  # a cluster: many neighbours
            pos[10:14] = pos[10]  # coincident UAVs (distance 0)
            pos[20, 0] = -30.0  # outside the airspace
        if m == 200:
            pos = np.round(pos / 5.0) * 5.0  # on the cell boundaries: pairs exactly one radius apart
        active = rng.random(m) > 0.2
        offsets, ids = neighbour_lists(pos, active, radius)
        dist = ref.pairwise_distances(pos, active)
        rows, cols = np.nonzero(dist < radius)
        np.testing.assert_array_equal(ids, cols)
        np.testing.assert_array_equal(offsets, np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=m))]))
        pairs, d = pairs_within(pos, active, radius)
        np.testing.assert_array_equal(pairs, ref.close_pairs(dist, radius))
        np.testing.assert_allclose(d, dist[pairs[:, 0], pairs[:, 1]], rtol=1e-15)  # einsum's order: SIMD width
        assert (m < 30 or radius < 1) or len(ids) > 0


def test_pairs_within_equals_all_pairs_on_random_clusters() -> None:
    """Clustered, spread and lattice positions at radii from below to above the spacing (the grid's cell
    pruning and widening included): the same pairs and distances as the distance matrix."""
    rng = np.random.default_rng(21)
    for trial in range(30):
        m = int(rng.integers(2, 400))
        pos = rng.uniform([0, 0, 100], [1000, 1000, 300], (m, 3))
        k = int(rng.integers(0, m))
        pos[:k] = pos[0] + rng.normal(0, rng.uniform(1, 80), (k, 3))
        if trial % 3 == 0:
            pos = np.round(pos / 15.0) * 15.0  # a lattice: many pairs exactly at the spacing
        radius = float(rng.choice([1.0, 5.0, 15.0, 60.0, 150.0]))
        active = rng.random(m) > 0.1
        dist = ref.pairwise_distances(pos, active)
        pairs, d = pairs_within(pos, active, radius)
        np.testing.assert_array_equal(pairs, ref.close_pairs(dist, radius), err_msg=f"trial {trial}")
        np.testing.assert_allclose(d, dist[pairs[:, 0], pairs[:, 1]], rtol=1e-15)


def test_pairs_within_ignores_non_finite_positions() -> None:
    pos = np.array([[0.0, 0, 0], [1.0, 0, 0], [np.nan, 0, 0], [0.5, np.inf, 0]])
    pairs, d = pairs_within(pos, np.ones(4, dtype=bool), 10.0)
    assert pairs.tolist() == [[0, 1]] and d.tolist() == [1.0]


def test_euler_matches_pybullet_convention() -> None:
    import pybullet as p

    rng = np.random.default_rng(2)
    q = rng.normal(0, 1, (20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    ours = quat_to_euler(q)
    theirs = np.array([p.getEulerFromQuaternion(x) for x in q])
    np.testing.assert_allclose(ours, theirs, atol=1e-9)
    mats = np.array([np.reshape(p.getMatrixFromQuaternion(x), (3, 3)) for x in q])
    np.testing.assert_allclose(quat_to_rot(q), mats, atol=1e-9)


def test_pybullet_wrench_equals_the_numpy_reference() -> None:
    """To 1e-12 relative: numpy's matrix products sum in an order (and with FMAs) that depends on the CPU and
    the BLAS build; the kernel sums in index order."""
    from skylane.sim.kernels.physics import pybullet_wrench

    model = RotorModel(load_drone_model())
    half = np.asarray(model.drone.body_half_extents_m)
    rng = np.random.default_rng(7)
    for k in [*range(1, 41), 64, 200]:
        pos, vel, q, _ = _random_state(rng, k + 12)
        pos[5:8, 2] = [-0.05, 0.0, 0.02]  # rotors at and below the ground
        vel[8] = 0.0  # exact zeros: the sign of a zero drag term must match too
        q[9] = [0.0, 0.0, 0.0, 1.0]
        q[10] = [1.0, 0.0, 0.0, 0.0]  # upside down: no ground effect
        rpm = hover_rpm(model.drone) + rng.normal(0, 800, (k + 12, 4))
        rpm[11] = hover_rpm(model.drone)  # symmetric rotors: torques that cancel to zero
        idx = np.sort(rng.choice(k + 12, k, replace=False))
        force, tau = np.empty((k, 3)), np.empty((k, 3))
        lowest = pybullet_wrench(pos, vel, q, rpm, idx, pack_params(model), model.rotors_body, half, force, tau)
        ref_f, ref_t, ref_low = ref.pybullet_wrench(model, pos[idx], vel[idx], q[idx], rpm[idx])
        np.testing.assert_allclose(force, ref_f, rtol=1e-12, atol=1e-12 * np.abs(ref_f).max(), err_msg=str(k))
        np.testing.assert_allclose(tau, ref_t, rtol=1e-12, atol=1e-12 * np.abs(ref_t).max(), err_msg=str(k))
        assert lowest == pytest.approx(ref_low, rel=1e-12, abs=1e-12)


def test_body_rates_equal_the_rotated_world_rates() -> None:
    """To 1e-13: numpy's einsum sums in an order that depends on the CPU's SIMD width."""

    rng = np.random.default_rng(8)
    for m in (3, 4, 30, 77):
        _, _, q, omega = _random_state(rng, m)
        omega[0] = 0.0
        idx = np.flatnonzero(rng.random(m) < 0.8)
        want = omega.copy()
        want[idx] = np.einsum("mji,mj->mi", quat_to_rot(q[idx]), omega[idx])
        body_rates(q, omega, idx)
        np.testing.assert_allclose(omega, want, rtol=1e-13, atol=1e-13 * np.abs(want).max())


def test_store_states_equals_row_assignment_then_body_rates() -> None:
    """The PyBullet read-back kernel: rows of s into the state arrays, bit for bit the four fancy-index
    assignments and body_rates; rows not in idx untouched."""

    rng = np.random.default_rng(9)
    for m in (1, 5, 30):
        pos, vel, quat, omega = (rng.standard_normal((m, c)) for c in (3, 3, 4, 3))
        idx = np.flatnonzero(rng.random(m) < 0.7)
        s = rng.standard_normal((idx.size, 13))
        s[:, 3:7] /= np.linalg.norm(s[:, 3:7], axis=1, keepdims=True)
        expect = [a.copy() for a in (pos, quat, vel, omega)]
        expect[0][idx], expect[1][idx], expect[2][idx], expect[3][idx] = s[:, :3], s[:, 3:7], s[:, 7:10], s[:, 10:]
        body_rates(expect[1], expect[3], idx)
        store_states(s, idx, pos, quat, vel, omega)
        for got, want in zip((pos, quat, vel, omega), expect, strict=True):
            assert np.array_equal(got, want)


def test_observe_is_bit_equal_to_five_seeded_normal_draws() -> None:
    """observe's one draw + kernel gives what the per-quantity numpy code gave, noise and neighbours alike."""
    from skylane.sim.observation import observe
    from skylane.sim.state import KinematicState

    rng = np.random.default_rng(12)
    cfg = SimConfig(rpm_noise_std=40.0, perception_radius_m=150.0)
    m = 30
    pos, vel, q, omega = _random_state(rng, m)
    pos[4:10] = pos[4] + rng.normal(0, 50, (6, 3))  # neighbours in range
    rpm = np.full((m, 4), 5000.0)
    rpm[:3] = 0.0  # inactive rotors: noisy rpm floored at 0
    active = rng.random(m) > 0.2
    state = KinematicState(pos, vel, q, quat_to_euler(q), omega, rpm, active)
    got = observe(state, cfg, np.random.default_rng(5))
    r = np.random.default_rng(5)
    p_n = pos + r.normal(0.0, cfg.position_noise_std_m, (m, 3))
    v_n = vel + r.normal(0.0, cfg.velocity_noise_std_mps, (m, 3))
    e_n = state.euler_rad + r.normal(0.0, cfg.attitude_noise_std_rad, (m, 3))
    e_n[:, 2] = np.angle(np.exp(1j * e_n[:, 2]))
    w_n = omega + r.normal(0.0, cfg.rate_noise_std_radps, (m, 3))
    rpm_n = np.maximum(rpm + r.normal(0.0, cfg.rpm_noise_std, (m, 4)), 0.0)
    offsets, cols = neighbour_lists(pos, active, cfg.perception_radius_m)
    rows = np.repeat(np.arange(m), np.diff(offsets))
    expect = (p_n, v_n, e_n, w_n, rpm_n, offsets, cols, p_n[cols] - p_n[rows], v_n[cols] - v_n[rows])
    fields = ("position_m", "velocity_mps", "euler_rad", "angular_velocity_radps", "rpm", "nb_offsets", "nb_ids")
    for name, want in zip((*fields, "nb_rel_position_m", "nb_rel_velocity_mps"), expect, strict=True):
        assert getattr(got, name).tobytes() == want.tobytes(), name
    assert len(cols) > 0 and (rpm_n == 0).any()


def test_the_kernels_yaw_wrap_is_numpy_angle_of_exp() -> None:
    """The noisy yaw wrapped in the kernel equals np.angle(np.exp(1j·ψ)) bit for bit: at the ±π seam, ±0,
    tiny and large angles exactly (no attitude noise, so the reading is the angle itself), and over random
    noisy readings."""
    from skylane.sim.kernels.observation import noisy_readings

    rng = np.random.default_rng(15)
    seam = [np.pi, -np.pi, np.nextafter(np.pi, 4), np.nextafter(-np.pi, -4), 0.0, -0.0, 1e-300, -5e-324, 3 * np.pi]
    spread = np.concatenate([rng.uniform(-7, 7, 2000), rng.normal(0, 1e3, 2000)])
    for yaw, std in ((np.array(seam), 0.0), (spread, 0.01)):
        m = len(yaw)
        euler = np.zeros((m, 3))
        euler[:, 2] = yaw
        zeros = np.zeros((m, 3))
        out, rpm_n, rel = np.empty((4, m, 3)), np.empty((m, 4)), np.empty((2, 0, 3))
        z = rng.standard_normal(16 * m)
        noisy_readings(zeros, zeros, euler, zeros, np.zeros((m, 4)), z, np.array([0.0, 0.0, std, 0.0, 0.0]),
                       np.zeros(m + 1, np.int64), np.zeros(0, np.int64), out, rpm_n, rel)  # fmt: skip
        reading = yaw + (0.0 + std * z[6 * m : 9 * m].reshape(m, 3)[:, 2])  # Generator.normal's arithmetic
        if std == 0.0:
            assert reading.tobytes() == (yaw + 0.0).tobytes()  # the seam values themselves (−0 reads as +0)
        assert out[2, :, 2].tobytes() == np.angle(np.exp(1j * reading)).tobytes()


def test_quat_to_euler_is_bit_equal_to_the_numpy_formula() -> None:
    rng = np.random.default_rng(13)
    for m in (1, 2, 30, 500):
        q = rng.normal(0, 1, (m, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        q[0] = [np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0]  # pitch at ±90°: the arcsin argument clipped
        x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        ref = np.empty((m, 3))
        np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y), out=ref[:, 0])
        np.arcsin(np.minimum(np.maximum(2 * (w * y - z * x), -1.0), 1.0), out=ref[:, 1])
        np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z), out=ref[:, 2])
        assert quat_to_euler(q).tobytes() == ref.tobytes()


@pytest.mark.parametrize("progress", ["normalised", "paper_exp"])
def test_uav_rewards_equal_the_numpy_formula(progress: str) -> None:
    """To 1e-13 relative to the largest term: the kernel sums in index order, numpy's row einsums in an order
    that depends on the CPU's SIMD width."""
    from skylane.schemas import RewardConfig
    from skylane.sim.rewards import uav_rewards

    rng = np.random.default_rng(14)
    cfg = RewardConfig(transport_progress=progress)
    for m in (1, 3, 30, 200):
        dist = rng.uniform(0, 800, m)
        dist[0] = 0.3
        length = rng.uniform(400, 750, m)
        rpm = rng.uniform(0, 12000, (m, 4))
        euler = rng.normal(0, 0.3, (m, 3))
        wr = rng.uniform(0, 5e7, m)
        collided, handover = rng.random(m) < 0.3, rng.random(m) < 0.3
        want = ref.uav_rewards(dist, length, rpm, euler, wr, collided, handover, cfg)
        got = uav_rewards(dist, rpm, euler, wr, collided, handover, cfg, length)
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13 * np.abs(want).max())
