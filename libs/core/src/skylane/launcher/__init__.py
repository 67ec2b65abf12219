"""Local launcher: each service as its own process on loopback (the twin of compose.yaml)."""

from .local import SERVICES, Child, Launcher, module_of, run_until_signal, stop_process

__all__ = ["SERVICES", "Child", "Launcher", "module_of", "run_until_signal", "stop_process"]
