"""Prompt v2 (P_stat first and byte-identical for every UAV and tick) and the compact answers on the
intent catalogue, against the Ollama wire-format double."""

from __future__ import annotations

import json

import pytest
from llm_contexts import haps_ctx, uav_ctx
from ollama_double import OllamaDouble

from skylane.cognition.answers import AnswerError, directive_spec, haps_spec, intent_spec
from skylane.cognition.factory import make_haps_policy, make_uav_policy
from skylane.cognition.policy import OutcomeKind
from skylane.cognition.prompting import MEMORY_HEADER, prompt_set
from skylane.schemas import AnswerStyle, LlmConfig
from skylane.schemas.intents import INTENT_NAMES, INTENTS


@pytest.fixture
def server():
    with OllamaDouble() as srv:
        yield srv


def cfg(server: OllamaDouble, **kw) -> LlmConfig:
    base = {"backend": "ollama", "base_url": server.url, "timeout_s": 5.0, "seed": 7, "prompt_version": "v2"}
    return LlmConfig.model_validate({**base, **kw})


@pytest.mark.parametrize("style", list(AnswerStyle))
def test_v2_static_part_is_identical_for_every_uav_and_tick(style):
    ps = prompt_set("v2")
    spec = intent_spec() if style is AnswerStyle.compact else directive_spec()
    stat = ps.uav_static(spec.schema, style)
    ctxs = [uav_ctx(i, x_m=10.0 + 40 * i) for i in range(3)]
    later = uav_ctx(1, x_m=300.0).model_copy(update={"tick": 40})
    prompts = [ps.uav(c, spec.schema, style) for c in [*ctxs, later]]
    for c, p in zip([*ctxs, later], prompts, strict=True):
        assert p.startswith(stat) and c.agent_id not in stat
        dyn = p[len(stat) :]
        # p_dyn names the UAV and the tick, then P_mem, then the closing line
        assert dyn.index(f"You are UAV {c.agent_id}") < dyn.index(f"tick {c.tick}") < dyn.index(MEMORY_HEADER)
    # the shared prefix of two prompts of one tick is exactly P_stat plus the p_dyn lead-in
    a, b = prompts[0], prompts[1]
    common = next(i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y)
    assert common >= len(stat) and len(stat) > 0.5 * len(a.split(MEMORY_HEADER)[0])


def test_v1_prompt_is_unchanged_and_names_the_uav_first():
    ps = prompt_set("v1")
    p = ps.uav(uav_ctx(4), directive_spec().schema)
    assert p.startswith("You are the onboard flight agent of UAV uav-4, one of several UAVs")
    with pytest.raises(ValueError, match="prompt version 'v1' has no 'compact' answer menu"):
        ps.check_style(AnswerStyle.compact)


def test_compact_menu_and_schema_come_from_the_intent_catalogue():
    spec = intent_spec()
    assert spec.schema == {"type": "string", "enum": list(INTENT_NAMES)}
    stat = prompt_set("v2").uav_static(spec.schema, AnswerStyle.compact)
    for name, d in INTENTS.items():
        assert f"- {name}: {d.rationale.removeprefix('intent: ')}" in stat
    assert spec.parse('"climb_10"') == INTENTS["climb_10"] and spec.parse(' "hold"\n') == INTENTS["hold"]
    for bad, why in (
        ('"loop"', "'loop' is not one of"),
        ('{"intent": "hold"}', "is not one of"),
        ("hold", "not JSON"),
    ):
        with pytest.raises(AnswerError, match=why):
            spec.parse(bad)


def test_compact_uav_answer_is_an_intent_from_the_model(server):
    pol = make_uav_policy(cfg(server, answer_style="compact"))
    outs = pol.decide([uav_ctx(i, x_m=10.0 + 40 * i) for i in range(3)])
    assert [o.kind for o in outs] == [OutcomeKind.valid] * 3
    assert [json.loads(o.answer) for o in outs] == [INTENT_NAMES[0]] * 3  # the double picks enum[0]
    assert all(o.value == INTENTS[INTENT_NAMES[0]] for o in outs)
    sent = [b for p, b in server.requests if p == "/api/generate"]
    assert sent[0]["format"]["enum"] == list(INTENT_NAMES)
    # every request starts with the same bytes: the part a prompt-caching server computes once
    stat = prompt_set("v2").uav_static(intent_spec().schema, AnswerStyle.compact)
    assert all(b["prompt"].startswith(stat) for b in sent)


def test_unknown_intent_is_retried_then_falls_back(server):
    server.script = [("ok", '"barrel_roll"'), ("ok", '"dive"')]
    [out] = make_uav_policy(cfg(server, answer_style="compact")).decide([uav_ctx()])
    assert out.kind is OutcomeKind.fallback and "'barrel_roll' is not one of" in out.error


def test_v1_with_compact_answers_is_refused():
    with pytest.raises(ValueError, match="set prompt_version to 'v2'"):
        make_uav_policy(LlmConfig(backend="ollama", prompt_version="v1", answer_style="compact"))


def test_compact_haps_answer_has_no_free_text(server):
    spec = haps_spec(haps_ctx().observation, rationale=False)
    assert all("rationale" not in b["properties"] for b in spec.schema["anyOf"])
    assert all("rationale" in b["properties"] for b in haps_spec(haps_ctx().observation).schema["anyOf"])
    server.pick = 1
    out = make_haps_policy(cfg(server, model="qwen3.5:122b", answer_style="compact")).decide(haps_ctx())
    assert out.kind is OutcomeKind.valid and set(json.loads(out.answer)) == {"action", "uav_ids"}
    # HAPS v2: the static part first, the observation-specific schema in p_dyn
    assert out.prompt.index("meta-controller") < out.prompt.index("Current network state") < out.prompt.index('"anyOf"')
