"""Scenario overrides: nested merges (methods, experiments, the env) and ``--set key=value`` expressions.

One owner for "change these fields of a scenario": the CLI's ``--set``, a lab method's overrides and an
RL environment's ``overrides`` all go through :func:`merge` and :func:`apply`, so their errors read alike
(the field's dotted path, what was wrong, and the nearest valid field name for a misspelling).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError


class OverrideError(ValueError):
    """An override that names no field, or gives a field a value it cannot take. The message is one or two
    lines meant for a person: the dotted field path, the problem, and a fix."""


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` merged in, nested mappings key by key ({'agents': {'memory': False}} keeps the
    rest of ``agents``); other values (lists included) replace. Neither input is modified."""
    out = dict(base)
    for k, v in over.items():
        cur = out.get(k)
        out[k] = merge(cur, v) if isinstance(v, Mapping) and isinstance(cur, Mapping) else v
    return out


def parse_set(expr: str) -> dict[str, Any]:
    """``"agents.edge.backend=ollama"`` → ``{"agents": {"edge": {"backend": "ollama"}}}``. The value is read
    as YAML (``3`` → int, ``false`` → bool, ``[1, 2]`` → list, ``null`` → None); quote it to keep a string."""
    path, sep, raw = expr.partition("=")
    path = path.strip()
    if not sep or not path or any(not p for p in path.split(".")):
        raise OverrideError(f"--set takes KEY=VALUE with a dotted key (e.g. agents.memory=false), got {expr!r}")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as exc:
        raise OverrideError(f"--set {path}: the value {raw!r} is not valid YAML ({exc.__class__.__name__})") from None
    out: dict[str, Any] = {}
    node = out
    parts = path.split(".")
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = value
    return out


def parse_sets(exprs: Iterable[str]) -> dict[str, Any]:
    """Several ``--set`` expressions merged in order (a later one wins)."""
    out: dict[str, Any] = {}
    for e in exprs:
        out = merge(out, parse_set(e))
    return out


def check_fields(model: type[BaseModel], over: Mapping[str, Any], prefix: str = "") -> None:
    """Raise :class:`OverrideError` for the first key of ``over`` that is not a field of ``model`` (nested),
    suggesting the nearest field name."""
    fields = model.model_fields
    for k, v in over.items():
        where = f"{prefix}{k}"
        if k not in fields:
            near = difflib.get_close_matches(str(k), list(fields), n=1)
            hint = f"; did you mean '{prefix}{near[0]}'?" if near else f"; fields here: {', '.join(fields)}"
            raise OverrideError(f"unknown field '{where}'{hint}")
        sub = _model_of(fields[k].annotation)
        if sub is not None and isinstance(v, Mapping):
            check_fields(sub, v, f"{where}.")


def _model_of(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()) or ():
        m = _model_of(arg)
        if m is not None:
            return m
    return None


def apply(
    model: type[BaseModel], base: BaseModel | Mapping[str, Any], over: Mapping[str, Any], source: str = ""
) -> Any:
    """``model`` validated from ``base`` with ``over`` merged in. Unknown fields and invalid values raise
    :class:`OverrideError` naming the dotted field (after ``source: `` when given, e.g. the file the
    overrides came from); ``base`` itself is not changed."""
    try:
        check_fields(model, over)
    except OverrideError as exc:
        raise OverrideError(f"{source}: {exc}" if source else str(exc)) from None
    data = base.model_dump() if isinstance(base, BaseModel) else dict(base)
    try:
        return model.model_validate(merge(data, over))
    except ValidationError as exc:
        raise OverrideError(describe(exc, source)) from None


def describe(exc: ValidationError, source: str = "") -> str:
    """A pydantic error as at most two lines: ``[source: ]field.path: message (got value)``, plus a count of
    further errors."""
    errs = exc.errors()
    first = errs[0]
    loc = ".".join(str(p) for p in first["loc"])
    got = first.get("input")
    msg = first["msg"]
    if first["type"] == "value_error":  # a validator's own sentence: without pydantic's "Value error, " prefix
        msg = msg.removeprefix("Value error, ")
    shown = "" if isinstance(got, Mapping | list) or not loc else f" (got {got!r})"
    head = "".join(f"{part}: " for part in (source, loc) if part)
    more = f"\n  and {len(errs) - 1} more error(s)" if len(errs) > 1 else ""
    return f"{head}{msg}{shown}{more}"
