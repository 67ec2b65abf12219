"""Health of a service, answered on skylane/health/<service>/<instance>."""

from __future__ import annotations

from enum import Enum

from pydantic import Field

from .base import Message


class HealthStatus(str, Enum):
    ok = "ok"
    degraded = "degraded"
    stopping = "stopping"


class HealthReport(Message):
    service: str = Field(pattern=r"^[A-Za-z0-9_-]{1,64}$", description="Service name, as in its liveliness key.")
    instance: str = Field(pattern=r"^[A-Za-z0-9_-]{1,64}$", description="Instance id, as in its liveliness key.")
    status: HealthStatus = HealthStatus.ok
    version: str
    uptime_s: float = Field(ge=0)
    pid: int
    messages_in: int = Field(ge=0, description="Messages and queries received and accepted.")
    messages_out: int = Field(ge=0, description="Messages published and replies sent.")
    rejected: int = Field(ge=0, description="Messages dropped because they failed validation.")
    errors: int = Field(ge=0, description="Handler errors (the service kept running).")
    last_error: str | None = None
    detail: dict = Field(default_factory=dict, description="Service-specific counters.")


class HealthQuery(Message):
    """Empty request body for a health query."""
