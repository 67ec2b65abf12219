"""Both tiers against the real llama.cpp server (``llama-server``, built by scripts/llama-server.sh)
loading Gemma 3 270M: concurrent schema-constrained requests on two slots, prefix reuse across two UAV
prompts of one tick, today's full answers, HAPS and reflection, preflight.

Marked ``llm``: needs ``make install-llm`` (skipped with the reason when missing; an error under
``make test``). One server for the module, a few requests (~1 s per compact answer on 2 idle cores).
"""

from __future__ import annotations

import json

import httpx
import pytest
from llm_contexts import haps_ctx, reflection_ctx, uav_ctx

from skylane.cognition import llama_server
from skylane.cognition.answers import intent_spec
from skylane.cognition.factory import make_haps_policy, make_uav_policy
from skylane.cognition.policy import OutcomeKind
from skylane.cognition.prompting import MEMORY_HEADER, prompt_set
from skylane.cognition.transport import PreflightError
from skylane.schemas import AnswerStyle, HapsDecision, SemanticDirective
from skylane.schemas.intents import INTENT_NAMES

pytestmark = [pytest.mark.llm, pytest.mark.timeout(1200)]

COMPACT = {"prompt_version": "v2", "answer_style": "compact"}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    missing = llama_server.available()
    if missing:
        pytest.skip(missing)
    log = tmp_path_factory.mktemp("llama") / "server.log"
    with llama_server.LlamaServer(slots=2, log_path=log) as srv:
        yield srv


def test_concurrent_compact_answers_on_two_slots(server):
    pol = make_uav_policy(server.config(cache=False, **COMPACT), preflight=True)
    assert pol.cfg.max_concurrency == 2
    outs = pol.decide([uav_ctx(i, x_m=10.0 + 50 * i) for i in range(4)])
    assert [o.kind for o in outs] == [OutcomeKind.valid] * 4, [o.error for o in outs]
    for o in outs:
        assert json.loads(o.answer) in INTENT_NAMES  # the raw model text is one catalogue name
        assert 0 < o.completion_tokens <= 8 and o.prompt_tokens > 300
    s = pol.stats()
    assert s["model_calls"] == 4 and s["latency_s_p50"] > 0.05  # a real model was asked


def test_prefix_reuse_across_two_uav_prompts_of_one_tick(server):
    pol = make_uav_policy(server.config(cache=False, max_concurrency=1, **COMPACT))
    a, b = pol.decide([uav_ctx(5, x_m=60.0), uav_ctx(6, x_m=333.0, neighbour_m=None)])
    n_stat = server.tokens(prompt_set("v2").uav_static(intent_spec().schema, AnswerStyle.compact))
    # the second prompt of the tick takes P_stat from the slot's cache and evaluates only what follows
    assert 0.95 * n_stat <= b.cached_tokens < b.prompt_tokens
    assert a.kind is b.kind is OutcomeKind.valid


def test_v3_evaluates_a_fraction_of_v2s_uncached_prompt(server):
    v3 = {"prompt_version": "v3", "answer_style": "compact"}
    pol = make_uav_policy(server.config(cache=False, max_concurrency=1, **v3))
    ctxs = [uav_ctx(7, memories=0, x_m=80.0), uav_ctx(8, memories=0, x_m=444.0, neighbour_m=None)]
    a, b = pol.decide(ctxs)
    assert a.kind is b.kind is OutcomeKind.valid and json.loads(b.answer) in INTENT_NAMES
    uncached = b.prompt_tokens - b.cached_tokens  # p_dyn + the chat template's closing tokens
    stat2 = prompt_set("v2").uav_static(intent_spec().schema, AnswerStyle.compact)
    dyn2 = server.tokens(prompt_set("v2").uav(ctxs[1], intent_spec().schema, AnswerStyle.compact)[len(stat2) :])
    assert uncached <= 60 and 3 * uncached < dyn2, (uncached, dyn2)
    stat3 = server.tokens(prompt_set("v3").uav_static(intent_spec().schema, AnswerStyle.compact))
    assert b.cached_tokens >= 0.95 * stat3  # P_stat (legend included) from the slot's cache


def test_full_directives_of_the_v1_layout(server):
    pol = make_uav_policy(server.config(prompt_version="v1", answer_style="full"))
    outs = pol.decide([uav_ctx(i, x_m=10.0 + 50 * i) for i in range(2)])
    for o in outs:
        assert o.kind in (OutcomeKind.valid, OutcomeKind.retried), o.error
        assert isinstance(o.value, SemanticDirective) and MEMORY_HEADER in o.prompt
        SemanticDirective.model_validate_json(o.answer)  # the raw model text itself validates
    again = pol.decide([uav_ctx(0, x_m=10.0)])[0]
    assert again.kind is OutcomeKind.cached and again.value == outs[0].value


def test_haps_decision_and_reflection(server):
    for style in ("full", "compact"):
        pol = make_haps_policy(server.config(prompt_version="v2", answer_style=style))
        out = pol.decide(haps_ctx())
        assert out.kind in (OutcomeKind.valid, OutcomeKind.retried), out.error
        dec = HapsDecision.model_validate_json(out.answer)
        assert dec == out.value and ("rationale" in json.loads(out.answer)) == (style == "full")
        if dec.uav_ids:
            assert set(dec.uav_ids) <= ({3, 5} if dec.action.value == "offload" else {1})
    note = make_uav_policy(server.config(**COMPACT)).reflect(reflection_ctx())
    assert note.kind in (OutcomeKind.valid, OutcomeKind.retried), note.error
    assert 0 < len(note.value) <= 200


def test_preflight_names_the_served_model(server):
    with pytest.raises(PreflightError, match=rf"model 'qwen3.5:9b' is not served .*{server.base_url}.*'gemma3-270m'"):
        make_uav_policy(server.config(model="qwen3.5:9b"), preflight=True)


def test_ollama_style_openai_path(server):
    """What an Ollama server does on its OpenAI path (/v1/chat/completions) holds against llama.cpp too:
    the request carries temperature and top_p explicitly and a one-turn user message."""
    body = make_uav_policy(server.config()).engine.transport.body("hi", {"type": "object"})
    assert (
        body["temperature"] == 0.0 and body["top_p"] == 1.0 and body["messages"] == [{"role": "user", "content": "hi"}]
    )
    r = httpx.post(f"{server.base_url}/chat/completions", json={**body, "max_tokens": 8}, timeout=60)
    assert r.status_code == 200 and r.json()["choices"][0]["message"]["content"] is not None
