"""The HAPS meta-controller: Algorithm 1 through the controller, R_HAPS by hand, reflection, memory, id checks."""

from __future__ import annotations

import pytest

from skylane.cognition.memory import InProcessMemory
from skylane.cognition.policy import Outcome, OutcomeKind
from skylane.cognition.rule import RuleHapsPolicy
from skylane.haps_meta.controller import MetaController, haps_reward
from skylane.schemas import (
    EpisodeStart,
    EpisodeStop,
    HapsActionKind,
    HapsDecision,
    HapsMetaObservation,
    HapsUserState,
    ScenarioConfig,
)


def meta(tick, load, users, offloaded=(), sum_wr=None, ho_total=None, ep="e1") -> HapsMetaObservation:
    return HapsMetaObservation(
        episode_id=ep,
        tick=tick,
        load_bps=load,
        capacity_bps=100e6,
        capacity_remaining_bps=100e6 - load,
        haps_users=[HapsUserState(uav_id=i, distance_m=2e4, weighted_rate_bps=r / 2, rate_bps=r) for i, r in users],
        distances_m=[2e4] * 6,
        offloaded=list(offloaded),
        candidate_rates_bps=[20e6] * 6,
        bs_loads=[1, 1, 1, 1],
        n_uavs=6,
        sum_weighted_rate_bps=sum_wr,
        handover_count_total=ho_total,
    )


def controller(**kw) -> tuple[MetaController, list]:
    refl: list = []
    c = MetaController(InProcessMemory(), policy_factory=kw.pop("policy_factory", lambda sc: RuleHapsPolicy()))
    decide = c.decide

    def decide_and_keep_reflections(m: HapsMetaObservation):  # a decision's reflections travel in its directive
        d = decide(m)
        refl.extend(d.reflections)
        return d

    c.decide = decide_and_keep_reflections
    assert c.reset(EpisodeStart(episode_id="e1", scenario=ScenarioConfig(**kw))).accepted
    return c, refl


def test_decide_before_reset_is_refused():
    with pytest.raises(ValueError, match="not reset"):
        MetaController().decide(meta(0, 10e6, []))


def test_offload_then_reward_of_that_decision_from_the_next_observation():
    c, refl = controller()
    d = c.decide(meta(0, 120e6, [(0, 30e6), (1, 10e6), (2, 80e6)], sum_wr=60e6, ho_total=3))
    assert d.action is HapsActionKind.offload and d.uav_ids == [1, 0] and d.source == "rule"
    assert c.memory.count("haps") == 0  # nothing to score yet
    # next HAPS tick: load 80 Mb/s ≤ C_max, ΣWR 70 Mb/s, 2 more handovers → R = 70 − 0 − 5·2 = 60
    d2 = c.decide(meta(100, 80e6, [(2, 80e6)], offloaded=(0, 1), sum_wr=70e6, ho_total=5))
    assert d2.action is HapsActionKind.idle or d2.action is HapsActionKind.recall
    rec = c.memory.query("haps", [0.0] * 10, 1)[0].record
    assert rec.reward == [pytest.approx(60.0)] and rec.action == "offload [0, 1]" and rec.correction == ""
    assert rec.tick == 0 and "load=violated" in rec.observation and "load=high" in rec.next_observation
    assert refl == []


def test_violation_and_handovers_trigger_a_reflection_with_a_note_in_memory():
    c, refl = controller()
    c.decide(meta(0, 50e6, [(0, 25e6), (1, 25e6)], sum_wr=5e6, ho_total=0))
    # ℓ > C_max now and 4 handovers: R = 4 − 50 − 20 = −66 < −10
    c.decide(meta(100, 130e6, [(0, 65e6), (1, 65e6)], sum_wr=4e6, ho_total=4))
    assert len(refl) == 1 and refl[0].tier == "haps" and refl[0].scalar_reward == pytest.approx(-66.0)
    assert "capacity violated" in refl[0].note
    rec = c.memory.query("haps", [0.0] * 10, 1)[0].record
    assert rec.correction == refl[0].note


def test_reward_fallbacks_without_totals():
    sc = ScenarioConfig()
    m = meta(0, 120e6, [(0, 30e6), (1, 10e6)])  # WR = rate/2 → 20 Mb/s from the HAPS users only
    r, terms = haps_reward(m, None, moved_last=2, sc=sc)
    assert terms == [pytest.approx(20.0), -50.0, -10.0] and r == pytest.approx(-40.0)


def test_model_naming_ineligible_uavs_is_cut_down_or_idled():
    class Wild(RuleHapsPolicy):
        label = "openai"

        def decide(self, context):
            return Outcome(
                value=HapsDecision(action=HapsActionKind.offload, uav_ids=[9, 1, 1]),
                kind=OutcomeKind.valid,
                backend="openai",
            )

    c, _ = controller(policy_factory=lambda sc: Wild())
    d = c.decide(meta(0, 120e6, [(0, 30e6), (1, 10e6)]))
    assert d.action is HapsActionKind.offload and d.uav_ids == [1] and d.source == "openai"
    d = c.decide(meta(100, 120e6, [(0, 30e6)]))
    assert d.action is HapsActionKind.idle
    assert c.totals["dropped_ids"] == 5  # 9 and the duplicate, then all three
    assert c.end(EpisodeStop(episode_id="e1")).accepted and not c.end(EpisodeStop(episode_id="e1")).accepted


def test_memory_ablation_skips_retrieval():
    seen = []

    class Spy(RuleHapsPolicy):
        def decide(self, context):
            seen.append(len(context.memories))
            return super().decide(context)

    for on in (True, False):
        seen.clear()
        c, _ = controller(policy_factory=lambda sc: Spy(), haps={"memory": on})
        for k in range(3):
            c.decide(meta(100 * k, 50e6, [(0, 25e6)], sum_wr=30e6, ho_total=0))
        assert seen == ([0, 1, 2] if on else [0, 0, 0])
