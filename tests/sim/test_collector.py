"""While an episode holds the collector, no full (generation-2) pass runs; young cycles are still freed."""

from __future__ import annotations

import gc
import threading
import weakref

import pytest

from skylane.sim import collector


class _Node:
    def __init__(self) -> None:
        self.other: _Node | None = None


def _cycles(n: int) -> weakref.ref:
    """n reference cycles dropped at once; a weak reference to the last one's first node."""
    last = None
    for _ in range(n):
        a, b = _Node(), _Node()
        a.other, b.other = b, a
        last = a
    return weakref.ref(last)


def _full_passes(work) -> int:
    passes = []

    def on_gc(phase: str, info: dict) -> None:
        if phase == "start" and info["generation"] == 2:
            passes.append(1)

    gc.callbacks.append(on_gc)
    try:
        work()
    finally:
        gc.callbacks.remove(on_gc)
    return len(passes)


def test_no_full_pass_while_held_and_thresholds_restored_after() -> None:
    before = gc.get_threshold()
    keep: list[list[_Node]] = []

    def churn() -> None:  # survivors (promoted) and garbage cycles, far past the default gen-2 trigger
        for _ in range(60):
            keep.append([_Node() for _ in range(2000)])
            _cycles(2000)

    assert _full_passes(churn) > 0  # the workload does trigger full passes when not held
    keep.clear()
    gc.collect()
    with collector.Held():
        assert gc.get_threshold()[2] == collector.HELD_THRESHOLD
        assert _full_passes(churn) == 0
        ref = _cycles(10)
        for _ in range(3):
            gc.collect(1)  # the young generations still collect: a dropped cycle is freed
        assert ref() is None
    assert gc.get_threshold() == before and collector.holders() == 0
    keep.clear()


def test_holds_nest_across_threads() -> None:
    before = gc.get_threshold()
    entered, leave = threading.Event(), threading.Event()

    def episode() -> None:
        with collector.Held():
            entered.set()
            leave.wait(5)

    t = threading.Thread(target=episode)
    t.start()
    assert entered.wait(5)
    with collector.Held():
        assert collector.holders() == 2
    assert collector.holders() == 1 and gc.get_threshold()[2] == collector.HELD_THRESHOLD  # the other still runs
    leave.set()
    t.join(5)
    assert collector.holders() == 0 and gc.get_threshold() == before


def test_release_without_hold_is_an_error() -> None:
    with pytest.raises(RuntimeError, match="without a matching hold"):
        collector.release()
