"""The cost columns of ``skylane lab report`` (cost.csv, cost_episodes.csv, summary.md) on hand-built records:
model calls and tokens from EpisodeRecord.llm, fallback rate from decision_outcomes, wall time; an older
record without the counters stays blank, never zero."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from skylane.lab.records import EPISODES_FILE, EpisodeKey, EpisodeRecord
from skylane.lab.report import build_report
from skylane.runtime.version import CodeVersion

CODE = CodeVersion(version="0.1.0", commit="c" * 40, dirty=False)


def usage(calls: int, prompt: int, cached: int, gen: int, outcomes: int, fallbacks: int = 0) -> dict:
    return {
        "outcomes": outcomes,
        "fallbacks": fallbacks,
        "model_calls": calls,
        "replayed": 0,
        "prompt_tokens": prompt,
        "cached_tokens": cached,
        "completion_tokens": gen,
        "latency_s": 0.5 * outcomes,
    }


def record(method: str, seed: int, outcomes: dict, llm: dict | None, wall_s: float) -> EpisodeRecord:
    return EpisodeRecord(
        experiment="cost",
        key=EpisodeKey(method=method, n_uavs=2, seed=seed, scenario_hash="0" * 16, code=CODE.label),
        seed_index=seed,
        code_version=CODE,
        status="ok",
        metrics={"transport_reward": 1.0, "decision_outcomes": outcomes},
        llm=llm,
        wall_s=wall_s,
        cpu_s=wall_s / 2,
    )


@pytest.fixture(scope="module")
def out(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("cost")
    recs = [
        # the LLM arm: 4 UAV directives (1 a fallback after a retry: 5 model calls), 1 HAPS directive
        record(
            "proposed",
            0,
            {"uav": {"openai": 3, "fallback": 1}, "haps": {"openai": 1}},
            {"uav": usage(5, 3000, 2000, 25, 4, 1), "haps": usage(1, 900, 0, 12, 1)},
            10.0,
        ),
        record(
            "proposed",
            1,
            {"uav": {"openai": 4}, "haps": {"openai": 1}},
            {"uav": usage(4, 2400, 2000, 20, 4), "haps": usage(1, 900, 800, 10, 1)},
            14.0,
        ),
        # a rule-based method: directives, no model calls
        record("no-memory", 0, {"uav": {"rule": 4}, "haps": {"rule": 1}}, {}, 2.0),
        # an older record: no counters at all
        record("no-memory", 1, {"uav": {"rule": 4}, "haps": {"rule": 1}}, None, 3.0),
    ]
    (d / EPISODES_FILE).write_text("".join(r.model_dump_json() + "\n" for r in recs))
    build_report(d, d / "report")
    return d / "report"


def rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_cost_per_method(out):
    by = {r["method"]: r for r in rows(out / "cost.csv")}
    llm, rule = by["proposed"], by["no-memory"]
    assert llm["episodes"] == "2" and llm["episodes_counted"] == "2" and float(llm["wall_s_mean"]) == 12.0
    assert llm["uav_decisions"] == "8" and float(llm["uav_fallback_rate"]) == 0.125
    assert llm["uav_model_calls"] == "9" and float(llm["uav_model_calls_per_episode"]) == 4.5
    assert float(llm["uav_prompt_tokens_per_episode"]) == 2700 and float(llm["uav_cached_tokens_per_episode"]) == 2000
    assert float(llm["uav_completion_tokens_per_episode"]) == 22.5
    assert float(llm["uav_llm_latency_s_per_decision"]) == 0.5
    assert llm["haps_model_calls"] == "2" and float(llm["haps_fallback_rate"]) == 0.0
    # the rule method: zero calls where counted, the older record does not count as zero
    assert rule["episodes_counted"] == "1" and rule["uav_model_calls"] == "0"
    assert float(rule["uav_model_calls_per_episode"]) == 0.0 and float(rule["uav_fallback_rate"]) == 0.0


def test_cost_per_episode_and_in_the_summary(out):
    eps = rows(out / "cost_episodes.csv")
    assert len(eps) == 4
    first = next(r for r in eps if r["method"] == "proposed" and r["seed"] == "0")
    assert first["uav_model_calls"] == "5" and first["uav_fallbacks"] == "1" and first["uav_fallback_rate"] == "0.25"
    assert first["wall_s"] == "10.0" and first["cpu_s"] == "5.0" and first["haps_prompt_tokens"] == "900"
    old = next(r for r in eps if r["method"] == "no-memory" and r["seed"] == "1")
    assert old["uav_model_calls"] == "" and old["uav_decisions"] == "4"
    text = (out / "summary.md").read_text()
    assert "## Cost (per method and M" in text
    table = text.split("## Cost")[1].split("\n## ")[0]
    line = next(x for x in table.splitlines() if x.startswith("| proposed"))
    assert "| 2 | 2 | 12 | 4.5 | 2,700 (2,000) | 22.5 | 0.125 | 1 | 900 (400) | 11 | 0 |" in line, line
