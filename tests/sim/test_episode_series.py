"""A short in-process episode: the per-UAV series is written when asked for (rows, columns, agreement with the
episode's own metrics), not otherwise; the new metrics are in metrics.json and ticks.csv."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from skylane.cli.episodes import run_over_bus
from skylane.lab.stack import InProcessStack
from skylane.schemas import EpisodeStart, EpisodeState, ScenarioConfig, scenarios
from skylane.sim.metrics import SERIES_COLUMNS, TICK_COLUMNS

M, SECONDS = 4, 3.0


def _scenario(record: bool) -> ScenarioConfig:
    data = scenarios.load("paper-m5").model_dump()
    data.update(n_uavs=M, duration_s=SECONDS, seed=3)
    data["sim"]["record_uav_series"] = record
    data["agents"]["memory_fresh"] = True
    return ScenarioConfig.model_validate(data)


@pytest.fixture(scope="module")
def episodes(tmp_path_factory) -> Path:
    runs = tmp_path_factory.mktemp("runs")
    db = runs / "memory.sqlite"
    with InProcessStack(settings_overrides={"memory-store": {"db_path": str(db)}}) as st:
        for ep, record in (("with-series", True), ("without-series", False)):
            start = EpisodeStart(episode_id=ep, scenario=_scenario(record), runs_dir=str(runs))
            res = run_over_bus(st.bus, start, progress=False)
            assert res.state is EpisodeState.completed, res.reason
    return runs


def test_the_series_has_one_row_per_uav_per_tick_with_the_documented_columns(episodes: Path) -> None:
    sc = _scenario(True)
    assert sc.sim.traffic.value == "mixed"
    with (episodes / "with-series" / "uav_series.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == SERIES_COLUMNS
    assert len(rows) == (sc.n_ticks + 1) * M  # ticks 0 … K: the state before each tick and after the last
    ticks = np.array([int(r["tick"]) for r in rows]).reshape(-1, M)
    np.testing.assert_array_equal(ticks, np.repeat(np.arange(sc.n_ticks + 1)[:, None], M, axis=1))
    np.testing.assert_array_equal([int(r["uav"]) for r in rows[:M]], np.arange(M))
    xyz = np.array([[float(r[c]) for c in ("x_m", "y_m", "z_m")] for r in rows]).reshape(-1, M, 3)
    scen = json.loads((episodes / "with-series" / "scenario.json").read_text())
    assert scen["sim"]["record_uav_series"] is True
    # tick 0 is the spawn: each UAV's distance to target is its mission length there, and it shrinks as it flies
    dist = np.array([float(r["distance_to_target_m"]) for r in rows]).reshape(-1, M)
    assert np.all(dist[-1] < dist[0]) and np.all(dist[0] > 300.0)
    speed = np.linalg.norm(np.diff(xyz, axis=0), axis=2) / sc.sim.tick_s
    assert speed.max() < 20.0  # physical motion, not jumps
    for r in rows:
        float(r["roll_rad"]), float(r["p_radps"]), float(r["rate_mbps"])  # every field is a number
        assert r["serving_node"] == "" or int(r["serving_node"]) >= -1
    # the series' rate column is what the metrics average (ticks 1 … K are the states completing ticks 0 … K−1)
    rate = np.array([float(r["rate_mbps"]) for r in rows]).reshape(-1, M)
    metrics = json.loads((episodes / "with-series" / "metrics.json").read_text())
    assert metrics["avg_data_rate_mbps"] == pytest.approx(rate[1:].mean(), rel=1e-6)


def test_no_series_unless_asked_and_the_same_episode_otherwise(episodes: Path) -> None:
    assert not (episodes / "without-series" / "uav_series.csv").exists()
    a = json.loads((episodes / "with-series" / "metrics.json").read_text())
    b = json.loads((episodes / "without-series" / "metrics.json").read_text())
    volatile = {"wall_time_s", "setup_s", "real_time_factor", "latency_s", "events"}
    assert {k: v for k, v in a.items() if k not in volatile} == {k: v for k, v in b.items() if k not in volatile}


def test_new_metrics_are_in_metrics_json_and_ticks_csv(episodes: Path) -> None:
    metrics = json.loads((episodes / "without-series" / "metrics.json").read_text())
    for key in (
        "vertical_handover_probability",
        "all_handover_probability",
        "aggregate_rate_gbps",
        "close_encounters",
        "close_encounter_rate",
        "close_pair_ticks",
    ):
        assert key in metrics
    assert metrics["aggregate_rate_gbps"] == pytest.approx(metrics["avg_data_rate_mbps"] * M / 1e3, rel=1e-9)
    with (episodes / "without-series" / "ticks.csv").open() as fh:
        header = next(csv.reader(fh))
    assert tuple(header) == TICK_COLUMNS
