"""The replay cache: record every exchange, replay without model calls, a missing exchange is an error
(or a live call when allowed), one file per policy. Against the Ollama wire-format double; the episode
round trip with the real model is tests/e2e/test_llm_replay_episode.py."""

from __future__ import annotations

import json
import socket

import pytest
from llm_contexts import haps_ctx, reflection_ctx, uav_ctx
from ollama_double import OllamaDouble

from skylane.cognition.factory import make_haps_policy, make_uav_policy
from skylane.cognition.policy import OutcomeKind
from skylane.cognition.replay import ReplayMissError
from skylane.schemas import LlmConfig


@pytest.fixture
def server():
    with OllamaDouble() as srv:
        yield srv


def closed_port_url() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"http://127.0.0.1:{s.getsockname()[1]}"


def cfg(url: str, replay: str, replay_dir, **kw) -> LlmConfig:
    base = {
        "backend": "ollama",
        "base_url": url,
        "timeout_s": 0.5,
        "seed": 7,
        "replay": replay,
        "replay_dir": str(replay_dir),
        "cache": False,
        "prompt_version": "v1",  # prompts that name the UAV: two UAVs' requests differ
        "answer_style": "full",
    }
    return LlmConfig.model_validate({**base, **kw})


def outcomes(outs) -> list[tuple]:
    return [(o.kind, o.value, o.answer, o.error) for o in outs]


def test_record_then_replay_is_identical_without_model_calls(server, tmp_path):
    # a tick with a valid answer, an invalid-then-valid one, and a timeout twice (a fallback)
    server.script = [("ok", None), ("ok", '{"maneuver": "barrel_roll"}'), ("ok", None), ("sleep", 1.0), ("sleep", 1.0)]
    ctxs = [uav_ctx(i, x_m=10.0 + 40 * i) for i in range(3)]
    rec = make_uav_policy(cfg(server.url, "record", tmp_path, max_concurrency=1))
    live = rec.decide(ctxs)
    note = rec.reflect(reflection_ctx())
    rec.close()
    assert [o.kind for o in live] == [OutcomeKind.valid, OutcomeKind.retried, OutcomeKind.fallback]
    [f] = list(tmp_path.glob("uav-*.jsonl"))
    lines = [json.loads(x) for x in f.read_text().splitlines()]
    assert len(lines) == 6 and sum("error" in x for x in lines) == 2  # 5 decisions' calls + 1 reflection
    for x in lines:
        assert {"tier", "model", "prompt_sha256", "options", "schema", "latency_s"} <= set(x)
        assert x["tier"] == "uav" and x["model"] == "qwen3.5:9b" and x["options"]["seed"] == 7
    n_requests = len(server.requests)

    # replay against a closed port: nothing can answer but the files
    rep = make_uav_policy(cfg(closed_port_url(), "replay", tmp_path, max_concurrency=1), preflight=True)
    again = rep.decide(ctxs)
    assert outcomes(again) == outcomes(live)
    assert rep.reflect(reflection_ctx()).value == note.value
    s = rep.stats()
    assert s["model_calls"] == 0 and s["replayed"] == 5 and s["reflect"]["replayed"] == 1
    assert len(server.requests) == n_requests
    assert not list(tmp_path.glob("uav-*.jsonl"))[1:]  # replay wrote nothing


def test_missing_entry_is_an_error_unless_live_calls_are_allowed(server, tmp_path):
    make_uav_policy(cfg(server.url, "record", tmp_path)).decide([uav_ctx(0)])
    rep = make_uav_policy(cfg(server.url, "replay", tmp_path))
    assert rep.decide([uav_ctx(0)])[0].kind is OutcomeKind.valid
    with pytest.raises(ReplayMissError, match=r"no recorded answer for this uav request .*replay='replay_or_live'"):
        rep.decide([uav_ctx(1)])
    n = len(server.requests)
    mixed = make_uav_policy(cfg(server.url, "replay_or_live", tmp_path))
    [a, b] = mixed.decide([uav_ctx(0), uav_ctx(1)])
    assert a.kind is b.kind is OutcomeKind.valid and len(server.requests) == n + 1  # only the missing one asked
    mixed.close()
    assert len(list(tmp_path.glob("uav-*.jsonl"))) == 2  # one file per policy
    # now both are recorded
    assert [o.kind for o in make_uav_policy(cfg(server.url, "replay", tmp_path)).decide([uav_ctx(1)])] == [
        OutcomeKind.valid
    ]


def test_tiers_and_options_are_part_of_the_key(server, tmp_path):
    server.pick = 1
    make_haps_policy(cfg(server.url, "record", tmp_path, model="qwen3.5:122b")).decide(haps_ctx())
    assert len(list(tmp_path.glob("haps-*.jsonl"))) == 1
    ok = make_haps_policy(cfg(server.url, "replay", tmp_path, model="qwen3.5:122b")).decide(haps_ctx())
    assert ok.kind is OutcomeKind.valid
    with pytest.raises(ReplayMissError):  # another seed is another request
        make_haps_policy(cfg(server.url, "replay", tmp_path, model="qwen3.5:122b", seed=8)).decide(haps_ctx())


def test_replay_configuration_errors(tmp_path):
    with pytest.raises(ValueError, match="replay='record' needs replay_dir"):
        LlmConfig(backend="ollama", replay="record")
    with pytest.raises(ValueError, match="does not exist"):
        make_uav_policy(cfg("http://127.0.0.1:1", "replay", tmp_path / "nothing"))
    (tmp_path / "bad.jsonl").write_text("{not json\n")
    with pytest.raises(ValueError, match=r"bad.jsonl:1: not an exchange record"):
        make_uav_policy(cfg("http://127.0.0.1:1", "replay", tmp_path))
