"""Motion decoder G: acceptance on the real PyBullet physics, saturation handling, directive latching."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from skylane.lab.step_response import MANOEUVRES, acceptance, run
from skylane.schemas import Maneuver, SemanticDirective
from skylane.sim.drone import load_drone_model
from skylane.uav_agent import decoder as decoder_module
from skylane.uav_agent.decoder import MotionDecoder
from skylane.uav_agent.decoder_kernel import mix

DRONE = load_drone_model()


@pytest.fixture(scope="module")
def flights():
    return run("pybullet", duration_s=40.0, seed=0, noisy=True)


@pytest.mark.parametrize("name", MANOEUVRES)
def test_acceptance_bounds_on_pybullet(flights, name: str) -> None:
    a = acceptance(flights[name])
    # the issue: roll and pitch within ±15°, body rates settle near 0, no sustained oscillation
    assert a["max_abs_roll_deg"] < 15.0 and a["max_abs_pitch_deg"] < 15.0, a
    assert a["tail_rms_rate_radps"] < 0.05, a
    assert a["tail_std_tilt_deg"] < 1.0, a
    assert a["max_abs_rate_radps"] < 1.0, a
    assert a["final_error_m"] < 0.5, a
    assert DRONE.rpm_min <= a["min_rpm"] and a["max_rpm"] <= DRONE.rpm_max


def test_manoeuvres_do_what_they_say(flights) -> None:
    hover = acceptance(flights["hover"])
    assert hover["max_deviation_m"] < 0.5
    leg = flights["leg_200m_15mps"]
    assert acceptance(leg)["peak_speed_mps"] > 14.5
    assert leg.pos[-1, 0] - leg.pos[0, 0] == pytest.approx(200.0, abs=0.5)
    climb = flights["climb_50m"]
    assert climb.pos[-1, 2] - climb.pos[0, 2] == pytest.approx(50.0, abs=0.5)
    assert climb.vel[:, 2].max() < 4.5  # 4 m/s climb-rate limit, small overshoot from noise
    lane = flights["lane_change_15m"]
    assert lane.pos[-1, 1] - lane.pos[0, 1] == pytest.approx(15.0, abs=0.5)  # left of +x is +y
    assert acceptance(lane)["final_altitude_error_m"] < 0.5


def test_decoder_does_not_import_sim_code() -> None:
    tree = ast.parse(Path(decoder_module.__file__).read_text())
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert not [n for n in names if n.startswith("skylane.sim") or n.startswith("pybullet")]


def test_hover_rpm_and_hover_output() -> None:
    dec = MotionDecoder(DRONE, 3, 0.05)
    assert dec.hover_rpm == pytest.approx(math.sqrt(1.5 * 9.81 / (4 * DRONE.kf_n_per_rpm2)))
    pos = np.tile([100.0, 200.0, 150.0], (3, 1))
    rpm = dec.act(pos, np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)))
    np.testing.assert_allclose(rpm, dec.hover_rpm, rtol=1e-9)


def test_mixer_saturation_keeps_rpms_in_range_and_roll_pitch_direction() -> None:
    dec = MotionDecoder(DRONE, 4, 0.05)
    torque = np.array([[5.0, 0.0, 0.0], [0.0, -5.0, 0.0], [3.0, 3.0, 2.0], [0.0, 0.0, 5.0]])
    collective = np.array([28.0, 2.0, 14.7, 14.7])
    rpm = mix(collective, torque, dec._params)  # the compiled mixer (decoder_kernel)
    assert np.all(rpm >= DRONE.rpm_min) and np.all(rpm <= DRONE.rpm_max)
    f = DRONE.kf_n_per_rpm2 * rpm**2
    a = DRONE.arm_length_m / math.sqrt(2)
    tau_x = a * (f[:, 0] - f[:, 1] - f[:, 2] + f[:, 3])
    tau_y = a * (f[:, 0] + f[:, 1] - f[:, 2] - f[:, 3])
    assert tau_x[0] > 0 and abs(tau_y[0]) < 1e-9  # saturated but not distorted
    assert tau_y[1] < 0 and abs(tau_x[1]) < 1e-9
    assert tau_x[2] == pytest.approx(tau_y[2], rel=1e-9)  # yaw gave way, roll/pitch ratio kept
    yaw = DRONE.km_nm_per_rpm2 * (rpm[3] ** 2 * np.asarray(DRONE.rotor_spin)).sum()
    assert yaw > 0 and np.sum(f[3]) == pytest.approx(14.7, rel=1e-6)  # yaw within headroom, thrust kept


def test_directive_errors_are_clear() -> None:
    dec = MotionDecoder(DRONE, 2, 0.05)
    p = (100.0, 100.0, 150.0)
    with pytest.raises(ValueError, match="needs waypoint_m"):
        dec.set_directive(0, SemanticDirective(maneuver=Maneuver.waypoint), p, p)
    with pytest.raises(ValueError, match="out of range"):
        dec.set_directive(2, SemanticDirective(maneuver=Maneuver.hold), p, p)
    with pytest.raises(ValueError, match="finite"):
        dec.set_directive(0, SemanticDirective(maneuver=Maneuver.hold), (np.nan, 0, 0), p)
    with pytest.raises(ValueError, match="tick_s"):
        MotionDecoder(DRONE, 2, 0.0)


def test_lane_offsets_accumulate_and_are_bounded_and_altitudes_stay_in_band() -> None:
    dec = MotionDecoder(DRONE, 1, 0.05, altitude_band_m=(100.0, 300.0))
    p, t = (100.0, 500.0, 150.0), (900.0, 500.0, 150.0)
    dec.set_directive(0, SemanticDirective(maneuver=Maneuver.cruise, speed_mps=10), p, t)
    for _ in range(5):
        dec.set_directive(0, SemanticDirective(maneuver=Maneuver.lane_change_right, lane_offset_m=20), p, t)
    assert dec.lane_offset_m[0] == -dec.gains.max_lane_offset_m
    dec.set_directive(0, SemanticDirective(maneuver=Maneuver.climb, altitude_change_m=50), (100, 500, 280), t)
    assert dec.alt_ref_m[0] == 295.0  # band top less the 5 m margin
    dec.set_directive(0, SemanticDirective(maneuver=Maneuver.descend, altitude_change_m=0), p, t)
    assert dec.alt_ref_m[0] == 105.0
    wp = SemanticDirective(maneuver=Maneuver.waypoint, waypoint_m=(500.0, 500.0, 20.0))
    dec.set_directive(0, wp, p, t)
    assert dec.goal_m[0, 2] == 105.0


def test_recovers_from_an_initial_yaw_and_rate_disturbance() -> None:
    from skylane.schemas import SimConfig
    from skylane.sim.world import World

    origin = np.array([[300.0, 500.0, 150.0]])
    with World(SimConfig(backend="vectorized", no_fly_zones=[]), 1, 0) as w:
        w.reset(0, origin, np.array([[900.0, 500.0, 200.0]]))
        w.backend.quat[0] = [0.0, 0.0, math.sin(0.3), math.cos(0.3)]  # yaw 0.6 rad
        w.backend.omega[0] = [0.4, -0.3, 0.2]
        dec = MotionDecoder(w.drone, 1, w.config.tick_s)
        dec.set_directive(0, SemanticDirective(maneuver=Maneuver.hold), origin[0], origin[0])
        tilt = []
        for _ in range(300):
            s = w.state()
            w.step(dec.act(s.positions_m, s.velocities_mps, s.euler_rad, s.angular_velocity_radps))
            tilt.append(np.degrees(np.abs(w.state().euler_rad[0, :2])).max())
        s = w.state()
    assert max(tilt) < 15.0
    assert abs(s.euler_rad[0, 2]) < 0.01 and np.abs(s.angular_velocity_radps).max() < 0.01
    assert np.linalg.norm(s.positions_m[0] - origin[0]) < 0.3
