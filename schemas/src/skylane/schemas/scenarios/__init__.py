"""Shipped scenarios (YAML files beside this module), loadable by name."""

from __future__ import annotations

from pathlib import Path

from ..scenario import ScenarioConfig

DIR = Path(__file__).resolve().parent


def names() -> list[str]:
    return sorted(p.stem for p in DIR.glob("*.yaml"))


def load(name: str) -> ScenarioConfig:
    """The shipped scenario ``name``; ``KeyError`` listing the known names if there is none."""
    path = DIR / f"{name}.yaml"
    if not path.is_file():
        raise KeyError(f"no shipped scenario {name!r}; known: {', '.join(names())}")
    return ScenarioConfig.from_yaml(path)
