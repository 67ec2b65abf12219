"""End to end with a real model: a short lockstep episode (M = 3) with both tiers on the ``openai``
backend against the real llama.cpp server (`llama-server`, prompts v1, full answers) loading Gemma 3 270M.

Every tier runs as the real service on one shared bus session (the in-process deployment, one code
path with the multi-process one); the memory-store keeps its SQLite file in the test's tmp folder.
The LLM exchanges are read back from the bus (``skylane/ep/<ep>/events/llm``), as a recorder sees them.
"""

from __future__ import annotations

import threading
from collections import Counter, defaultdict

import pytest
from llm_helpers import llm_scenario, run_episode, serve

from skylane.cognition import llama_server
from skylane.cognition.prompting import MEMORY_HEADER
from skylane.schemas import EpisodeState, HapsDecision, LlmExchange, SemanticDirective, keys

pytestmark = [pytest.mark.llm, pytest.mark.slow, pytest.mark.timeout(1800)]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    yield from serve(tmp_path_factory)


def test_short_lockstep_episode_on_a_real_model(server, tmp_path):
    # the full directive layout of prompts v1 (the defaults, v3 + compact answers: test_llm_smoke_arm.py)
    llm = server.config(timeout_s=120.0, prompt_version="v1", answer_style="full").model_dump()
    ep = "e2e-llm-ep"
    exchanges: list[LlmExchange] = []
    lock = threading.Lock()

    def keep(x: LlmExchange, _k: str) -> None:
        with lock:
            exchanges.append(x)

    subscribe = lambda bus: bus.subscribe(keys.events(ep, "llm"), LlmExchange, keep)  # noqa: E731
    st = run_episode(llm_scenario(llm, "e2e-llm"), ep, tmp_path, on_bus=subscribe)
    assert st.state is EpisodeState.completed, st.reason

    decisions = [x for x in exchanges if "Answer (JSON)" in x.prompt and "went badly" not in x.prompt]
    uav = [x for x in decisions if x.tier == "uav"]
    haps = [x for x in decisions if x.tier == "haps"]
    per_uav = Counter(x.agent_id for x in uav)
    assert len(per_uav) == 3 and min(per_uav.values()) >= 2, per_uav
    assert len(haps) >= 1
    # Directives came from the model for most calls, and every model answer used was schema-valid.
    outcomes = Counter(x.outcome for x in decisions)
    assert outcomes["valid"] + outcomes["retried"] + outcomes["cached"] > len(decisions) / 2, outcomes
    for x in decisions:
        if x.outcome in ("valid", "retried", "cached"):
            (SemanticDirective if x.tier == "uav" else HapsDecision).model_validate_json(x.answer)
        assert x.backend == "openai" and x.model == llama_server.MODEL_ALIAS
    # By the last LLM tick every pool holds experience, and the prompts carry the memory section.
    by_tick = defaultdict(list)
    for x in uav:
        by_tick[x.tick].append(x)
    last = by_tick[max(by_tick)]
    assert len(by_tick) >= 2 and all(MEMORY_HEADER in x.prompt for x in last), sorted(by_tick)
