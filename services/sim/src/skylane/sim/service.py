"""The sim service process: settings and bus wiring around the library."""

from __future__ import annotations

from pydantic_settings import SettingsConfigDict

from skylane.runtime import Service, ServiceSettings, run_service


class SimSettings(ServiceSettings):
    model_config = SettingsConfigDict(env_prefix="SKYLANE_SIM_", extra="forbid", env_nested_delimiter="__")


class SimService(Service):
    name = "sim"


def main(argv: list[str] | None = None) -> int:
    return run_service(SimService, SimSettings, argv)
