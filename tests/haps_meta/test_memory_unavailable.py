"""haps-meta decides without memories when its memory does not answer, and marks the directive (the sim
counts it in metrics.json memory_unavailable). Real bus, real BusMemory with no memory-store alive."""

from __future__ import annotations

from skylane.bus import Bus
from skylane.cognition.memory_client import DECISION_MEMORY_TIMEOUT_S, BusMemory
from skylane.haps_meta.controller import MetaController
from skylane.haps_meta.service import HapsMetaSettings
from skylane.schemas import EpisodeStart, HapsActionKind, HapsMetaObservation, HapsUserState, ScenarioConfig


def test_a_decision_without_memories_is_marked(peer: Bus):
    assert HapsMetaSettings().memory_timeout_s == DECISION_MEMORY_TIMEOUT_S
    c = MetaController(BusMemory(peer, timeout_s=DECISION_MEMORY_TIMEOUT_S))
    assert c.reset(EpisodeStart(episode_id="e1", scenario=ScenarioConfig())).accepted
    m = HapsMetaObservation(
        episode_id="e1",
        tick=0,
        load_bps=120e6,
        capacity_bps=100e6,
        capacity_remaining_bps=-20e6,
        haps_users=[HapsUserState(uav_id=0, distance_m=2e4, weighted_rate_bps=1e7, rate_bps=3e7)],
        distances_m=[2e4],
        offloaded=[],
        candidate_rates_bps=[2e7],
        bs_loads=[1],
        n_uavs=1,
    )
    d = c.decide(m)
    assert d.action is HapsActionKind.offload and d.source == "rule" and d.memory_unavailable
    assert c.totals["memory_unavailable"] == 1
    no_mem = ScenarioConfig.model_validate({"haps": {"memory": False}})
    assert c.reset(EpisodeStart(episode_id="e2", scenario=no_mem)).accepted
    assert not c.decide(m.model_copy(update={"episode_id": "e2"})).memory_unavailable
