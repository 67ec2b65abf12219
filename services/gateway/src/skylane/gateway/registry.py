"""The episode registry: one SQLite table that survives gateway restarts.

Rows move queued → running → completed / failed / stopped. A gateway that starts and finds rows still
queued or running cannot know whether they went on without it; :meth:`EpisodeRegistry.unfinished`
hands them to the gateway, which asks the sim and marks the ones nobody runs any more ``interrupted``.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from pathlib import Path

from pydantic import BaseModel, Field

from skylane.schemas import EpisodeState, ScenarioConfig

FINAL = frozenset({EpisodeState.completed, EpisodeState.failed, EpisodeState.stopped, EpisodeState.interrupted})
ACTIVE = frozenset({EpisodeState.queued, EpisodeState.running})

_SCHEMA = """
CREATE TABLE IF NOT EXISTS episodes (
    id TEXT PRIMARY KEY,
    scenario_name TEXT NOT NULL,
    scenario_json TEXT NOT NULL,
    state TEXT NOT NULL,
    reason TEXT NOT NULL DEFAULT '',
    tick INTEGER NOT NULL DEFAULT 0,
    total_ticks INTEGER NOT NULL DEFAULT 0,
    metrics_json TEXT NOT NULL DEFAULT '{}',
    events_json TEXT NOT NULL DEFAULT '[]',
    runs_dir TEXT NOT NULL,
    created_at REAL NOT NULL,
    updated_at REAL NOT NULL,
    finished_at REAL
);
CREATE INDEX IF NOT EXISTS episodes_state ON episodes(state);
"""


class EpisodeRecord(BaseModel):
    """One episode as the API reports it."""

    id: str
    scenario_name: str
    state: EpisodeState
    reason: str = ""
    tick: int = 0
    total_ticks: int = 0
    progress: float = Field(default=0.0, description="tick / total_ticks, 0..1.")
    metrics: dict = Field(default_factory=dict, description="Live metrics so far; the final ones when finished.")
    events: list[str] = Field(default_factory=list)
    runs_dir: str
    created_at: float = Field(description="Unix time, seconds.")
    updated_at: float
    finished_at: float | None = None

    @property
    def finished(self) -> bool:
        return self.state in FINAL


class EpisodeRegistry:
    """Thread-safe access to the ``episodes`` table at ``path`` (``:memory:`` for a throwaway one)."""

    def __init__(self, path: str | Path) -> None:
        if str(path) != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(str(path), check_same_thread=False, isolation_level=None)
        self._db.row_factory = sqlite3.Row
        self._lock = threading.Lock()
        with self._lock:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.executescript(_SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def create(self, episode_id: str, scenario: ScenarioConfig, runs_dir: str) -> EpisodeRecord:
        now = time.time()
        with self._lock:
            try:
                self._db.execute(
                    "INSERT INTO episodes (id, scenario_name, scenario_json, state, total_ticks, runs_dir,"
                    " created_at, updated_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        episode_id,
                        scenario.name,
                        scenario.model_dump_json(),
                        EpisodeState.queued.value,
                        scenario.n_ticks,
                        runs_dir,
                        now,
                        now,
                    ),
                )
            except sqlite3.IntegrityError:
                raise KeyError(f"episode {episode_id!r} already exists") from None
        rec = self.get(episode_id)
        assert rec is not None
        return rec

    def update(
        self,
        episode_id: str,
        state: EpisodeState,
        *,
        reason: str | None = None,
        tick: int | None = None,
        total_ticks: int | None = None,
        metrics: dict | None = None,
        events: list[str] | None = None,
    ) -> None:
        """Record a new state; a row already in a final state keeps it (late messages change nothing but the
        metrics of that same final state)."""
        now = time.time()
        sets, args = ["state = ?", "updated_at = ?"], [state.value, now]
        for col, val in (("reason", reason), ("tick", tick), ("total_ticks", total_ticks)):
            if val is not None:
                sets.append(f"{col} = ?")
                args.append(val)
        if metrics is not None:
            sets.append("metrics_json = ?")
            args.append(json.dumps(metrics, default=str))
        if events is not None:
            sets.append("events_json = ?")
            args.append(json.dumps(events[-200:]))
        if state in FINAL:
            sets.append("finished_at = COALESCE(finished_at, ?)")
            args.append(now)
        final = ",".join(f"'{s.value}'" for s in FINAL)
        # A final row keeps its state; the same final state may still bring its metrics (a sim that reported
        # "stopped" at once and its full final status when the tick in progress had ended).
        with self._lock:
            self._db.execute(
                f"UPDATE episodes SET {', '.join(sets)} WHERE id = ? AND (state NOT IN ({final}) OR state = ?)",
                (*args, episode_id, state.value if state in FINAL else ""),
            )

    def get(self, episode_id: str) -> EpisodeRecord | None:
        with self._lock:
            row = self._db.execute("SELECT * FROM episodes WHERE id = ?", (episode_id,)).fetchone()
        return _record(row) if row else None

    def scenario(self, episode_id: str) -> ScenarioConfig | None:
        with self._lock:
            row = self._db.execute("SELECT scenario_json FROM episodes WHERE id = ?", (episode_id,)).fetchone()
        return ScenarioConfig.model_validate_json(row[0]) if row else None

    def list(self, state: EpisodeState | None = None, limit: int = 100, offset: int = 0) -> list[EpisodeRecord]:
        q, args = "SELECT * FROM episodes", []
        if state is not None:
            q += " WHERE state = ?"
            args.append(state.value)
        q += " ORDER BY created_at DESC, id LIMIT ? OFFSET ?"
        with self._lock:
            rows = self._db.execute(q, (*args, limit, offset)).fetchall()
        return [_record(r) for r in rows]

    def unfinished(self) -> list[EpisodeRecord]:
        with self._lock:
            rows = self._db.execute("SELECT * FROM episodes WHERE state IN ('queued', 'running')").fetchall()
        return [_record(r) for r in rows]

    def count_active(self) -> int:
        with self._lock:
            return self._db.execute("SELECT COUNT(*) FROM episodes WHERE state IN ('queued', 'running')").fetchone()[0]


def _record(row: sqlite3.Row) -> EpisodeRecord:
    total = row["total_ticks"]
    return EpisodeRecord(
        id=row["id"],
        scenario_name=row["scenario_name"],
        state=EpisodeState(row["state"]),
        reason=row["reason"],
        tick=row["tick"],
        total_ticks=total,
        progress=min(1.0, row["tick"] / total) if total else 0.0,
        metrics=json.loads(row["metrics_json"]),
        events=json.loads(row["events_json"]),
        runs_dir=row["runs_dir"],
        created_at=row["created_at"],
        updated_at=row["updated_at"],
        finished_at=row["finished_at"],
    )
