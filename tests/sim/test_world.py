"""World API on both backends: missions, reset determinism, RPM sanitising, safety events, observations."""

from __future__ import annotations

import numpy as np
import pytest

from skylane.schemas import NoFlyZone, SimConfig, UavObservation, WorldState
from skylane.sim.missions import spawn_boxes
from skylane.sim.world import World

BACKENDS = ["pybullet", "vectorized"]


@pytest.fixture(params=BACKENDS)
def backend(request) -> str:
    return request.param


def _world(backend: str, n: int = 5, seed: int = 1, **cfg) -> World:
    return World(SimConfig(backend=backend, **cfg), n, seed)


def test_missions_are_seeded_in_the_corridor_and_separated(backend: str) -> None:
    with _world(backend, 30, seed=4) as w:
        cfg = w.config
        origin_box, target_box = spawn_boxes(cfg)
        for pts, box in ((w.origins_m, origin_box), (w.targets_m, target_box)):
            assert pts.shape == (30, 3)
            assert np.all(pts >= box.lo) and np.all(pts <= box.hi)
            assert np.all((pts[:, 2] >= 107.5) & (pts[:, 2] <= 292.5))  # band inset by half a pitch
            d = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(30) * 1e9
            assert d.min() > cfg.d_safe_m
        first = w.origins_m.copy(), w.targets_m.copy()
        w.reset(4)
        np.testing.assert_array_equal(w.origins_m, first[0])
        w.reset(5)
        assert not np.allclose(w.origins_m, first[0])
        s = w.state()
        np.testing.assert_allclose(s.positions_m, w.origins_m)
        assert np.all(s.velocities_mps == 0) and np.all(s.active)
        np.testing.assert_allclose(s.rpm, w.hover_rpm)


def _fly(w: World, seed: int, ticks: int = 40) -> np.ndarray:
    w.reset(seed)
    rng = np.random.default_rng(99)
    out = []
    for _ in range(ticks):
        w.step(w.hover_rpm + rng.normal(0, 30, (w.n_uavs, 4)))
        out.append(w.state().positions_m)
    return np.array(out)


def test_same_seed_gives_identical_trajectories_after_reset(backend: str) -> None:
    with _world(backend) as w:
        a = _fly(w, 3)
        _fly(w, 8)
        b = _fly(w, 3)
    np.testing.assert_array_equal(a, b)


def test_hover_rpm_holds_position(backend: str) -> None:
    with _world(backend) as w:
        for _ in range(100):
            ev = w.step(np.full((5, 4), w.hover_rpm))
        s = w.state()
        assert np.abs(s.positions_m - w.origins_m).max() < 1e-3
        assert ev.clip_count == 0 and np.all(s.active)


def test_bad_rpms_are_clipped_counted_and_never_reach_the_physics(backend: str) -> None:
    with _world(backend, 3) as w:
        rpm = np.full((3, 4), w.hover_rpm)
        rpm[0, 0] = np.nan
        rpm[1, 1] = -50.0
        rpm[2, 2] = 1e9
        rpm[2, 3] = np.inf
        ev = w.step(rpm)
        assert ev.clip_count == 4 and ev.nan_count == 2
        assert list(ev.clipped_per_uav) == [1, 1, 2]
        s = w.state()
        assert np.all(np.isfinite(s.positions_m)) and np.all(np.isfinite(s.quaternions_xyzw))
        assert s.rpm[0, 0] == pytest.approx(w.hover_rpm)
        assert s.rpm[1, 1] == w.drone.rpm_min and s.rpm[2, 2] == w.drone.rpm_max
        w.step(np.full((3, 4), w.hover_rpm))
        assert w.clip_count == 4
        with pytest.raises(ValueError, match=r"rpm must have shape \(3, 4\)"):
            w.step(np.zeros((2, 4)))


@pytest.mark.parametrize(
    ("kwargs", "n", "message"),
    [
        ({}, 5000, "do not fit the spawn area"),
        ({"no_fly_zones": [NoFlyZone(center_xy_m=(200.0, 500.0), radius_m=30.0)]}, 5, "covers origin spawn points"),
        ({"no_fly_zones": [NoFlyZone(center_xy_m=(800.0, 450.0), radius_m=30.0)]}, 5, "covers target spawn points"),
        ({"spawn_spacing_m": 8.0}, 5, "must exceed 2·d_safe_m"),
        ({"spawn_depth_m": 600.0}, 5, "boxes overlap"),
    ],
)
def test_invalid_scenarios_are_refused_with_what_to_change(kwargs: dict, n: int, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        World(SimConfig(backend="vectorized", **kwargs), n, 0)


def test_non_positive_step_sizes_are_refused() -> None:
    with pytest.raises(ValueError):
        SimConfig(physics_hz=0)
    bad = SimConfig.model_construct(**{**SimConfig().model_dump(), "physics_hz": 0})
    with pytest.raises(ValueError, match="must be positive"):
        World(bad, 3, 0)


def _placed(backend: str, origins, targets=None, **cfg) -> World:
    origins = np.asarray(origins, dtype=float)
    targets = np.tile([900.0, 500.0, 200.0], (len(origins), 1)) if targets is None else np.asarray(targets)
    w = World(SimConfig(backend=backend, **cfg), len(origins), 0)
    w.reset(0, origins_m=origins, targets_m=targets)
    return w


def test_close_pairs_are_violations_contacts_are_crashes(backend: str) -> None:
    origins = [[200, 500, 150], [203, 500, 150], [400, 500, 150], [400.5, 500, 150], [600, 500, 150]]
    with _placed(backend, origins) as w:
        ev = w.step(np.full((5, 4), w.hover_rpm))
        assert sorted(map(tuple, ev.collisions.tolist())) == [(0, 1), (2, 3)]
        assert ev.contacts.tolist() == [[2, 3]]
        assert sorted(ev.deactivated.tolist()) == [2, 3]
        assert list(w.active) == [True, True, False, False, True]
        assert ev.min_separation_m[0] == pytest.approx(3.0, abs=1e-3)
        frozen = w.state().positions_m[[2, 3]]
        for _ in range(20):
            ev = w.step(np.full((5, 4), w.hover_rpm))
        s = w.state()
        np.testing.assert_array_equal(s.positions_m[[2, 3]], frozen)
        assert np.all(s.rpm[[2, 3]] == 0) and np.all(s.velocities_mps[[2, 3]] == 0)
        assert ev.collisions.tolist() == [[0, 1]]  # inactive UAVs no longer collide
        obs = w.observe(np.random.default_rng(0))
        assert 2 not in obs.neighbours[4].ids and 3 not in obs.neighbours[4].ids


def test_no_fly_out_of_airspace_completion_and_ground(backend: str) -> None:
    zone = NoFlyZone(center_xy_m=(500.0, 500.0), radius_m=60.0, height_m=300.0)
    origins = [[500, 520, 150], [-0.5, 300, 150], [700, 700, 150], [800, 200, 1.0]]
    targets = [[900, 500, 200], [900, 500, 200], [700, 700, 155], [900, 500, 200]]
    with _placed(backend, origins, targets, no_fly_zones=[zone]) as w:
        rpm = np.full((4, 4), w.hover_rpm)
        rpm[3] = w.drone.rpm_min  # motors idle: it drops 1 m to the ground
        ev = w.step(rpm)
        assert ev.no_fly_entries.tolist() == [0]
        assert ev.out_of_airspace.tolist() == [1]
        assert ev.completed.tolist() == [2]
        assert w.active[0] and not w.active[1] and not w.active[2]
        grounded = []
        for _ in range(40):
            ev = w.step(rpm)
            grounded += ev.ground_contacts.tolist()
        assert grounded == [3]
        assert w.crashed_mask.tolist() == [False, True, False, True]
        assert w.completed_mask.tolist() == [False, False, True, False]
        msg = w.world_state("ep-1")
        assert isinstance(WorldState.model_validate(msg.model_dump()), WorldState)
        assert msg.active == [True, False, False, False] and msg.tick == 41


def test_observations_are_seeded_noisy_and_see_neighbours_in_range(backend: str) -> None:
    origins = [[200, 500, 150], [230, 500, 150], [300, 500, 150]]
    with _placed(backend, origins, perception_radius_m=60.0) as w:
        a = w.observe(np.random.default_rng(7))
        b = w.observe(np.random.default_rng(7))
        np.testing.assert_array_equal(a.position_m, b.position_m)
        assert not np.allclose(a.position_m, w.origins_m)
        assert a.neighbours[0].ids.tolist() == [1]
        assert a.neighbours[1].ids.tolist() == [0]  # 70 m to UAV 2: out of range
        np.testing.assert_allclose(a.neighbours[0].rel_position_m[0], a.position_m[1] - a.position_m[0])
        msg = UavObservation(
            episode_id="ep", tick=0, target_m=(900.0, 500.0, 200.0), serving_node=None, **a.message_fields(0)
        )
        assert msg.neighbours[0].uav_id == 1 and msg.position_m == tuple(a.position_m[0])
        big = [w.observe(np.random.default_rng(k)).position_m - w.origins_m for k in range(200)]
        assert np.std(big) == pytest.approx(w.config.position_noise_std_m, rel=0.1)


def test_transport_terms_shapes(backend: str) -> None:
    with _world(backend, 4) as w:
        dist, rpm, euler = w.transport_terms()
        assert dist.shape == (4,) and rpm.shape == (4, 4) and euler.shape == (4, 3)
        np.testing.assert_allclose(dist, np.linalg.norm(w.origins_m - w.targets_m, axis=1))


def test_pybullet_reports_its_own_ground_contact_and_drops_the_plane_at_altitude() -> None:
    with _placed("pybullet", [[300, 500, 0.5], [500, 500, 150]]) as w:
        backend = w.backend
        rpm = np.full((2, 4), w.drone.rpm_min)
        rpm[1] = w.hover_rpm
        for _ in range(10):  # fall 0.44 m onto the plane, straight through the backend (no world check)
            backend.step(rpm, np.array([True, True]))
        assert backend.ground_contacts().tolist() == [True, False]
        assert backend.plane >= 0  # the plane exists while a drone is low
        assert backend.read_state()[0][0, 2] == pytest.approx(w.drone.body_half_extents_m[2], abs=0.01)
        backend.deactivate(np.array([0]))
        backend.step(rpm, np.array([False, True]))
        assert backend.plane < 0 and not backend.ground_contacts().any()


def test_force_update_rate_must_fit_the_step_sizes() -> None:
    with pytest.raises(ValueError, match="pybullet_force_hz"):
        World(SimConfig(pybullet_force_hz=70), 3, 0)


def test_explicit_missions_from_the_scenario_are_flown() -> None:
    from skylane.schemas.sim_config import Mission

    missions = [
        Mission(origin_m=(100.0, 400.0, 150.0), target_m=(900.0, 400.0, 150.0)),
        Mission(origin_m=(100.0, 600.0, 200.0), target_m=(900.0, 600.0, 250.0)),
    ]
    with World(SimConfig(backend="vectorized", missions=missions), 2, 0) as w:
        np.testing.assert_array_equal(w.origins_m[1], [100.0, 600.0, 200.0])
        np.testing.assert_array_equal(w.targets_m[0], [900.0, 400.0, 150.0])
    with pytest.raises(ValueError, match="one per UAV"):
        World(SimConfig(backend="vectorized", missions=missions), 3, 0)
