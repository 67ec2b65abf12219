"""The decoder's geofence: a cruise whose straight track crosses a no-fly cylinder is flown around it; lane
changes and waypoints never carry a UAV into one; the safety net turns a command onto the tangent on the side
the UAV is already passing."""

from __future__ import annotations

import numpy as np
import pytest

from skylane.schemas import Maneuver, NoFlyZone, SemanticDirective, SimConfig
from skylane.sim.drone import load_drone_model
from skylane.sim.world import World
from skylane.uav_agent.decoder import MotionDecoder

DRONE_FOR_UNIT = load_drone_model()
CRUISE = SemanticDirective(maneuver=Maneuver.cruise, speed_mps=14.0)
ZONE = NoFlyZone(center_xy_m=(500.0, 500.0), radius_m=60.0, height_m=300.0)


def fly(origins: list, targets: list, zones: list[NoFlyZone], seconds: float = 90.0, plan=None, dec_out=None):
    """Fly the UAVs with the decoder, a directive every second (``plan(i, position)``, default cruise);
    returns (world, no-fly entries, closest approach to each zone's edge per UAV)."""
    cfg = SimConfig(backend="vectorized", no_fly_zones=zones, position_noise_std_m=0.0)
    n = len(origins)
    world = World(cfg, n, seed=1)
    world.reset(1, origins_m=np.array(origins), targets_m=np.array(targets))
    zones_t = [(*z.center_xy_m, z.radius_m, z.height_m) for z in zones]
    dec = MotionDecoder(world.drone, n, cfg.tick_s, cfg.altitude_band_m, no_fly_zones=zones_t)
    if dec_out is not None:
        dec_out.append(dec)
    min_clearance = np.full(n, np.inf)
    entries = 0
    for k in range(int(seconds / cfg.tick_s)):
        s = world.state()
        if k % 20 == 0:
            for i in range(n):
                d = plan(i, s.positions_m[i]) if plan else CRUISE
                dec.set_directive(i, d, s.positions_m[i], world.targets_m[i])
        ev = world.step(dec.act(s.positions_m, s.velocities_mps, s.euler_rad, s.angular_velocity_radps))
        entries += len(ev.no_fly_entries)
        for z in zones:
            d = np.hypot(*(s.positions_m[:, :2] - np.asarray(z.center_xy_m)).T) - z.radius_m
            min_clearance = np.minimum(min_clearance, np.where(s.active, d, np.inf))
        if not world.active.any():
            break
    return world, entries, min_clearance


def test_tracks_through_the_centre_and_off_centre_both_go_around_and_arrive() -> None:
    zone = NoFlyZone(center_xy_m=(500.0, 500.0), radius_m=60.0, height_m=300.0)
    origins = [(200.0, 500.0, 150.0), (200.0, 530.0, 160.0), (200.0, 470.0, 140.0)]
    targets = [(800.0, 500.0, 150.0), (800.0, 530.0, 160.0), (800.0, 470.0, 140.0)]
    world, entries, clearance = fly(origins, targets, [zone])
    assert entries == 0
    assert world.completed_mask.all(), "every UAV must still reach its target"
    assert (clearance > 5.0).all(), f"closest approach to the zone edge: {clearance}"


def test_a_zone_below_the_flight_level_does_not_deflect() -> None:
    low = NoFlyZone(center_xy_m=(500.0, 500.0), radius_m=60.0, height_m=80.0)
    world, entries, clearance = fly([(200.0, 500.0, 200.0)], [(800.0, 500.0, 200.0)], [low], seconds=70.0)
    assert entries == 0 and world.completed_mask.all()
    assert clearance[0] < 0  # it flew straight over the zone


LEFT = SemanticDirective(maneuver=Maneuver.lane_change_left, speed_mps=6.0, lane_offset_m=10.0)


def test_lane_changes_toward_a_zone_stop_at_its_buffer() -> None:
    # The track passes 85 m from the centre (outside the 80 m buffer: no via point); three lane changes left,
    # toward the zone, 100 m before it. Before the fix the lane moved to 55 m, the safety net turned the UAV
    # the wrong way round and it flew 147 ticks inside the zone and never arrived.
    def plan(i, p):
        return LEFT if 380.0 < p[0] < 430.0 else CRUISE

    decs: list = []
    world, entries, clearance = fly([(200.0, 415.0, 150.0)], [(800.0, 415.0, 150.0)], [ZONE], 70.0, plan, decs)
    assert entries == 0 and world.completed_mask.all()
    assert clearance[0] > 15.0, f"closest approach to the zone edge: {clearance[0]:.1f} m (buffer 20 m)"
    assert 4.0 < decs[0].lane_offset_m[0] < 6.0  # clipped at the buffer's edge: 85 − 80 m


def test_a_lane_offset_taken_far_from_a_zone_is_narrowed_as_the_zone_comes_near() -> None:
    # Two lane changes left at the start, 300 m before the zone (out of its reach then: kept in full, the lane
    # at 65 m from the centre); the guidance narrows the flown offset every tick as the zone comes within reach.
    asked: list = []

    def plan(i, p):
        asked.append(p[0])
        return LEFT if len(asked) <= 2 else CRUISE

    decs: list = []
    world, entries, clearance = fly([(200.0, 415.0, 150.0)], [(800.0, 415.0, 150.0)], [ZONE], 70.0, plan, decs)
    assert asked[1] < 220.0 and decs[0].lane_offset_m[0] == 20.0
    assert entries == 0 and world.completed_mask.all()
    assert clearance[0] > 15.0, f"closest approach to the zone edge: {clearance[0]:.1f} m"


def test_a_waypoint_inside_a_zone_is_moved_out_of_it() -> None:
    dec = MotionDecoder(DRONE_FOR_UNIT, 1, 0.05, no_fly_zones=[(500.0, 500.0, 60.0, 300.0)])
    wp = SemanticDirective(maneuver=Maneuver.waypoint, speed_mps=10.0, waypoint_m=(510.0, 490.0, 150.0))
    dec.set_directive(0, wp, (200.0, 500.0, 150.0), (800.0, 500.0, 150.0))
    goal = dec.target_goal_m[0]
    assert np.hypot(goal[0] - 500.0, goal[1] - 500.0) == pytest.approx(60.0 + 20.0 + 15.0)  # buffer + clearance
    assert goal[0] > 500.0 and goal[1] < 500.0  # pushed out radially, on the waypoint's side


@pytest.mark.parametrize("implementation", ["numpy", "numba"])
def test_the_safety_net_turns_onto_the_tangent_on_the_side_already_taken(implementation: str) -> None:
    from .decoder_reference import NumpyDecoder

    # 160 m north-west of the zone, flying to a waypoint short of it (no via point): the heading (-17°) passes
    # 44 m north-east of the centre, inside the 80 m buffer, so the net bends it onto the tangent on that same
    # side (-3°, a 14° turn left). Before the fix it took the far tangent (-63°), across the zone's face.
    decoder = NumpyDecoder if implementation == "numpy" else MotionDecoder
    dec = decoder(DRONE_FOR_UNIT, 1, 0.05, no_fly_zones=[(500.0, 500.0, 60.0, 300.0)])
    pos = np.array([[365.8, 586.5, 150.0]])
    waypoint = SemanticDirective(maneuver=Maneuver.waypoint, speed_mps=10.0, waypoint_m=(420.0, 570.0, 150.0))
    dec.set_directive(0, waypoint, pos[0], (800.0, 575.0, 150.0))
    assert not dec.via_active[0]
    zero = np.zeros((1, 3))
    dec.act(pos, zero, zero, zero)
    step = dec._v_ref[0, :2]  # at rest: the first slew-limited step points along the command
    heading = np.degrees(np.arctan2(step[1], step[0]))
    tangent = np.degrees(np.arctan2(-86.5, 134.2) + np.arcsin(80.0 / np.hypot(134.2, 86.5)))
    assert heading == pytest.approx(tangent, abs=1.0)
