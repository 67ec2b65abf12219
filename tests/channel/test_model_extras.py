"""What the agents read besides the serving link: the HAPS SNR per UAV and the meta-observation totals."""

from __future__ import annotations

import numpy as np

from skylane.channel.model import ChannelModel
from skylane.schemas import ChannelConfig
from skylane.schemas.nodes import HAPS


def test_haps_sinr_matches_the_serving_link_of_haps_users_and_totals_are_reported() -> None:
    model = ChannelModel(ChannelConfig(), 7, seed=3)
    pos = np.array([[100.0 + 110 * i, 500.0, 150.0] for i in range(7)])
    msg = model.step(pos).to_message("ep", 0)
    on_haps = [i for i, n in enumerate(msg.serving_node) if n == HAPS]
    assert on_haps, "the first tick puts UAVs on the HAPS"
    for i in on_haps:
        assert abs(msg.haps_sinr_db[i] - msg.sinr_db[i]) < 1e-9
    assert len(msg.haps_sinr_db) == 7 and all(np.isfinite(msg.haps_sinr_db))
    meta = model.meta_observation("ep", 0)
    assert meta.sum_weighted_rate_bps == sum(msg.weighted_rate_bps)
    assert meta.handover_count_total == sum(msg.handover_count) == 0
