"""Episode control and status."""

from __future__ import annotations

from enum import Enum

from pydantic import Field

from .base import EpisodeMessage, Message, TickMessage
from .scenario import ScenarioConfig


class EpisodeState(str, Enum):
    queued = "queued"
    running = "running"
    completed = "completed"
    failed = "failed"
    stopped = "stopped"
    interrupted = "interrupted"


class EpisodeStart(EpisodeMessage):
    scenario: ScenarioConfig
    runs_dir: str = Field(
        default="runs",
        description="Artifacts go to <runs_dir>/<episode_id>/ for a runner driven in process; a sim service writes "
        "to its own settings' runs_dir and ignores this (no file-system path from the bus) unless its "
        "runs_dir_from_request is set (the in-process stack).",
    )


class EpisodeStop(EpisodeMessage):
    reason: str = "stopped by request"


class EpisodeStatus(EpisodeMessage):
    state: EpisodeState
    tick: int = Field(default=0, ge=0)
    total_ticks: int = Field(default=0, ge=0)
    reason: str = ""
    metrics: dict = Field(default_factory=dict, description="Live metrics so far (final ones when finished).")
    events: list[str] = Field(default_factory=list, description="Notable events (host lost, reassignment, ...).")
    degraded: bool = Field(
        default=False,
        description="The episode ran (or is running) without part of its stack: see degraded_reasons. Set by the "
        "sim from counted causes (docs/reliability.md); the same pair is in metrics.json.",
    )
    degraded_reasons: list[str] = Field(
        default_factory=list,
        max_length=50,
        description="One line per cause, naming what was missing and what stood in for it (host lost with its "
        "UAVs, UAVs on the sim's hold-position fallback, HAPS directives missing, memory calls that failed, an "
        "LLM fallback share above agents.max_fallback_share).",
    )


class EpisodeAck(Message):
    episode_id: str
    accepted: bool
    detail: str = ""


class TickRequest(TickMessage):
    """A request whose only content is (episode, tick), e.g. 'give me the HAPS meta-observation for k'."""


class EpisodeQuery(EpisodeMessage):
    """Ask the sim for the current EpisodeStatus of one episode (keys.ctl('status'))."""
