"""Gateway settings (environment prefix ``SKYLANE_GATEWAY_``), built once in ``main()`` and passed down."""

from __future__ import annotations

from pathlib import Path

import yaml
from pydantic import Field, field_validator
from pydantic_settings import SettingsConfigDict

from skylane.runtime import ServiceSettings

_PLACEHOLDERS = {"changeme", "change-me", "secret", "token", "password", "xxx"}


class GatewaySettings(ServiceSettings):
    """REST API, limits, registry and Rerun live-view ports of the gateway."""

    model_config = SettingsConfigDict(env_prefix="SKYLANE_GATEWAY_", extra="forbid", env_nested_delimiter="__")

    host: str = Field(default="127.0.0.1", description="Interface the REST API binds (0.0.0.0 in a container).")
    port: int = Field(default=8080, ge=0, le=65535, description="REST API port (0: pick a free one).")
    public_host: str | None = Field(
        default=None, description="Host name put into viewer links (default: host, or 127.0.0.1 for 0.0.0.0)."
    )
    auth_token: str | None = Field(
        default=None,
        min_length=16,
        description="Bearer token for mutating endpoints; generated and logged at start if unset.",
    )
    open_reads: bool = Field(default=True, description="GET endpoints without a token (False: token for reads too).")
    max_uavs: int = Field(default=100, ge=1, description="Largest n_uavs a launched scenario may ask for.")
    max_duration_s: float = Field(default=600.0, gt=0, description="Longest duration_s a scenario may ask for.")
    max_concurrent_episodes: int = Field(default=4, ge=1, description="Queued + running episodes at once.")
    runs_dir: Path = Field(default=Path("runs"), description="Episode artifacts: <runs_dir>/<episode>/.")
    registry_path: Path = Field(default=Path("runs/registry.sqlite3"), description="The SQLite episode registry.")
    record: bool = Field(default=True, description="Record every launched episode to <runs_dir>/<ep>/recording.rrd.")
    rerun_grpc_port: int | None = Field(
        default=9876,
        ge=1,
        le=65535,
        description="First live-view gRPC port; episode slot i serves on rerun_grpc_port + i. None: no live view.",
    )
    rerun_bind_ip: str = Field(default="127.0.0.1", description="Interface the live-view gRPC servers bind.")
    rerun_web_port: int | None = Field(
        default=9090, ge=1, le=65535, description="Rerun web viewer port (static files). None: no web viewer."
    )
    scenario_defaults_file: Path | None = Field(
        default=None,
        description="JSON/YAML file merged over every launched scenario (before the request's overrides), "
        "read at each launch; a missing file is skipped. compose's llm profile writes the ollama backends here.",
    )
    sim_timeout_s: float = Field(default=5.0, gt=0, description="How long to wait for the sim's control plane.")
    max_body_bytes: int = Field(
        default=1 << 20,
        ge=1024,
        description="Largest request body, bytes (default 1 MiB): a larger one gets 413, unread; writes without "
        "the token get 401 before their body is read.",
    )
    scenarios_dir: Path | None = Field(
        default=None,
        description="Directory of scenario files a launch may name (<dir>/<name>.yaml), besides the shipped ones, "
        "which it shadows. None: shipped scenarios only. A name is never a path.",
    )
    reconcile_period_s: float = Field(
        default=1.0,
        ge=0,
        description="Seconds between asking the sims about every running episode (and at once when a sim's token "
        "leaves): an episode no sim knows is marked failed 'sim lost'; a final status is believed once a sim "
        "confirms it. 0: off (the status messages are trusted).",
    )

    @field_validator("auth_token", mode="before")
    @classmethod
    def _empty_is_unset(cls, v: object) -> object:
        return None if isinstance(v, str) and not v.strip() else v

    @field_validator("auth_token")
    @classmethod
    def _no_placeholder(cls, v: str | None) -> str | None:
        if v is not None and v.strip().lower() in _PLACEHOLDERS:
            raise ValueError("auth_token is a placeholder; set SKYLANE_GATEWAY_AUTH_TOKEN to a real secret")
        return v

    def scenario_defaults(self) -> dict:
        """The defaults file's mapping, {} when unset or absent; ValueError when it is not a mapping."""
        path = self.scenario_defaults_file
        if path is None or not path.is_file():
            return {}
        data = yaml.safe_load(path.read_text()) or {}  # JSON is YAML
        if not isinstance(data, dict):
            raise ValueError(f"{path} must hold a mapping of scenario fields")
        return data

    def viewer_host(self) -> str:
        if self.public_host:
            return self.public_host
        return "127.0.0.1" if self.host in ("0.0.0.0", "::") else self.host
