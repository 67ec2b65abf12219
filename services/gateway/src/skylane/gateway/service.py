"""The gateway service process: settings and bus wiring around the library."""

from __future__ import annotations

from pydantic_settings import SettingsConfigDict

from skylane.runtime import Service, ServiceSettings, run_service


class GatewaySettings(ServiceSettings):
    model_config = SettingsConfigDict(env_prefix="SKYLANE_GATEWAY_", extra="forbid", env_nested_delimiter="__")


class GatewayService(Service):
    name = "gateway"


def main(argv: list[str] | None = None) -> int:
    return run_service(GatewayService, GatewaySettings, argv)
