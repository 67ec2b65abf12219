"""The uav-agent service process: settings and bus wiring around the library."""

from __future__ import annotations

from pydantic_settings import SettingsConfigDict

from skylane.runtime import Service, ServiceSettings, run_service


class UavAgentSettings(ServiceSettings):
    model_config = SettingsConfigDict(env_prefix="SKYLANE_UAV_AGENT_", extra="forbid", env_nested_delimiter="__")


class UavAgentService(Service):
    name = "uav-agent"


def main(argv: list[str] | None = None) -> int:
    return run_service(UavAgentService, UavAgentSettings, argv)
