"""The haps-meta service as a real process over real Zenoh: reset / decide / end, reflections, bad input."""

from __future__ import annotations

import sys

import pytest

from skylane.bus import Bus, RemoteError
from skylane.schemas import (
    EpisodeAck,
    EpisodeStart,
    EpisodeStop,
    HapsActionKind,
    HapsDirective,
    HapsMetaObservation,
    HapsUserState,
    HealthQuery,
    HealthReport,
    ScenarioConfig,
    keys,
)

INST = "meta-a"


@pytest.fixture
def meta_proc(spawn_service):
    # this test runs no memory-store
    return spawn_service(
        [sys.executable, "-m", "skylane.haps_meta"], "haps-meta", INST, env={"SKYLANE_HAPS_META_MEMORY": "inprocess"}
    )


def meta(tick: int, load: float, users, sum_wr: float, ho: int) -> HapsMetaObservation:
    return HapsMetaObservation(
        episode_id="ep-h",
        tick=tick,
        load_bps=load,
        capacity_bps=100e6,
        capacity_remaining_bps=100e6 - load,
        haps_users=[HapsUserState(uav_id=i, distance_m=2e4, weighted_rate_bps=r, rate_bps=r) for i, r in users],
        distances_m=[2e4] * 4,
        n_uavs=4,
        bs_loads=[1, 1, 0, 0],
        sum_weighted_rate_bps=sum_wr,
        handover_count_total=ho,
    )


def test_reset_decide_reflect_end_over_the_bus(peer: Bus, meta_proc) -> None:
    start = EpisodeStart(episode_id="ep-h", scenario=ScenarioConfig(n_uavs=4))
    assert peer.request(keys.haps("ep-h", "reset"), start, EpisodeAck, 10.0).accepted
    d = peer.request(keys.haps("ep-h", "decide"), meta(0, 130e6, [(0, 70e6), (1, 60e6)], 10e6, 0), HapsDirective, 5.0)
    assert d.action is HapsActionKind.offload and d.uav_ids == [1] and d.source == "rule" and d.reflections == []
    # still violated, 3 handovers: R = 5 − 50 − 15 < −10 → a reflection, in the directive (the sim publishes it)
    d = peer.request(keys.haps("ep-h", "decide"), meta(100, 120e6, [(0, 120e6)], 5e6, 3), HapsDirective, 5.0)
    (r,) = d.reflections
    assert (r.tier, r.tick, r.scalar_reward) == ("haps", 0, -60.0) and d.exchanges == []  # rule: no prompt
    with pytest.raises(RemoteError) as e:
        peer.request(
            keys.haps("nope", "decide"),
            meta(200, 1e6, [], 0, 3).model_copy(update={"episode_id": "nope"}),
            HapsDirective,
            5.0,
        )
    assert e.value.code == "bad_request" and "not reset" in e.value.detail
    bad = HapsMetaObservation.model_construct(**{**meta(0, 1e6, [], 0, 0).model_dump(), "capacity_bps": -1.0})
    with pytest.raises(RemoteError) as e:
        peer.request(keys.haps("ep-h", "decide"), bad, HapsDirective, 5.0)
    assert e.value.code == "invalid_request" and "capacity_bps" in e.value.detail
    h = peer.request(keys.health("haps-meta", INST), HealthQuery(), HealthReport, 5.0)
    assert h.rejected == 1 and h.detail["reflections"] == 1 and h.detail["memory_inserts"] == 1
    assert peer.request(keys.haps("ep-h", "end"), EpisodeStop(episode_id="ep-h"), EpisodeAck, 5.0).accepted
