"""Fixtures of the memory-store tests (helpers in memstore_helpers.py, importable by name from here)."""

import sys
from pathlib import Path

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)

from memstore_helpers import client_bus, inproc, port, service_process  # noqa: E402, F401
