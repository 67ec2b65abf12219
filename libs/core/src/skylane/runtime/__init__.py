"""The shared service lifecycle: settings, logs, liveliness, health, clean stop."""

from .config import ConfigError, load_settings
from .logs import configure_logging
from .service import VERSION, Service, ServiceSettings, default_instance, episode_scoped, run_service

__all__ = [
    "VERSION",
    "ConfigError",
    "Service",
    "ServiceSettings",
    "configure_logging",
    "default_instance",
    "episode_scoped",
    "load_settings",
    "run_service",
]
