"""The decoder's geofence: a cruise whose straight track crosses a no-fly cylinder is flown around it."""

from __future__ import annotations

import numpy as np

from skylane.schemas import Maneuver, NoFlyZone, SemanticDirective, SimConfig
from skylane.sim.world import World
from skylane.uav_agent.decoder import MotionDecoder


def fly(origins: list, targets: list, zones: list[NoFlyZone], seconds: float = 90.0):
    cfg = SimConfig(backend="vectorized", no_fly_zones=zones, position_noise_std_m=0.0)
    n = len(origins)
    world = World(cfg, n, seed=1)
    world.reset(1, origins_m=np.array(origins), targets_m=np.array(targets))
    zones_t = [(*z.center_xy_m, z.radius_m, z.height_m) for z in zones]
    dec = MotionDecoder(world.drone, n, cfg.tick_s, cfg.altitude_band_m, no_fly_zones=zones_t)
    cruise = SemanticDirective(maneuver=Maneuver.cruise, speed_mps=14.0)
    min_clearance = np.full(n, np.inf)
    entries = 0
    for k in range(int(seconds / cfg.tick_s)):
        s = world.state()
        if k % 20 == 0:
            for i in range(n):
                dec.set_directive(i, cruise, s.positions_m[i], world.targets_m[i])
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
