"""The two backends fly the same: one RPM sequence, replayed open-loop, gives matching trajectories.

The sequence is what the decoder commanded in a closed-loop flight on the vectorized backend over
10 s: 2 s hover, a 10 m climb, then a 20 m lateral, 10 m vertical waypoint manoeuvre. Tolerance:
position within 0.1 m and Euler angles within 0.01° at every tick (measured: 1.9 cm, 1e-7°; the
position gap comes from the PyBullet backend holding drag over each 50 ms tick).
"""

from __future__ import annotations

import numpy as np
import pytest

from skylane.schemas import Maneuver, SemanticDirective, SimConfig
from skylane.sim.world import World
from skylane.uav_agent.decoder import MotionDecoder

ORIGIN = np.array([[200.0, 500.0, 150.0]])
TARGET = np.array([[900.0, 500.0, 150.0]])


def _closed_loop_rpms() -> np.ndarray:
    cfg = SimConfig(backend="vectorized", no_fly_zones=[])
    with World(cfg, 1, 0) as w:
        w.reset(0, ORIGIN, TARGET)
        dec = MotionDecoder(w.drone, 1, cfg.tick_s)
        dec.set_directive(0, SemanticDirective(maneuver=Maneuver.hold), ORIGIN[0], ORIGIN[0])
        rpms = []
        for k in range(200):
            pos = w.state().positions_m[0]
            if k == 40:
                dec.set_directive(
                    0, SemanticDirective(maneuver=Maneuver.climb, altitude_change_m=10, speed_mps=0), pos, ORIGIN[0]
                )
            if k == 100:
                wp = SemanticDirective(maneuver=Maneuver.waypoint, waypoint_m=(200, 520, 160), speed_mps=8)
                dec.set_directive(0, wp, pos, ORIGIN[0])
            s = w.state()
            rpm = dec.act(s.positions_m, s.velocities_mps, s.euler_rad, s.angular_velocity_radps)
            rpms.append(rpm)
            w.step(rpm)
    return np.array(rpms)


def _replay(backend: str, rpms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    with World(SimConfig(backend=backend, no_fly_zones=[]), 1, 0) as w:
        w.reset(0, ORIGIN, TARGET)
        pos, euler = [], []
        for rpm in rpms:
            w.step(rpm)
            s = w.state()
            pos.append(s.positions_m[0])
            euler.append(s.euler_rad[0])
    return np.array(pos), np.array(euler)


@pytest.fixture(scope="module")
def trajectories() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    rpms = _closed_loop_rpms()
    return {b: _replay(b, rpms) for b in ("pybullet", "vectorized")}


def test_the_replayed_flight_is_a_real_manoeuvre(trajectories) -> None:
    pos, _ = trajectories["vectorized"]
    assert pos[:, 2].max() - ORIGIN[0, 2] > 9.5  # climbed
    assert pos[-1, 1] - ORIGIN[0, 1] > 10.0  # moved sideways


def test_backends_agree_within_tolerance(trajectories) -> None:
    pb, vec = trajectories["pybullet"], trajectories["vectorized"]
    assert np.linalg.norm(pb[0] - vec[0], axis=1).max() < 0.1
    assert np.degrees(np.abs(pb[1] - vec[1])).max() < 0.01
