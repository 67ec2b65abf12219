"""EpisodeMetrics.record_tick: sums over the UAVs that flew, whether every UAV flew or only some."""

from __future__ import annotations

import numpy as np

from skylane.sim.metrics import EpisodeMetrics


def _tick(m: EpisodeMetrics, k: int, rewards, active, rate, completed=()) -> None:
    none = np.zeros(0, dtype=np.int64)
    m.record_tick(
        tick=k,
        rewards=rewards,
        active=active,
        rate_bps=rate,
        wr_bps=rate * 0.5,
        handover=np.arange(rewards.shape[0]) % 3 == 0,
        pairs=np.zeros((0, 2), dtype=np.int64),
        haps_users=0,
        haps_load_bps=0.0,
        outage=0,
        denials=[],
        no_fly=none,
        out_of_airspace=none,
        ground=none,
        completed=np.asarray(completed, dtype=np.int64),
        fallback_actions=0,
        deadline_misses=0,
    )


def test_sums_equal_the_masked_sums_bit_for_bit() -> None:
    rng = np.random.default_rng(4)
    for n in (1, 7, 30, 129):
        m = EpisodeMetrics(n, 0.05, 1e9)
        r_tran = rate = 0.0
        ret = np.zeros((n, 4))
        done = np.zeros(n, dtype=bool)
        for k in range(6):
            rewards = rng.standard_normal((n, 4)) * 10.0 ** rng.uniform(-3, 6, (n, 4))
            rates = rng.random(n) * 1e7
            active = np.ones(n, dtype=bool) if k % 2 == 0 else rng.random(n) < 0.6
            fin = [k % n] if k in (1, 4) else []
            _tick(m, k, rewards, active, rates, fin)
            r_tran += float(rewards[active, 0].sum())
            rate += float(rates[active].sum())
            ret += np.where(active[:, None], rewards, 0.0)
            done[fin] = True
            assert m.rows[-1]["completed_total"] == int(done.sum())
            assert m.rows[-1]["handovers"] == int(np.count_nonzero((np.arange(n) % 3 == 0)[active]))
        assert m.r_tran_sum == r_tran and m.rate_sum_bps == rate
        assert np.array_equal(m.return_per_uav, ret)
