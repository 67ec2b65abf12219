"""A whole seeded episode: 30 UAVs cruise to their missions with the decoder, on the vectorized backend."""

from __future__ import annotations

import numpy as np

from skylane.schemas import Maneuver, SemanticDirective, SimConfig
from skylane.sim.world import World
from skylane.uav_agent.decoder import MotionDecoder


def test_every_mission_is_flown_to_its_end_without_leaving_the_airspace() -> None:
    cfg = SimConfig(backend="vectorized")
    with World(cfg, 30, 7) as w:
        dec = MotionDecoder(w.drone, 30, cfg.tick_s, cfg.altitude_band_m)
        for i in range(30):
            dec.set_directive(
                i, SemanticDirective(maneuver=Maneuver.cruise, speed_mps=15), w.origins_m[i], w.targets_m[i]
            )
        rng = np.random.default_rng(0)
        left_airspace = grounded = 0
        for _ in range(2400):  # 120 s
            o = w.observe(rng)
            ev = w.step(dec.act(o.position_m, o.velocity_mps, o.euler_rad, o.angular_velocity_radps))
            left_airspace += ev.out_of_airspace.size
            grounded += ev.ground_contacts.size
            if not w.active.any():
                break
        assert left_airspace == 0 and grounded == 0
        # no collision avoidance in the decoder (that is the agents' job): contacts may happen, rarely
        assert w.completed_mask.sum() + w.crashed_mask.sum() == 30
        assert w.completed_mask.sum() >= 28
        assert w.clip_count == 0
