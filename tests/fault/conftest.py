"""Fixtures of the fault suite: part of the stack in this process on the test router, the rest as processes."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from skylane.bus import Bus
from skylane.lab.stack import InProcessStack

sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture
def tiers(router: Bus, tmp_path: Path) -> Iterator[InProcessStack]:
    """channel, haps-meta and the sim in this process on the router's session (the agent hosts are the
    tests' own); the sim's runs go to tmp_path/runs, its hosts get 3 s to accept their UAVs."""
    stack = InProcessStack(
        services=("channel", "haps-meta", "sim"),
        bus=router,
        settings_overrides={"sim": {"runs_dir": tmp_path / "runs", "assign_timeout_s": 3.0}},
    )
    stack.start()
    try:
        yield stack
    finally:
        stack.stop()


@pytest.fixture
def parts(router: Bus, tmp_path: Path):
    """``parts(services, **settings_by_service)``: in-process services on the router's session, stopped at
    teardown (last started first)."""
    stacks: list[InProcessStack] = []

    def start(services: tuple[str, ...], **overrides: dict) -> InProcessStack:
        stack = InProcessStack(services=services, bus=router, settings_overrides=overrides)
        stack.start()
        stacks.append(stack)
        return stack

    try:
        yield start
    finally:
        for s in reversed(stacks):
            s.stop()
