"""Hand-built sweep results for the report's tests: ok episode records with given metrics, written as a
results folder's episodes.jsonl."""

from __future__ import annotations

from pathlib import Path

from skylane.lab.records import EPISODES_FILE, EpisodeKey, EpisodeRecord
from skylane.runtime.version import CodeVersion

CODE = CodeVersion(version="0.1.0", commit="c" * 40, dirty=False)


def write_results(d: Path, episodes: dict[tuple[str, int, int], dict]) -> Path:
    """``d``/episodes.jsonl with one ok record per (method, M, seed) → its metrics; returns ``d``."""
    d.mkdir(parents=True, exist_ok=True)
    lines = [
        EpisodeRecord(
            experiment="hand",
            key=EpisodeKey(method=method, n_uavs=m, seed=seed, scenario_hash="0" * 16, code=CODE.label),
            seed_index=seed,
            code_version=CODE,
            status="ok",
            metrics=met,
        ).model_dump_json()
        + "\n"
        for (method, m, seed), met in episodes.items()
    ]
    (d / EPISODES_FILE).write_text("".join(lines))
    return d
