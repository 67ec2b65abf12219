"""Prompts v3: the compact encoding of p_dyn and P_mem (one line of five groups; memories one line each),
P_stat byte-identical for every UAV and tick and explaining the encoding; the usage ledger the lab's cost
columns read. Against the Ollama wire-format double (the real model: test_llm_llama_server.py)."""

from __future__ import annotations

import json

import pytest
from llm_contexts import haps_ctx, memory_hits, uav_ctx, uav_obs
from ollama_double import OllamaDouble
from uav_builders import nb, obs

from skylane.cognition import usage
from skylane.cognition.answers import directive_spec, intent_spec
from skylane.cognition.discretize import features_text, uav_features
from skylane.cognition.factory import make_haps_policy, make_uav_policy
from skylane.cognition.policy import OutcomeKind, UavContext
from skylane.cognition.prompting import MEMORY_HEADER, prompt_set, situation_of_text, uav_situation
from skylane.schemas import AnswerStyle, LlmConfig, MemoryHit, MemoryRecord
from skylane.schemas.intents import INTENT_NAMES

#: Every value T(o) can give a UAV feature (skylane.cognition.discretize's table).
FEATURE_VALUES = {
    "risk": ("none", "low", "medium", "high", "imminent"),
    "threat": ("ahead", "behind", "left", "right", "above", "below"),
    "progress": ("far", "mid", "near", "arrived"),
    "heading": ("on_track", "off_track", "stationary"),
    "altitude": ("below_band", "low", "mid", "high", "above_band"),
    "signal": ("outage", "weak", "fair", "good", "strong"),
    "haps_directive": ("none", "offload", "recall"),
}


@pytest.fixture
def server():
    with OllamaDouble() as srv:
        yield srv


def v3(server: OllamaDouble, **kw) -> LlmConfig:
    base = {"backend": "ollama", "base_url": server.url, "timeout_s": 5.0, "seed": 7, "prompt_version": "v3"}
    return LlmConfig.model_validate({**base, "answer_style": "compact", **kw})


def test_situation_is_one_line_of_five_groups_with_the_refining_numbers():
    ctx = uav_ctx(3, memories=0)  # neighbour 12 m ahead, target 890 m away, 8 m/s, SINR 3.2 dB on bs2
    assert uav_situation(ctx.features, ctx.observation) == (
        "nb high ahead 12m n1; tgt far 890m on_track 8m/s; alt low; link fair 3dB bs2; haps none"
    )
    alone = uav_ctx(0, memories=0, neighbour_m=None)
    assert uav_situation(alone.features, alone.observation).startswith("nb none; tgt far 890m")
    # outage: no SINR number, no node; two neighbours counted
    o = obs(serving_node=None, sinr_db=None, neighbours=[nb((0, 6, 0)), nb((0, 0, 9), uid=2)])
    s = uav_situation(uav_features(o), o)
    assert s.startswith("nb ") and " 6m n2;" in s and s.endswith("; link outage none; haps none")
    # without an observation (a memory record's T(o) text): the categories only, no numbers
    assert (
        situation_of_text(features_text(ctx.features))
        == "nb high ahead; tgt far on_track; alt low; link fair bs2; haps none"
    )


def test_p_stat_explains_every_value_and_is_identical_for_every_uav_tick_and_memory():
    ps = prompt_set("v3")
    spec = intent_spec()
    stat = ps.uav_static(spec.schema, AnswerStyle.compact)
    for values in FEATURE_VALUES.values():
        for v in values:
            assert v in stat, v
    ctxs = [uav_ctx(i, memories=i % 3, x_m=10.0 + 40 * i) for i in range(4)]
    later = uav_ctx(1, x_m=300.0).model_copy(update={"tick": 400})
    for c in [*ctxs, later]:
        p = ps.uav(c, spec.schema, AnswerStyle.compact)
        assert p.startswith(stat)
        dyn = p[len(stat) :]
        assert c.agent_id not in p and "tick" not in dyn  # neither decides anything: not in the uncached part
        assert dyn.startswith("\nNow: nb ") and dyn.endswith("\nAnswer:\n")
    # the same situation of two UAVs is the same prompt (a response cache answers the second)
    a, b = uav_ctx(1, memories=0), uav_ctx(2, memories=0)
    assert ps.uav(a, spec.schema, AnswerStyle.compact) == ps.uav(b, spec.schema, AnswerStyle.compact)
    # the full menu works with v3 too
    assert "lane_change_left" in ps.uav_static(directive_spec().schema, AnswerStyle.full)


def test_v3_dynamic_part_is_a_fraction_of_v2s():
    spec = intent_spec()
    ctx = uav_ctx(3, memories=2)
    p2, p3 = prompt_set("v2"), prompt_set("v3")
    dyn2 = p2.uav(ctx, spec.schema, AnswerStyle.compact)[len(p2.uav_static(spec.schema, AnswerStyle.compact)) :]
    dyn3 = p3.uav(ctx, spec.schema, AnswerStyle.compact)[len(p3.uav_static(spec.schema, AnswerStyle.compact)) :]
    assert len(dyn3) < 0.45 * len(dyn2), (len(dyn3), len(dyn2))
    no_mem = uav_ctx(3, memories=0)
    d2 = p2.uav(no_mem, spec.schema, AnswerStyle.compact)[len(p2.uav_static(spec.schema, AnswerStyle.compact)) :]
    d3 = p3.uav(no_mem, spec.schema, AnswerStyle.compact)[len(p3.uav_static(spec.schema, AnswerStyle.compact)) :]
    assert len(d3) < 0.3 * len(d2), (len(d3), len(d2))


def test_memories_are_one_line_each_with_what_changed_and_the_correction():
    f = uav_features(uav_obs())
    after = {**f, "risk": "low", "threat": "behind"}
    hits = [
        MemoryHit(
            distance=0.1,
            record=MemoryRecord(
                embedding=[0.0],
                observation=features_text(f),
                action="lane_change_right offset 10 m at 5 m/s; tele stay",
                reward=[0.5, 1.25, -30.0, -0.04],
                next_observation=features_text(after),
                correction="change lane earlier",
            ),
        ),
        *memory_hits(f, 1),
    ]
    ctx = UavContext(agent_id="uav-0", tick=20, observation=uav_obs(), features=f, memories=hits)
    p = prompt_set("v3").uav(ctx, intent_spec().schema, AnswerStyle.compact)
    lines = [x for x in p.splitlines() if x.startswith("ex: ")]
    assert lines == [
        "ex: nb high ahead; tgt far on_track; alt low; link fair bs2; haps none -> lane_change_right offset 10 m "
        "at 5 m/s; tele stay, r [0.5, 1.2, -30, 0], next risk low, threat behind, fix change lane earlier",
        "ex: nb high ahead; tgt far on_track; alt low; link fair bs2; haps none -> cruise at 10 m/s, r [1, 2, -3, 0]",
    ]
    ps = prompt_set("v3")
    stat = ps.uav_static(intent_spec().schema, AnswerStyle.compact)
    assert MEMORY_HEADER not in p[len(stat) :] and ps.memory_marker in p[len(stat) :]  # no header per prompt
    # no memories: no ex: line, nothing else either (the ablation and an empty pool look the same)
    bare = ps.uav(ctx.model_copy(update={"memories": []}), intent_spec().schema, AnswerStyle.compact)
    assert ps.memory_marker not in bare[len(stat) :] and bare.endswith("bs2; haps none\n\nAnswer:\n")


def test_v3_policies_against_the_double_and_the_usage_ledger(server):
    before = usage.snapshot()
    pol = make_uav_policy(v3(server))
    outs = pol.decide([uav_ctx(i, x_m=10.0 + 40 * i) for i in range(3)])
    assert [o.kind for o in outs] == [OutcomeKind.valid] * 3 and json.loads(outs[0].answer) in INTENT_NAMES
    sent = [b["prompt"] for p, b in server.requests if p == "/api/generate"]
    assert all("\nNow: nb " in s for s in sent)
    hp = make_haps_policy(v3(server, model="qwen3.5:122b"))
    out = hp.decide(haps_ctx())
    assert out.kind is OutcomeKind.valid
    # the HAPS memory line: its features as 'name value' pairs
    assert "ex: load violated; headroom_mbps -20; haps_users 2" in out.prompt
    server.script = [("ok", "not json"), ("ok", "still not json")]
    [fb] = pol.decide([uav_ctx(9, x_m=777.0)])
    assert fb.kind is OutcomeKind.fallback
    used = usage.since(before)
    assert used["uav"]["outcomes"] == 4 and used["uav"]["model_calls"] == 5 and used["uav"]["fallbacks"] == 1
    assert used["haps"]["outcomes"] == 1 and used["haps"]["model_calls"] == 1 and used["haps"]["fallbacks"] == 0
    assert used["uav"]["latency_s"] > 0
    # a cached answer is an outcome without a model call
    again = pol.decide([uav_ctx(0, x_m=10.0)])[0]
    assert again.kind is OutcomeKind.cached
    assert usage.since(before)["uav"]["model_calls"] == 5


def test_the_ledger_refuses_unknown_counters():
    with pytest.raises(ValueError, match="unknown usage counters"):
        usage.LEDGER.add("uav", tokens=3)


def test_shipped_defaults_are_v3_with_compact_answers_and_v1_keeps_its_full_menu():
    assert (LlmConfig().prompt_version, LlmConfig().answer_style) == ("v3", AnswerStyle.compact)
    v1 = LlmConfig(backend="ollama", prompt_version="v1")
    assert v1.answer_style is AnswerStyle.full and LlmConfig.model_validate(v1.model_dump()) == v1
    with pytest.raises(ValueError, match="prompt version 'v1' has no 'compact' answer menu"):
        make_uav_policy(LlmConfig(backend="ollama", prompt_version="v1", answer_style="compact"))
