"""Fixtures of the memory-store tests (helpers in memstore_helpers.py)."""

from memstore_helpers import client_bus, port, service_process  # noqa: F401
