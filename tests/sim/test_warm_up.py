"""The sim's kernels are loaded before an episode's first tick, with the types the tick loop calls them with."""

from __future__ import annotations

import numpy as np
import pytest
from numba.core.registry import CPUDispatcher

from skylane.schemas import PhysicsBackend, RewardConfig, SimConfig
from skylane.sim.kernels import metrics, observation, pairs, physics, rewards, safety
from skylane.sim.metrics import EpisodeMetrics
from skylane.sim.rewards import mission_lengths, uav_rewards
from skylane.sim.world import World, warm_up


def _signatures() -> dict[str, int]:
    modules = (metrics, observation, pairs, physics, rewards, safety)
    return {
        f"{m.__name__}.{n}": len(f.signatures)
        for m in modules
        for n, f in vars(m).items()
        if isinstance(f, CPUDispatcher)
    }


@pytest.mark.parametrize("backend", [PhysicsBackend.pybullet, PhysicsBackend.vectorized])
def test_no_kernel_loads_in_the_tick_loop_after_warm_up(backend: PhysicsBackend) -> None:
    warm_up(backend, "default")
    before = _signatures()
    assert sum(before.values()) >= 5  # the warm-up did load them
    rng = np.random.default_rng(3)
    with World(SimConfig(backend=backend), 6, seed=4) as w:
        length = mission_lengths(w.origins_m, w.targets_m, w.config.target_radius_m)
        metrics = EpisodeMetrics(6, w.config.tick_s, 1e8, close_distance_m=2 * w.config.d_safe_m)
        none = np.zeros(0, dtype=np.int64)
        for k in range(4):
            w.observe(rng)
            active = w.state().active
            ev = w.step(np.full((6, 4), w.hover_rpm) + rng.normal(0, 50, (6, 4)))
            dist, rpm, euler = w.transport_terms()
            net_rates, net_handover = [1e6] * 6, [k % 2 == 0] * 6  # as NetworkState lists arrive
            collided = np.zeros(6, dtype=bool)
            r = uav_rewards(
                dist, rpm, euler, np.asarray(net_rates), collided, np.asarray(net_handover), RewardConfig(), length
            )
            metrics.record_tick(
                tick=k, rewards=r, active=active, rate_bps=np.asarray(net_rates), wr_bps=np.asarray(net_rates),
                handover=np.asarray(net_handover), pairs=ev.collisions, haps_users=0, haps_load_bps=0.0, outage=0,
                denials=[], no_fly=none, out_of_airspace=none, ground=none, completed=none, fallback_actions=0,
                deadline_misses=0, serving=[0] * 6, positions_m=w.state().positions_m,
            )  # fmt: skip
    assert _signatures() == before
