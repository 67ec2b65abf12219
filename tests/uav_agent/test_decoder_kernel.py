"""The compiled decoder kernel and the numpy reference (decoder_reference.py) produce the same RPMs on a real flight."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from skylane.schemas import Maneuver, NoFlyZone, SemanticDirective, SimConfig
from skylane.sim.world import World
from skylane.uav_agent.decoder import MotionDecoder

from .decoder_reference import NumpyDecoder

ZONE = NoFlyZone(center_xy_m=(500.0, 500.0), radius_m=60.0, height_m=300.0)
Plan = Callable[[int, int], SemanticDirective]  # (second, UAV) → directive


def agree(origins: np.ndarray, targets: np.ndarray, plan: Plan, seed: int, ticks: int = 600) -> MotionDecoder:
    """Fly both implementations side by side on noisy readings, a directive every second; assert the RPMs
    agree every tick. Returns the numpy decoder."""
    cfg = SimConfig(backend="vectorized", no_fly_zones=[ZONE])
    n = len(origins)
    world = World(cfg, n, seed=seed)
    world.reset(seed, origins_m=origins, targets_m=targets)
    zones = [(*ZONE.center_xy_m, ZONE.radius_m, ZONE.height_m)]
    fast = MotionDecoder(world.drone, n, cfg.tick_s, cfg.altitude_band_m, no_fly_zones=zones)
    ref = NumpyDecoder(world.drone, n, cfg.tick_s, cfg.altitude_band_m, no_fly_zones=zones)
    rng = np.random.default_rng(0)
    worst = 0.0
    for k in range(ticks):
        o = world.observe(rng)  # noisy readings: the filters and every branch get exercised
        if k % 20 == 0:
            for i in range(n):
                d = plan(k // 20, i)
                fast.set_directive(i, d, o.position_m[i], targets[i])
                ref.set_directive(i, d, o.position_m[i], targets[i])
        args = (o.position_m, o.velocity_mps, o.euler_rad, o.angular_velocity_radps)
        a, b = fast.act(*args), ref.act(*args)
        worst = max(worst, float(np.max(np.abs(a - b))))
        world.step(a)
    assert worst < 1e-6, f"largest RPM difference {worst}"
    assert fast.via_active.sum() == ref.via_active.sum()
    np.testing.assert_array_equal(fast.lane_offset_m, ref.lane_offset_m)
    return ref


def test_numba_and_numpy_decoders_agree_tick_by_tick() -> None:
    n = 6
    origins = np.array([[300.0, 440.0 + 25 * i, 120.0 + 10 * i] for i in range(n)])
    targets = np.array([[750.0, 560.0 - 25 * i, 200.0] for i in range(n)])
    plan = [
        SemanticDirective(maneuver=Maneuver.cruise, speed_mps=14.0),
        SemanticDirective(maneuver=Maneuver.lane_change_left, speed_mps=10.0, lane_offset_m=15.0),
        SemanticDirective(maneuver=Maneuver.climb, speed_mps=6.0, altitude_change_m=20.0),
        SemanticDirective(maneuver=Maneuver.cruise, speed_mps=12.0),
        SemanticDirective(maneuver=Maneuver.hold),
    ]
    agree(origins, targets, lambda s, i: plan[(s // 5) % len(plan)], seed=3)


def test_they_agree_where_lane_offsets_are_narrowed_near_a_zone() -> None:
    # Four tracks 85 m from the centre, one per side, each asking two lane changes toward the zone at the
    # start (out of its reach: kept in full) and two more beside it (clipped when asked); in between the
    # guidance narrows the flown offset tick by tick as the zone comes within reach.
    origins = np.array([[250.0, 415.0, 150.0], [750.0, 585.0, 170.0], [585.0, 250.0, 190.0], [415.0, 750.0, 210.0]])
    targets = np.array([[800.0, 415.0, 150.0], [200.0, 585.0, 170.0], [585.0, 800.0, 190.0], [415.0, 200.0, 210.0]])
    cruise = SemanticDirective(maneuver=Maneuver.cruise, speed_mps=14.0)
    left = SemanticDirective(maneuver=Maneuver.lane_change_left, speed_mps=10.0, lane_offset_m=10.0)
    ref = agree(origins, targets, lambda s, i: left if s in (0, 1, 20, 21) else cruise, seed=4, ticks=800)
    # the zone lies left of every track: the offsets asked beside it were clipped to the buffer's edge
    assert (ref.lane_offset_m < 10.0).all(), ref.lane_offset_m
