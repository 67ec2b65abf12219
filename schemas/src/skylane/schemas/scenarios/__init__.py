"""Shipped scenarios (YAML files beside this module), loadable by name."""

from __future__ import annotations

import re
from pathlib import Path

from ..scenario import ScenarioConfig

DIR = Path(__file__).resolve().parent
#: A scenario name: what a shipped (or configured) scenario file may be called, never a path.
NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}$")


def names() -> list[str]:
    return sorted(p.stem for p in DIR.glob("*.yaml"))


def path_of(name: str, directory: Path = DIR) -> Path | None:
    """``<directory>/<name>.yaml`` if ``name`` is a scenario name (no path: see ``NAME_RE``) and the file exists."""
    if not NAME_RE.match(name) or ".." in name:
        return None
    path = directory / f"{name}.yaml"
    return path if path.is_file() else None


def load(name: str) -> ScenarioConfig:
    """The shipped scenario ``name``; ``KeyError`` listing the known names if there is none (a name is never a
    path: ``../x`` or ``/etc/x`` names no scenario)."""
    path = path_of(name)
    if path is None:
        raise KeyError(f"no shipped scenario {name!r}; known: {', '.join(names())}")
    return ScenarioConfig.from_yaml(path)
