"""Local launcher: each service as its own process on loopback (the twin of compose.yaml)."""

from .local import (
    EPISODE_SERVICES,
    SERVICES,
    Child,
    Launcher,
    RestartPolicy,
    module_of,
    run_until_signal,
    stop_process,
)

__all__ = [
    "EPISODE_SERVICES",
    "SERVICES",
    "Child",
    "Launcher",
    "RestartPolicy",
    "module_of",
    "run_until_signal",
    "stop_process",
]
