"""Loading a service's settings: defaults < YAML file < environment variables."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TypeVar

import yaml
from pydantic import ValidationError
from pydantic_settings import BaseSettings

S = TypeVar("S", bound=BaseSettings)


class ConfigError(SystemExit):
    """Settings that cannot start a service; the message says what to set."""


def load_settings(cls: type[S], path: str | Path | None = None) -> S:
    """Build ``cls`` from the YAML file at ``path`` (or ``$SKYLANE_CONFIG``) overlaid by environment variables.

    Environment variables win over the file, the file over the defaults. Invalid values stop the
    service at start with a message naming the field.
    """
    path = path or os.environ.get("SKYLANE_CONFIG")
    data: dict = {}
    if path:
        p = Path(path)
        if not p.exists():
            raise ConfigError(f"config file {p} does not exist")
        data = yaml.safe_load(p.read_text()) or {}
        if not isinstance(data, dict):
            raise ConfigError(f"config file {p} must hold a mapping, not {type(data).__name__}")
    try:
        from_env = cls()  # environment (and defaults) only
        env_set = from_env.model_fields_set
        merged = {**data, **{k: getattr(from_env, k) for k in env_set}}
        return cls.model_validate(merged) if merged else from_env
    except ValidationError as err:
        lines = [f"  {'.'.join(map(str, e['loc']))}: {e['msg']}" for e in err.errors()]
        raise ConfigError(f"invalid settings for {cls.__name__}:\n" + "\n".join(lines)) from None
