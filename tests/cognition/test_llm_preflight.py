"""No silent fallback: an episode that names an LLM backend is refused at set-up when the server does not
answer or lacks the model, with a message naming the base URL and what to run. Against the Ollama
wire-format double (Ollama's /api/show and OpenAI-style /v1/models) and a closed port."""

from __future__ import annotations

import socket

import pytest
from ollama_double import OllamaDouble

from skylane.cognition.factory import make_haps_policy, make_uav_policy
from skylane.cognition.transport import PreflightError
from skylane.schemas import AgentAssignment, EpisodeStart, LlmConfig, scenarios


@pytest.fixture
def server():
    with OllamaDouble() as srv:
        yield srv


def closed_port_url() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"http://127.0.0.1:{s.getsockname()[1]}"


def test_ollama_model_present_passes_and_missing_model_says_pull(server):
    make_uav_policy(LlmConfig(backend="ollama", base_url=server.url), preflight=True).close()
    assert ("/api/show", {"model": "qwen3.5:9b"}) in server.requests
    with pytest.raises(PreflightError) as e:
        make_uav_policy(LlmConfig(backend="ollama", base_url=server.url, model="qwen3.5:4b"), preflight=True)
    msg = str(e.value)
    assert "model 'qwen3.5:4b' is not on the ollama server at " + server.url in msg
    assert "run `ollama pull qwen3.5:4b`" in msg


def test_unreachable_ollama_names_the_url_and_what_to_run():
    url = closed_port_url()
    with pytest.raises(PreflightError) as e:
        make_haps_policy(LlmConfig(backend="ollama", base_url=url, model="qwen3.5:122b"), preflight=True)
    msg = str(e.value)
    assert f"ollama server at {url} is not reachable" in msg and "`ollama pull qwen3.5:122b`" in msg


def test_openai_model_list(server):
    base = f"{server.url}/v1"
    make_uav_policy(LlmConfig(backend="openai", base_url=base), preflight=True).close()
    with pytest.raises(PreflightError, match=r"model 'gpt-x' is not served by the openai server at .*/v1 \(it serves"):
        make_uav_policy(LlmConfig(backend="openai", base_url=base, model="gpt-x"), preflight=True)
    with pytest.raises(PreflightError, match=r"openai server at .* is not reachable"):
        make_uav_policy(LlmConfig(backend="openai", base_url=closed_port_url() + "/v1"), preflight=True)


def test_without_preflight_a_dead_server_is_a_counted_fallback_later():
    # mid-episode failures stay fallbacks: only set-up refuses (tests/cognition/test_llm_backends.py)
    pol = make_uav_policy(LlmConfig(backend="ollama", base_url=closed_port_url(), timeout_s=1.0))
    assert pol.stats()["fallback"] == 0


def _llm_scenario(url: str, model: str = "qwen3.5:9b"):
    base = scenarios.load("default")
    llm = {"backend": "ollama", "base_url": url, "model": model}
    return base.model_validate(
        {
            **base.model_dump(),
            "n_uavs": 2,
            "agents": {**base.agents.model_dump(), "edge": llm, "tele_selector": "stay", "ddqn_checkpoint": None},
            "haps": {**base.haps.model_dump(), "llm": llm},
        }
    )


def test_agent_host_and_haps_meta_refuse_the_episode(server):
    from skylane.haps_meta.controller import MetaController
    from skylane.sim.drone import load_drone_model
    from skylane.uav_agent.host import AgentHost

    for url, model, want in (
        (closed_port_url(), "qwen3.5:9b", "is not reachable"),
        (server.url, "qwen3.5:0.8b", "run `ollama pull qwen3.5:0.8b`"),
    ):
        sc = _llm_scenario(url, model)
        a = AgentAssignment(
            episode_id="ep-pf",
            tick=0,
            host_id="h0",
            uav_ids=[0, 1],
            drone=load_drone_model(),
            targets_m=[(0.0, 0.0, 100.0), (10.0, 0.0, 100.0)],
            n_bs=2,
            scenario=sc,
        )
        ack = AgentHost("h0").assign(a)
        assert not ack.accepted and want in ack.detail and url in ack.detail, ack.detail
        ack = MetaController().reset(EpisodeStart(episode_id="ep-pf", scenario=sc, runs_dir="runs"))
        assert not ack.accepted and want in ack.detail and url in ack.detail, ack.detail
    # the model is there: accepted
    sc = _llm_scenario(server.url)
    ack = MetaController().reset(EpisodeStart(episode_id="ep-ok", scenario=sc, runs_dir="runs"))
    assert ack.accepted, ack.detail
