"""The replay cache end to end with a real model: a short lockstep episode (M = 3) with both tiers on
llama-server (Gemma 3 270M, prompts v2, compact answers) is recorded, then replayed with every tier
pointed at a closed port — the episode's metrics and ticks.csv are identical and no model was asked
(a model call there would be an ``unreachable`` fallback and change the decision counts).

An episode whose LLM server is unreachable is refused at set-up, with the URL in the reason.
"""

from __future__ import annotations

import json
import socket

import pytest
from llm_helpers import llm_scenario, run_episode, serve

from skylane.schemas import EpisodeState

pytestmark = [pytest.mark.llm, pytest.mark.slow, pytest.mark.timeout(1800)]

#: Metrics that depend on wall time or scheduling (tests/e2e/test_closed_loop.py).
NON_DETERMINISTIC = {"wall_time_s", "setup_s", "real_time_factor", "latency_s", "events"}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    yield from serve(tmp_path_factory, slots=2)


def closed_port_url() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"http://127.0.0.1:{s.getsockname()[1]}/v1"


NAME = "e2e-llm-replay"


def test_record_then_replay_gives_the_same_episode_without_model_calls(server, tmp_path):
    replay_dir = tmp_path / "replay"
    llm = server.config(
        timeout_s=120.0, prompt_version="v2", answer_style="compact", replay="record", replay_dir=str(replay_dir)
    ).model_dump(mode="json")
    rec = run_episode(llm_scenario(llm, NAME), "rec", tmp_path)
    assert rec.state is EpisodeState.completed, rec.reason
    files = sorted(replay_dir.glob("*.jsonl"))
    assert {f.name.split("-")[0] for f in files} == {"uav", "haps"}
    n_exchanges = sum(len(f.read_text().splitlines()) for f in files)
    outcomes = rec.metrics["decision_outcomes"]
    assert outcomes["uav"].get("valid", 0) + outcomes["uav"].get("retried", 0) >= 6, outcomes  # the model answered

    dead = {**llm, "base_url": closed_port_url(), "replay": "replay"}
    rep = run_episode(llm_scenario(dead, NAME), "rep", tmp_path)
    assert rep.state is EpisodeState.completed, rep.reason
    strip = lambda m: {k: v for k, v in m.items() if k not in NON_DETERMINISTIC}  # noqa: E731
    assert strip(rep.metrics) == strip(rec.metrics)
    assert (tmp_path / "rep" / "ticks.csv").read_bytes() == (tmp_path / "rec" / "ticks.csv").read_bytes()
    assert json.loads((tmp_path / "rep" / "metrics.json").read_text())["decision_outcomes"] == outcomes
    assert sorted(replay_dir.glob("*.jsonl")) == files  # replay wrote nothing, asked nothing
    assert sum(len(f.read_text().splitlines()) for f in files) == n_exchanges

    # the same scenario live against the closed port is refused at set-up
    live = run_episode(llm_scenario({**dead, "replay": "off", "replay_dir": None}, NAME), "dead", tmp_path)
    assert live.state is not EpisodeState.completed
    assert "is not reachable" in (live.reason or "") and dead["base_url"] in live.reason, live.reason
