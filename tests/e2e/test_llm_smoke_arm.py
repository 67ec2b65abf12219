"""The smoke experiment's LLM arm in ``make test``: ``skylane lab sweep smoke-llm`` (M = 2, LLM ticks 0 and 10,
both tiers on llama-server with Gemma 3 270M, prompts v3, compact answers) then ``skylane lab report``. A
broken LLM path — server, prompts, answers, preflight, the lab's cost accounting — fails here: the episode
must complete with every directive from the model (no fallback), and the report must show what it cost.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import yaml
from llm_helpers import serve
from typer.testing import CliRunner

from skylane.lab import experiments as xp
from skylane.lab.records import read_records

pytestmark = [pytest.mark.llm, pytest.mark.slow, pytest.mark.timeout(900)]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    yield from serve(tmp_path_factory, slots=1)


def test_smoke_llm_arm_runs_and_reports_its_cost(server, tmp_path: Path):
    from skylane.cli import app

    # the shipped experiment, pointed at this server's port
    data = yaml.safe_load(xp.path_of("smoke-llm").read_text())
    tiers = (data["overrides"]["agents"]["edge"], data["overrides"]["haps"]["llm"])
    assert {t["base_url"] for t in tiers} == {"http://127.0.0.1:8080/v1"}  # llama-server's default port
    for t in tiers:
        t["base_url"] = server.base_url
    exp = tmp_path / "smoke-llm.yaml"
    exp.write_text(yaml.safe_dump(data))
    out = tmp_path / "results"
    r = CliRunner().invoke(app, ["lab", "sweep", str(exp), "--results", str(out), "--workers", "1", "--quiet"])
    assert r.exit_code == 0, r.output
    [rec] = list(read_records(out))
    assert rec.status == "ok", rec.error
    outcomes = rec.metrics["decision_outcomes"]
    # 2 UAVs × LLM ticks 0 and 10, one HAPS decision: all answered by the model, none from a fallback
    assert outcomes["uav"].get("fallback", 0) == 0 and sum(outcomes["uav"].values()) >= 4, outcomes
    assert outcomes["haps"].get("fallback", 0) == 0 and sum(outcomes["haps"].values()) >= 1, outcomes
    assert not rec.metrics.get("degraded"), rec.metrics.get("degraded_reasons")
    uav, haps = rec.llm["uav"], rec.llm["haps"]
    assert uav["model_calls"] >= 4 and uav["fallbacks"] == 0 and haps["model_calls"] >= 1
    assert uav["prompt_tokens"] > uav["cached_tokens"] > 0  # v3's P_stat came from the slot's cache
    assert 0 < uav["completion_tokens"] <= 8 * uav["model_calls"]  # compact answers: a few tokens each

    r = CliRunner().invoke(app, ["lab", "report", str(out)])
    assert r.exit_code == 0, r.output
    with open(out / "report" / "cost.csv", newline="") as fh:
        [row] = list(csv.DictReader(fh))
    assert row["method"] == "proposed" and int(row["uav_model_calls"]) == uav["model_calls"]
    assert float(row["uav_fallback_rate"]) == 0.0 and float(row["haps_fallback_rate"]) == 0.0
    summary = (out / "report" / "summary.md").read_text()
    assert "## Cost" in summary and "LLM gemma3-270m (openai)" in summary  # labelled as the LLM it is
