"""The haps-meta service process: settings and bus wiring around the library."""

from __future__ import annotations

from pydantic_settings import SettingsConfigDict

from skylane.runtime import Service, ServiceSettings, run_service


class HapsMetaSettings(ServiceSettings):
    model_config = SettingsConfigDict(env_prefix="SKYLANE_HAPS_META_", extra="forbid", env_nested_delimiter="__")


class HapsMetaService(Service):
    name = "haps-meta"


def main(argv: list[str] | None = None) -> int:
    return run_service(HapsMetaService, HapsMetaSettings, argv)
