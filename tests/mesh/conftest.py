"""The meshed-router tests: two network namespaces made by the test (tests/mesh/netns.py)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
