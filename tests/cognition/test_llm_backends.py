"""LLM backends against a server that speaks Ollama's wire format: prompts, validation, retry, fallback,
cache, concurrency, both tiers, reflection, and the failure modes (schema ignored, timeouts, 404, 503)."""

from __future__ import annotations

import json
import socket
import time

import pytest
from llm_contexts import haps_ctx, reflection_ctx, uav_ctx
from ollama_double import OllamaDouble

from skylane.cognition.factory import make_haps_policy, make_uav_policy
from skylane.cognition.llm_policy import LlmHapsPolicy, LlmUavPolicy
from skylane.cognition.policy import OutcomeKind
from skylane.cognition.prompting import MEMORY_HEADER
from skylane.cognition.rule import RuleHapsPolicy, RuleUavPolicy
from skylane.schemas import HapsActionKind, LlmConfig, Maneuver


@pytest.fixture
def server():
    with OllamaDouble() as srv:
        yield srv


def cfg(server: OllamaDouble | None, **kw) -> LlmConfig:
    """These tests pin the full directive layout of prompts v1 (v3 and compact answers, the defaults:
    test_llm_prompt_v3.py, test_llm_compact.py)."""
    base = {"backend": "ollama", "base_url": server.url if server else None, "timeout_s": 5.0, "seed": 7}
    base |= {"prompt_version": "v1", "answer_style": "full"}
    return LlmConfig.model_validate({**base, **kw})


def test_valid_answer_and_the_request_ollama_documents(server):
    pol = make_uav_policy(cfg(server, num_ctx=2048, keep_alive="5m"))
    assert isinstance(pol, LlmUavPolicy)
    [out] = pol.decide([uav_ctx()])
    assert out.kind is OutcomeKind.valid and out.backend == "ollama" and out.model == "qwen3.5:9b"
    assert out.value.maneuver is Maneuver.cruise  # the double answers the first enum value
    assert json.loads(out.answer)["maneuver"] == "cruise"
    path, body = server.requests[0]
    assert path == "/api/generate"  # the default: /api/generate enforces format with think=False
    assert body["think"] is False and body["stream"] is False and body["keep_alive"] == "5m"
    assert body["format"]["properties"]["maneuver"]["enum"][0] == "cruise"
    assert body["options"] == {"temperature": 0.0, "num_predict": 160, "num_ctx": 2048, "seed": 7}
    # P = P_stat ⊕ p_dyn ⊕ P_mem, in that order, and the prompt sent is the one reported.
    p = out.prompt
    assert body["prompt"] == p
    assert p.index("onboard flight agent") < p.index("Current situation") < p.index(MEMORY_HEADER)
    assert "collision risk: high" in p and "nearest neighbour 12.0 m away" in p
    assert "Correction: slow down before the neighbour closes in" in p
    assert pol.stats()["valid"] == 1 and pol.stats()["fallback"] == 0


def test_no_memories_means_no_memory_section(server):
    [out] = make_uav_policy(cfg(server)).decide([uav_ctx(memories=0)])
    assert MEMORY_HEADER not in out.prompt


def test_qwen_bug_schema_ignored_on_chat_falls_back_to_rule(server):
    server.qwen_bug = True
    pol = make_uav_policy(cfg(server, ollama_api="chat"))
    ctx = uav_ctx()
    [out] = pol.decide([ctx])
    assert out.kind is OutcomeKind.fallback and "not JSON" in out.error
    assert out.value == RuleUavPolicy().decide([ctx])[0].value
    assert [p for p, _ in server.requests] == ["/api/chat", "/api/chat"]  # one bounded retry, no more
    s = pol.stats()
    assert s["fallback"] == 1 and s["errors"] == {"invalid": 2} and s["model_calls"] == 2
    # /api/generate on the same buggy server is enforced.
    [out2] = make_uav_policy(cfg(server)).decide([ctx])
    assert out2.kind is OutcomeKind.valid


def test_invalid_then_valid_is_retried_with_the_error_in_the_prompt(server):
    server.script = [("ok", '{"maneuver": "barrel_roll", "speed_mps": 10}'), ("ok", None)]
    [out] = make_uav_policy(cfg(server)).decide([uav_ctx()])
    assert out.kind is OutcomeKind.retried and "maneuver" in out.error
    retry_prompt = server.requests[1][1]["prompt"]
    assert retry_prompt.startswith(out.prompt) and "previous answer was rejected" in retry_prompt


def test_out_of_range_number_is_a_schema_violation(server):
    server.default = ("ok", '{"maneuver": "cruise", "speed_mps": 99}')
    [out] = make_uav_policy(cfg(server, max_retries=0)).decide([uav_ctx()])
    assert out.kind is OutcomeKind.fallback and "speed_mps" in out.error


def test_truncated_answer_counts_and_falls_back(server):
    server.default = ("truncate", None)
    pol = make_uav_policy(cfg(server))
    [out] = pol.decide([uav_ctx()])
    assert out.kind is OutcomeKind.fallback and pol.stats()["errors"] == {"truncated": 2}


def test_timeout_is_bounded_and_falls_back(server):
    server.default = ("sleep", 2.0)
    pol = make_uav_policy(cfg(server, timeout_s=0.3))
    t0 = time.perf_counter()
    [out] = pol.decide([uav_ctx()])
    assert time.perf_counter() - t0 < 1.5
    assert out.kind is OutcomeKind.fallback and out.error.startswith("timeout")
    assert pol.stats()["errors"] == {"timeout": 2}


def test_model_not_found_404(server):
    pol = make_uav_policy(cfg(server, model="qwen3.5:4b"))
    [out] = pol.decide([uav_ctx()])
    assert out.kind is OutcomeKind.fallback and "model_not_found" in out.error and "qwen3.5:4b" in out.error


def test_queue_full_503_then_served(server):
    server.script = [("status", (503, "server busy, please try again.  maximum pending requests exceeded"))]
    pol = make_uav_policy(cfg(server))
    [out] = pol.decide([uav_ctx()])
    assert out.kind is OutcomeKind.retried and out.error.startswith("queue_full")


def test_unreachable_server():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    pol = make_uav_policy(LlmConfig(backend="ollama", base_url=f"http://127.0.0.1:{port}", timeout_s=1.0))
    [out] = pol.decide([uav_ctx()])
    assert out.kind is OutcomeKind.fallback and out.error.startswith("unreachable")


def test_cache_serves_identical_prompts_at_temperature_zero(server):
    pol = make_uav_policy(cfg(server))
    a = pol.decide([uav_ctx()])[0]
    b = pol.decide([uav_ctx()])[0]
    assert (a.kind, b.kind) == (OutcomeKind.valid, OutcomeKind.cached) and a.value == b.value
    assert len(server.requests) == 1 and pol.stats()["cache_hit_rate"] == 0.5
    hot = make_uav_policy(cfg(server, temperature=0.7))
    hot.decide([uav_ctx()])
    hot.decide([uav_ctx()])
    assert len(server.requests) == 3 and hot.stats()["cached"] == 0
    off = make_uav_policy(cfg(server, cache=False))
    assert [off.decide([uav_ctx()])[0].kind for _ in range(2)] == [OutcomeKind.valid] * 2


def test_decisions_of_one_tick_are_concurrent(server):
    server.delay_s = 0.3
    ctxs = [uav_ctx(i, x_m=10.0 + i) for i in range(6)]
    seq = make_uav_policy(cfg(server, max_concurrency=1, cache=False))
    t0 = time.perf_counter()
    seq.decide(ctxs)
    t_seq = time.perf_counter() - t0
    assert server.max_in_flight == 1
    par = make_uav_policy(cfg(server, max_concurrency=6, cache=False))
    t0 = time.perf_counter()
    outs = par.decide(ctxs)
    t_par = time.perf_counter() - t0
    assert server.max_in_flight >= 3 and t_par < t_seq / 2
    assert [o.prompt.count("UAV uav-") > 0 for o in outs] == [True] * 6
    assert [f"uav-{i}" in o.prompt for i, o in enumerate(outs)] == [True] * 6  # same order as the contexts


def test_haps_tier_offload_limited_to_haps_users(server):
    server.pick = 1  # the double picks the second anyOf branch: offload
    pol = make_haps_policy(cfg(server, model="qwen3.5:122b"))
    assert isinstance(pol, LlmHapsPolicy)
    out = pol.decide(haps_ctx())
    assert out.kind is OutcomeKind.valid and out.value.action is HapsActionKind.offload
    assert set(out.value.uav_ids) <= {3, 5}
    assert "meta-controller" in out.prompt and "load 120.0 Mb/s of capacity 100.0 Mb/s" in out.prompt
    assert MEMORY_HEADER in out.prompt
    branches = server.requests[0][1]["format"]["anyOf"]
    assert [b["properties"]["action"]["const"] for b in branches] == ["idle", "offload", "recall"]


def test_haps_repeated_ids_are_collapsed(server):
    server.default = ("ok", '{"action": "offload", "uav_ids": [5, 3, 5], "rationale": ""}')
    out = make_haps_policy(cfg(server, model="qwen3.5:122b")).decide(haps_ctx())
    assert out.kind is OutcomeKind.valid and out.value.uav_ids == [5, 3]


def test_haps_semantic_check_falls_back_to_algorithm_1(server):
    server.default = ("ok", '{"action": "recall", "uav_ids": [4], "rationale": ""}')  # 4 was never offloaded
    ctx = haps_ctx()
    out = make_haps_policy(cfg(server, model="qwen3.5:122b")).decide(ctx)
    assert out.kind is OutcomeKind.fallback and "recall must name offloaded UAVs [1]" in out.error
    assert out.value == RuleHapsPolicy().decide(ctx).value


def test_reflection_note_and_its_fallback(server):
    pol = make_uav_policy(cfg(server, cache=False))
    out = pol.reflect(reflection_ctx())
    assert out.kind is OutcomeKind.valid and out.value == "ok"
    assert "went badly" in out.prompt and "-29.70" in out.prompt
    server.default = ("ok", '{"note": ""}')
    bad = pol.reflect(reflection_ctx())
    assert bad.kind is OutcomeKind.fallback and bad.value == RuleUavPolicy().reflect(reflection_ctx()).value
    assert pol.stats()["reflect"]["calls"] == 2 and pol.stats()["calls"] == 0


def test_openai_backend_against_ollama_v1(server, monkeypatch):
    monkeypatch.setenv("SKYLANE_LLM_API_KEY", "sk-test")
    pol = make_uav_policy(cfg(server, backend="openai", base_url=server.url + "/v1", temperature=0.0))
    [out] = pol.decide([uav_ctx()])
    assert out.kind is OutcomeKind.valid and out.backend == "openai"
    path, body = server.requests[0]
    assert path == "/v1/chat/completions"
    assert body["response_format"]["type"] == "json_schema" and body["temperature"] == 0.0 and body["top_p"] == 1.0
    assert body["max_tokens"] == 160 and body["seed"] == 7 and body["messages"][0]["role"] == "user"


def test_rule_backend_from_the_factory():
    assert isinstance(make_uav_policy(LlmConfig()), RuleUavPolicy)
    assert isinstance(make_haps_policy(LlmConfig()), RuleHapsPolicy)


def test_unknown_prompt_version_is_refused():
    with pytest.raises(ValueError, match="no prompt templates for version 'v9'"):
        make_uav_policy(LlmConfig(backend="ollama", prompt_version="v9"))
