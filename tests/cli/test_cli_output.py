"""Output for scripts and humans (issue 17, defect 7): --version, the scenario list and show, the shipped LLM
examples, human-readable logs."""

from __future__ import annotations

import io
import json
import logging
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from skylane.cli import app
from skylane.cli.scenario_input import load_scenario
from skylane.runtime import configure_logging
from skylane.runtime.version import code_version
from skylane.schemas import ScenarioConfig, scenarios

REPO = Path(__file__).resolve().parents[2]
runner = CliRunner()


def ok(args: list[str]) -> str:
    r = runner.invoke(app, args, prog_name="skylane")
    assert r.exit_code == 0, (r.stdout, r.stderr, r.exception)
    return r.stdout


def test_version_is_the_one_version_label() -> None:
    assert ok(["--version"]) == f"skylane {code_version().label}\n"


def test_scenarios_lists_every_shipped_one() -> None:
    listed = json.loads(ok(["scenarios", "--json"]))
    assert [s["name"] for s in listed] == scenarios.names()
    assert listed[0].keys() == {"name", "description", "n_uavs", "duration_s", "mode", "seed"}
    table = ok(["scenarios"])
    assert all(name in table for name in scenarios.names())


def test_show_prints_a_valid_scenario_file_with_overrides(tmp_path: Path) -> None:
    shown = ok(["scenarios", "show", "paper-m30"])
    assert ScenarioConfig.model_validate(yaml.safe_load(shown)) == scenarios.load("paper-m30")
    f = tmp_path / "mine.yaml"
    f.write_text(ok(["scenarios", "show", "default", "--set", "n_uavs=4", "--set", "agents.edge.backend=ollama"]))
    mine = load_scenario(str(f))  # what show prints, run as a file
    assert mine.n_uavs == 4 and mine.agents.edge.backend.value == "ollama"
    assert mine.model_dump(exclude={"n_uavs", "agents"}) == scenarios.load("default").model_dump(
        exclude={"n_uavs", "agents"}
    )
    own = yaml.safe_load(ok(["scenarios", "show", "default", "--no-full"]))
    assert own == yaml.safe_load((scenarios.DIR / "default.yaml").read_text())


@pytest.mark.parametrize("name", ["llm-ollama", "llm-openai"])
def test_the_shipped_llm_examples_validate_and_point_both_tiers(name: str) -> None:
    path = REPO / "docs" / "examples" / f"{name}.yaml"
    backend = name.removeprefix("llm-")
    sc = load_scenario(str(path))
    assert sc.agents.edge.backend.value == backend and sc.haps.llm.backend.value == backend
    assert sc.agents.edge.base_url and sc.haps.llm.base_url
    # every command the file's comments show parses (the --set ones against the default scenario)
    for line in path.read_text().splitlines():
        if "skylane episode run default --set" in line:
            sets = line.split("--set")[1:]
            sc2 = load_scenario("default", None, [s.strip() for s in sets])
            assert sc2.agents.edge.backend.value == backend


def test_text_logs_are_readable_lines(monkeypatch: pytest.MonkeyPatch) -> None:
    root = logging.getLogger()
    saved = root.handlers[:], root.level
    buf = io.StringIO()
    try:
        monkeypatch.setattr("sys.stderr", buf)
        monkeypatch.setenv("SKYLANE_LOG_FORMAT", "text")
        configure_logging("sim", "sim-0")
        logging.getLogger("skylane.sim").info("episode started", extra={"episode": "ep-1", "tick": 0})
        monkeypatch.setenv("SKYLANE_LOG_FORMAT", "json")
        configure_logging("sim", "sim-0")
        logging.getLogger("skylane.sim").info("episode started", extra={"episode": "ep-1"})
        monkeypatch.setenv("SKYLANE_LOG_FORMAT", "xml")
        with pytest.raises(ValueError, match="SKYLANE_LOG_FORMAT='xml': use json"):
            configure_logging("sim", "sim-0")
    finally:
        root.handlers[:], _ = saved
        root.setLevel(saved[1])
    text, js = buf.getvalue().splitlines()
    assert " INFO    sim-0 skylane.sim: episode started  episode=ep-1  tick=0" in text
    assert json.loads(js)["event"] == "episode started" and json.loads(js)["episode"] == "ep-1"
