"""The sim's hold-position fallback (skylane.sim.hold): a UAV without a controller stops and stays put,
outside no-fly zones and inside the airspace, on both physics backends."""

from __future__ import annotations

import numpy as np
import pytest

from skylane.schemas import PhysicsBackend, SimConfig
from skylane.sim.hold import ZONE_MARGIN_M, HoldLaw
from skylane.sim.world import World

ORIGINS = np.array([[412.0, 500.0, 60.0], [100.0, 40.0, 30.0], [900.0, 900.0, 100.0], [300.0, 300.0, 80.0]])


def _set_motion(world: World, vel: np.ndarray, omega: np.ndarray, quat: np.ndarray) -> None:
    b = world.backend
    if world.config.backend is PhysicsBackend.pybullet:
        import pybullet as p

        for i in range(len(vel)):
            w_world = _body_to_world(quat[i], omega[i])
            p.resetBasePositionAndOrientation(b.uids[i], ORIGINS[i].tolist(), quat[i].tolist(), physicsClientId=b.cid)
            p.resetBaseVelocity(b.uids[i], vel[i].tolist(), w_world.tolist(), physicsClientId=b.cid)
    b.vel[:], b.omega[:], b.quat[:] = vel, omega, quat
    world._state = None


def _body_to_world(q: np.ndarray, w: np.ndarray) -> np.ndarray:
    from skylane.sim.dynamics import quat_to_rot

    return quat_to_rot(q[None, :])[0] @ w


@pytest.mark.parametrize("backend", [PhysicsBackend.vectorized, PhysicsBackend.pybullet])
def test_uavs_captured_at_speed_stop_out_of_the_zone_and_hold(backend: PhysicsBackend) -> None:
    cfg = SimConfig(backend=backend)  # the default no-fly zone: centre (500, 500), radius 60 m
    targets = ORIGINS + np.array([200.0, 200.0, 0.0])
    with World(cfg, 4, seed=0) as world:
        world.reset(0, origins_m=ORIGINS, targets_m=np.clip(targets, 0, 990))
        # 0: 12 m/s straight at the zone, 28 m from its wall; 1: 10 m/s at the south wall and sinking;
        # 2: 11 m/s diagonally to the north-east corner; 3: tilted 20° and rolling at 1 rad/s
        vel = np.array([[12.0, 0, 0], [0, -10.0, -3.0], [8.0, 8.0, 0], [3.0, 0, 0]])
        omega = np.array([[0, 0, 0], [0, 0, 0], [0, 0, 0], [1.0, 0.5, 0.2]])
        s = np.sin(np.radians(10.0))
        quat = np.array([[0, 0, 0, 1.0], [0, 0, 0, 1.0], [0, 0, 0, 1.0], [s, 0, 0, np.cos(np.radians(10.0))]])
        _set_motion(world, vel, omega, quat)
        law = HoldLaw(world.drone, cfg, 4)
        entries = out = 0
        worst_tilt = 0.0
        for _ in range(400):  # 20 s
            st = world.state()
            ev = world.step(law.rpm(np.arange(4), st))
            entries += len(ev.no_fly_entries)
            out += len(ev.out_of_airspace) + len(ev.ground_contacts)
            worst_tilt = max(worst_tilt, float(np.abs(st.euler_rad[:, :2]).max()))
        st = world.state()
        assert entries == 0 and out == 0 and world.active.all()
        assert np.linalg.norm(st.positions_m - law.points, axis=1).max() < 0.5  # settled on the hold points
        assert np.linalg.norm(st.velocities_mps, axis=1).max() < 0.05
        assert worst_tilt < np.radians(35.0)
        # the hold point of the UAV that headed for the zone lies outside it with the margin
        assert np.hypot(*(law.points[0, :2] - (500.0, 500.0))) >= 60.0 + ZONE_MARGIN_M - 1e-6
        lo, hi = law.points.min(axis=0), law.points.max(axis=0)
        assert (lo >= [10.0, 10.0, 10.0]).all() and (hi <= np.asarray(cfg.airspace_m) - 10.0).all()


def test_release_drops_the_hold_point_and_a_new_capture_takes_the_new_state() -> None:
    cfg = SimConfig(backend=PhysicsBackend.vectorized)
    with World(cfg, 4, seed=0) as world:
        world.reset(0, origins_m=ORIGINS, targets_m=np.clip(ORIGINS + 100.0, 0, 990))
        law = HoldLaw(world.drone, cfg, 4)
        law.rpm([1, 2], world.state())
        assert law.holding().tolist() == [1, 2]
        first = law.points[1].copy()
        law.release([1])
        assert law.holding().tolist() == [2]
        world.backend.pos[1] += [0.0, 50.0, 0.0]
        world._state = None
        law.capture([1, 2], world.state())
        assert np.allclose(law.points[1], first + np.array([0.0, 50.0, 0.0]))
