"""One finished episode of a sweep: the line format of ``results/<experiment>/episodes.jsonl``.

The per-episode log is the source of truth of an experiment (append-only, one JSON line per finished or
failed episode); every CSV, figure and table of a report is derived from it. A record is keyed by
(method, M, seed, scenario hash, code version): the same key is never run twice by a resumed sweep.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from skylane.runtime.version import CodeVersion

from .learning import LearningInfo

EPISODES_FILE = "episodes.jsonl"


def scenario_hash(scenario_json: dict[str, Any]) -> str:
    """A stable hash of a scenario (its JSON dump with sorted keys): 16 hex digits."""
    blob = json.dumps(scenario_json, sort_keys=True, separators=(",", ":")).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


class EpisodeKey(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    method: str
    n_uavs: int = Field(ge=1, description="M.")
    seed: int = Field(description="The scenario seed (missions, fading, noise); shared by every method.")
    scenario_hash: str
    code: str = Field(description="CodeVersion.label of the code that ran the episode.")


class EpisodeRecord(BaseModel):
    """One line of episodes.jsonl."""

    model_config = ConfigDict(extra="forbid")

    experiment: str
    key: EpisodeKey
    seed_index: int = Field(ge=0, description="Index of the seed within its cell (0 … episodes−1).")
    code_version: CodeVersion
    status: Literal["ok", "failed"]
    attempt: int = Field(default=1, ge=1, description="1 = first try; a failed episode is retried once.")
    error: str | None = None
    metrics: dict[str, Any] = Field(default_factory=dict, description="The episode's metrics.json summary.")
    wall_s: float = Field(default=0.0, ge=0, description="Wall time of the episode in its worker, set-up included.")
    artifacts: str | None = Field(default=None, description="Folder of the episode's files, relative to the results.")
    memory: str | None = Field(
        default=None, description="Memory state it started from: 'fresh' or 'warmup:<snapshot sha>' (docs/lab.md)."
    )
    worker: str | None = Field(default=None, description="host:pid of the worker process (diagnostics only).")
    cpu_s: float | None = Field(
        default=None, ge=0, description="CPU time of the worker process (all its threads) during the episode, s."
    )
    first_use_s: float | None = Field(
        default=None,
        ge=0,
        description="Of wall_s, what the worker spent once for all its episodes: starting its stack, the method's "
        "priming episode, loading the memory snapshot (near 0 when done before); None in older records, s.",
    )
    learning: LearningInfo | None = Field(
        default=None,
        description="None: the policy acted from its checkpoint; else how it learned (skylane.lab.learning): within "
        "the episode, or carried across episodes as a serial chain in seed order (its place in the chain).",
    )
    llm: dict[str, dict[str, int | float]] | None = Field(
        default=None,
        description="What the episode's LLM tiers cost, per tier ('uav', 'haps'): outcomes, fallbacks, model_calls, "
        "replayed, prompt/cached/completion tokens, latency_s (skylane.cognition.usage); {} for rule tiers only, "
        "None in records from before it was counted.",
    )


def read_records(results_dir: Path) -> Iterator[EpisodeRecord]:
    """Every record of ``results_dir/episodes.jsonl`` in file order. A last line cut by a kill (no newline,
    not valid JSON) is skipped: it was never acknowledged; any other bad line is an error naming it."""
    path = Path(results_dir) / EPISODES_FILE
    if not path.exists():
        return
    lines = path.read_text().split("\n")
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            yield EpisodeRecord.model_validate_json(line)
        except ValueError as exc:
            if i == len(lines):  # the unterminated tail of an interrupted write
                return
            raise ValueError(f"{path}:{i}: not an episode record ({str(exc).splitlines()[0]})") from None


def append_record(results_dir: Path, rec: EpisodeRecord) -> None:
    """Append one record as one line, flushed and fsynced before returning (the acknowledgement)."""
    import os

    path = Path(results_dir) / EPISODES_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(rec.model_dump_json() + "\n")
        fh.flush()
        os.fsync(fh.fileno())
