"""The package layout's rules: services never import each other; the core never imports the lab; the lab
plugs its commands into the core CLI."""

from __future__ import annotations

import ast
from pathlib import Path

from typer.testing import CliRunner

ROOT = Path(__file__).resolve().parents[2]
SERVICES = {d.name.replace("-", "_"): d for d in (ROOT / "services").iterdir() if (d / "src").is_dir()}


def _imported_modules(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
    return out


def _offenders(src: Path, forbidden: set[str]) -> list[str]:
    bad = []
    for f in sorted(src.rglob("*.py")):
        for line, mod in _imported_modules(f):
            parts = mod.split(".")
            if len(parts) >= 2 and parts[0] == "skylane" and parts[1] in forbidden:
                bad.append(f"{f.relative_to(src)}:{line} imports {mod}")
    return bad


def test_the_scanner_finds_a_cross_import(tmp_path: Path) -> None:
    (tmp_path / "m.py").write_text("import os\nfrom skylane.sim.world import World\nimport skylane.channel\n")
    (tmp_path / "ok.py").write_text("from skylane.schemas import keys\nfrom . import sim\n")
    assert _offenders(tmp_path, {"sim", "channel"}) == [
        "m.py:2 imports skylane.sim.world",
        "m.py:3 imports skylane.channel",
    ]


def test_no_service_imports_another_service() -> None:
    assert len(SERVICES) == 6, sorted(SERVICES)
    bad = []
    for name, d in SERVICES.items():
        bad += [f"services/{d.name}: {b}" for b in _offenders(d / "src", (set(SERVICES) - {name}) | {"lab"})]
    assert not bad, "services import only the contract, libs/core and libs/cognition:\n" + "\n".join(bad)


def test_core_and_cognition_import_no_service_and_no_lab() -> None:
    for lib in ("core", "cognition"):
        bad = _offenders(ROOT / "libs" / lib / "src", set(SERVICES) | {"lab"})
        assert not bad, "\n".join(bad)


def test_lab_commands_are_a_plugin_of_the_core_cli() -> None:
    from skylane.cli import app

    res = CliRunner().invoke(app, ["lab", "--help"])
    assert res.exit_code == 0, res.output
    assert "train" in res.output


def test_the_cli_loads_without_torch() -> None:
    """Every `skylane` command pays the CLI's import; torch (the training commands) is loaded only when used."""
    import subprocess
    import sys

    code = "import sys, skylane.cli; from skylane.cli import app; assert 'torch' not in sys.modules, 'torch'"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    from skylane.cli import app

    res = CliRunner().invoke(app, ["lab", "train", "--help"])
    assert res.exit_code == 0, res.output
    assert "ddqn-joint" in res.output and "envelope-morl" in res.output
