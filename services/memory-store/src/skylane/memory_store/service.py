"""The memory-store service process: settings and bus wiring around the library."""

from __future__ import annotations

from pydantic_settings import SettingsConfigDict

from skylane.runtime import Service, ServiceSettings, run_service


class MemoryStoreSettings(ServiceSettings):
    model_config = SettingsConfigDict(env_prefix="SKYLANE_MEMORY_STORE_", extra="forbid", env_nested_delimiter="__")


class MemoryStoreService(Service):
    name = "memory-store"


def main(argv: list[str] | None = None) -> int:
    return run_service(MemoryStoreService, MemoryStoreSettings, argv)
