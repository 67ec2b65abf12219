"""A scenario from the command line: a shipped name or a YAML file, then flags and ``--set`` overrides.

Every way this can go wrong is a :class:`~skylane.cli.errors.CliError` of one or two lines naming the file
(and line, for YAML syntax), the field (with the nearest field name for a misspelling) and the fix. Field
checks and validation are :mod:`skylane.schemas.overrides`' (one owner for scenario overrides).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

from skylane.schemas import ScenarioConfig, scenarios
from skylane.schemas.overrides import OverrideError, apply, merge, parse_sets

from .errors import CliError

_SUFFIXES = (".yaml", ".yml", ".json")


def _looks_like_path(arg: str) -> bool:
    return arg.endswith(_SUFFIXES) or "/" in arg or Path(arg).exists()


def read_yaml_mapping(path: Path) -> dict[str, Any]:
    """The mapping a YAML (or JSON) file holds; CliError naming the file (and line) otherwise."""
    if not path.is_file():
        raise CliError(
            f"scenario file {path} does not exist\n"
            f"  give a YAML file or a shipped scenario ({', '.join(scenarios.names())}; skylane scenarios)"
        )
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise CliError(f"{where}: not valid YAML: {problem}\n  fix the syntax at that line and column") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CliError(f"scenario file {path} cannot be read: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise CliError(
            f"{path}: a scenario file holds a mapping of fields (name: ..., n_uavs: ...), not a {type(data).__name__}"
        )
    return data


def base_scenario(name_or_path: str) -> tuple[dict[str, Any], str]:
    """(the scenario's fields, where they came from) for a shipped name or a file."""
    if _looks_like_path(name_or_path):
        return read_yaml_mapping(Path(name_or_path)), name_or_path
    known = scenarios.names()
    if name_or_path not in known:
        near = difflib.get_close_matches(name_or_path, known, n=1)
        hint = f"did you mean '{near[0]}'? " if near else ""
        raise CliError(
            f"no shipped scenario {name_or_path!r}; {hint}known: {', '.join(known)}\n"
            "  (or give the path of a YAML file)"
        )
    return scenarios.load(name_or_path).model_dump(mode="json"), f"scenario {name_or_path!r}"


def load_scenario(
    name_or_path: str, overrides: Mapping[str, Any] | None = None, sets: Iterable[str] = ()
) -> ScenarioConfig:
    """The scenario ``name_or_path`` with ``overrides`` (flat CLI flags; ``None`` values are left out) and the
    ``--set KEY=VALUE`` expressions ``sets`` merged in, in that order."""
    data, source = base_scenario(name_or_path)
    try:
        sc = apply(ScenarioConfig, {}, data, source=source)
        flags = {k: v for k, v in (overrides or {}).items() if v is not None}
        over = merge(flags, parse_sets(sets))
        return apply(ScenarioConfig, sc, over, source="command line") if over else sc
    except OverrideError as exc:
        raise CliError(str(exc)) from None
