"""What the real-model end-to-end tests share: the llama-server they talk to (skipped where it cannot run),
the short lockstep LLM scenario (M = 3, both tiers on the model) and one episode on the in-process stack."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from skylane.cognition import llama_server
from skylane.schemas import EpisodeStart, ScenarioConfig, scenarios


def serve(tmp_path_factory, **kwargs) -> Iterator[llama_server.LlamaServer]:
    """A running llama-server (``kwargs``: LlamaServer's, e.g. ``slots``) for a module fixture to yield from;
    the test is skipped, with the reason, where its binary or model is missing."""
    missing = llama_server.available()
    if missing:
        pytest.skip(missing)
    with llama_server.LlamaServer(log_path=tmp_path_factory.mktemp("llama") / "server.log", **kwargs) as srv:
        yield srv


def llm_scenario(llm: dict, name: str) -> ScenarioConfig:
    """The default scenario, 3 UAVs for 1 s (20 ticks: LLM ticks 0 and 10 per UAV, HAPS tick 0), both tiers on
    ``llm`` (an LlmConfig dump). Lockstep waits for the model: generous deadlines, so a loaded 2-core machine
    (~4 s per constrained answer when idle) slows the test down instead of turning answers into fallbacks."""
    base = scenarios.load("default")
    return base.model_validate(
        {
            **base.model_dump(),
            "name": name,
            "n_uavs": 3,
            "duration_s": 1.0,
            "agents": {
                **base.agents.model_dump(),
                "edge": llm,
                "llm_period_ticks": 10,
                "memory_fresh": True,
                "llm_decision_deadline_s": 600.0,
                "decision_deadline_s": 120.0,
            },
            "haps": {**base.haps.model_dump(), "llm": llm, "period_ticks": 20, "decision_deadline_s": 600.0},
        }
    )


def run_episode(sc: ScenarioConfig, ep: str, tmp: Path, on_bus: Callable | None = None):
    """Fly ``sc`` as episode ``ep`` over the bus of a fresh in-process stack (the memory-store's SQLite file in
    ``tmp``); ``on_bus(bus)`` runs before the episode starts (e.g. to subscribe to its events)."""
    from skylane.cli.episodes import run_over_bus
    from skylane.lab.stack import InProcessStack

    overrides = {"memory-store": {"db_path": str(tmp / f"{ep}.sqlite3")}}
    with InProcessStack(settings_overrides=overrides) as stack:
        if on_bus is not None:
            on_bus(stack.bus)
        return run_over_bus(stack.bus, EpisodeStart(episode_id=ep, scenario=sc, runs_dir=str(tmp)), False)
