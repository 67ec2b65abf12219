"""The compiled decoder kernel and the numpy reference produce the same RPMs on a real flight."""

from __future__ import annotations

import numpy as np

from skylane.schemas import Maneuver, NoFlyZone, SemanticDirective, SimConfig
from skylane.sim.world import World
from skylane.uav_agent.decoder import MotionDecoder


def test_numba_and_numpy_decoders_agree_tick_by_tick() -> None:
    zone = NoFlyZone(center_xy_m=(500.0, 500.0), radius_m=60.0, height_m=300.0)
    cfg = SimConfig(backend="vectorized", no_fly_zones=[zone])
    n = 6
    world = World(cfg, n, seed=3)
    origins = np.array([[300.0, 440.0 + 25 * i, 120.0 + 10 * i] for i in range(n)])
    targets = np.array([[750.0, 560.0 - 25 * i, 200.0] for i in range(n)])
    world.reset(3, origins_m=origins, targets_m=targets)
    zones = [(*zone.center_xy_m, zone.radius_m, zone.height_m)]
    fast = MotionDecoder(world.drone, n, cfg.tick_s, cfg.altitude_band_m, no_fly_zones=zones)
    ref = MotionDecoder(world.drone, n, cfg.tick_s, cfg.altitude_band_m, no_fly_zones=zones, implementation="numpy")
    plan = [
        SemanticDirective(maneuver=Maneuver.cruise, speed_mps=14.0),
        SemanticDirective(maneuver=Maneuver.lane_change_left, speed_mps=10.0, lane_offset_m=15.0),
        SemanticDirective(maneuver=Maneuver.climb, speed_mps=6.0, altitude_change_m=20.0),
        SemanticDirective(maneuver=Maneuver.cruise, speed_mps=12.0),
        SemanticDirective(maneuver=Maneuver.hold),
    ]
    rng = np.random.default_rng(0)
    worst = 0.0
    for k in range(600):
        o = world.observe(rng)  # noisy readings: the filters and every branch get exercised
        if k % 20 == 0:
            d = plan[(k // 100) % len(plan)]
            for i in range(n):
                fast.set_directive(i, d, o.position_m[i], targets[i])
                ref.set_directive(i, d, o.position_m[i], targets[i])
        args = (o.position_m, o.velocity_mps, o.euler_rad, o.angular_velocity_radps)
        a, b = fast.act(*args), ref.act(*args)
        worst = max(worst, float(np.max(np.abs(a - b))))
        world.step(a)
    assert worst < 1e-6, f"largest RPM difference {worst}"
    assert fast.via_active.sum() == ref.via_active.sum()
