"""The meshed-router tests: two network namespaces made by the test (tests/mesh/netns.py)."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from netns import Sites, unavailable_reason


@pytest.fixture
def sites(tmp_path: Path) -> Iterator[Sites]:
    """The two namespaces and their link (skipped, with the reason, where they cannot be made)."""
    reason = unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    with Sites(tmp_path / "logs") as s:
        yield s
