"""Bad input on the command line: one or two lines on stderr naming the file, field and fix; a traceback only
with ``skylane --debug`` (issue 17, defect 5)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from skylane.cli import app

runner = CliRunner()


def fails(args: list[str], code: int | None = None) -> str:
    """stderr of a refused command: non-zero exit, nothing on stdout, at most two lines, no traceback."""
    r = runner.invoke(app, args, prog_name="skylane")
    assert r.exit_code != 0 and (code is None or r.exit_code == code), (r.exit_code, r.stdout, r.stderr)
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception  # handled, not raised
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert 1 <= len(lines) <= 2, r.stderr
    assert lines[0].startswith("error: ") and "Traceback" not in r.stderr
    return r.stderr


def test_negative_n_uavs_names_the_option() -> None:
    err = fails(["episode", "run", "default", "--n-uavs", "-3"], code=2)
    assert "'--n-uavs'" in err and "greater than or equal to 1" in err and "skylane episode run --help" in err


def test_a_duration_that_is_not_whole_ticks_says_the_nearest() -> None:
    err = fails(["episode", "run", "default", "--duration-s", "0.03"], code=1)
    assert "duration_s (0.03) must be a whole number of ticks of 0.05 s (nearest: 0.05)" in err


def test_a_yaml_syntax_error_names_the_file_and_line(tmp_path: Path) -> None:
    f = tmp_path / "broken.yaml"
    f.write_text("name: broken\nn_uavs: 3\nsim:\n  traffic: [mixed\n  backend: vectorized\n")
    err = fails(["episode", "run", str(f)])
    assert err.startswith(f"error: {f}:5:") and "not valid YAML" in err


def test_a_misspelt_field_in_a_file_gets_the_nearest_name(tmp_path: Path) -> None:
    f = tmp_path / "typo.yaml"
    f.write_text("name: typo\nn_uav: 3\n")
    assert f"{f}: unknown field 'n_uav'; did you mean 'n_uavs'?" in fails(["episode", "run", str(f)])
    f.write_text("name: typo\nsim:\n  backnd: vectorized\n")
    assert "unknown field 'sim.backnd'; did you mean 'sim.backend'?" in fails(["episode", "run", str(f)])


def test_a_bad_value_in_a_file_names_the_file_and_field(tmp_path: Path) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text("name: bad\nn_uavs: 0\n")
    assert f"{f}: n_uavs: Input should be greater than or equal to 1 (got 0)" in fails(["episode", "run", str(f)])


def test_a_missing_file_and_an_unknown_scenario() -> None:
    err = fails(["episode", "run", "no/such/file.yaml"])
    assert "scenario file no/such/file.yaml does not exist" in err and "default" in err
    assert "did you mean 'default'?" in fails(["episode", "run", "defualt"])


def test_set_overrides_are_checked_like_files() -> None:
    err = fails(["episode", "run", "default", "--set", "agents.edg.backend=ollama"])
    assert "command line: unknown field 'agents.edg'; did you mean 'agents.edge'?" in err
    assert "KEY=VALUE" in fails(["episode", "run", "default", "--set", "n_uavs"])
    assert "agents.edge.backend: Input should be 'rule', 'ollama' or 'openai'" in fails(
        ["episode", "run", "default", "--set", "agents.edge.backend=gpt"]
    )


def test_an_unknown_option_is_a_usage_error() -> None:
    assert "No such option: --bogus" in fails(["episode", "run", "--bogus"], code=2)


@pytest.mark.parametrize("debug", [False, True])
def test_the_installed_command_shows_a_traceback_only_with_debug(debug: bool) -> None:
    args = [sys.executable, "-m", "skylane.cli", *(["--debug"] if debug else []), "episode", "run", "nope.yaml"]
    out = subprocess.run(args, capture_output=True, text=True, timeout=120, env={"TERM": "dumb", "PATH": ""})
    assert out.returncode == 1 and out.stdout == ""
    if debug:
        assert "Traceback" in out.stderr and "CliError" in out.stderr
    else:
        assert out.stderr.startswith("error: scenario file nope.yaml does not exist")
        assert len(out.stderr.strip().splitlines()) == 2
