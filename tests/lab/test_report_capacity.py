"""HAPS capacity violations as tick counts per cell (skylane.lab.capacity) on hand-built records."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from skylane.lab import capacity
from skylane.lab.records import EPISODES_FILE, EpisodeKey, EpisodeRecord
from skylane.lab.report import build_report
from skylane.lab.results import ReportError, load_results
from skylane.runtime.version import CodeVersion
from skylane.schemas import ScenarioConfig

CODE = CodeVersion(version="0.1.0", commit="c" * 40, dirty=False)
TICKS = 40


def _ticks_csv(path: Path, flags: list[tuple[int, str, int, int]]) -> None:
    """One row per tick: (haps_violation, haps_action, all_handovers, haps_users)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["tick", "sim_time_s", "haps_users", "haps_violation", "haps_action", "all_handovers"])
        for k, (v, action, ho, users) in enumerate(flags):
            w.writerow([k, k * 0.05, users, v, action, ho])


def _record(method: str, m: int, seed: int, metrics: dict, artifacts: str | None = None) -> EpisodeRecord:
    return EpisodeRecord(
        experiment="synthetic",
        key=EpisodeKey(method=method, n_uavs=m, seed=seed, scenario_hash="0" * 16, code=CODE.label),
        seed_index=seed,
        code_version=CODE,
        status="ok",
        metrics=metrics,
        artifacts=artifacts,
    )


def _results(root: Path) -> Path:
    """proposed at M = 30: 3 episodes of 40 ticks with 4, 0 and 7 violating ticks, each with a ticks.csv;
    no-meta at M = 30: 2 episodes (30 and 40 violating ticks; no ticks.csv) and one record without the share;
    proposed at M = 5: an episode that ended after 25 ticks, 5 of them violating."""
    d = root / "results"
    recs = []
    # per proposed M = 30 episode: its violating ticks as (haps_action, all_handovers, haps_users)
    viol = {
        0: [("", 0, 5), ("", 1, 5), ("offload", 0, 5), ("", 0, 4)],
        1: [],
        2: [("", 0, 5)] * 5 + [("", 2, 5), ("recall", 1, 6)],
    }
    for seed, vs in viol.items():
        art = Path("episodes") / f"p{seed}"
        (d / art).mkdir(parents=True)
        flags = [(1, *v) for v in vs] + [(0, "idle" if k == 0 else "", 0, 3) for k in range(TICKS - len(vs))]
        _ticks_csv(d / art / "ticks.csv", flags)
        (d / art / "scenario.json").write_text(ScenarioConfig(n_uavs=30, seed=seed).model_dump_json())
        pct = 100.0 * len(vs) / TICKS
        recs.append(_record("proposed", 30, seed, {"haps_capacity_violation_pct": pct, "ticks": TICKS}, str(art)))
    recs.append(_record("no-meta", 30, 0, {"haps_capacity_violation_pct": 75.0, "ticks": TICKS}))
    recs.append(_record("no-meta", 30, 1, {"haps_capacity_violation_pct": 100.0, "ticks": TICKS}))
    recs.append(_record("no-meta", 30, 2, {"ticks": TICKS}))  # an older record without the share
    recs.append(_record("proposed", 5, 0, {"haps_capacity_violation_pct": 20.0, "ticks": 25}))
    (d / EPISODES_FILE).write_text("".join(r.model_dump_json() + "\n" for r in recs))
    return d


def _row(rows: list[dict], method: str, m: int) -> dict:
    return next(r for r in rows if r["method"] == method and r["n_uavs"] == m)


def test_violating_ticks_from_the_share_and_the_tick_count():
    rec = _record("proposed", 30, 0, {"haps_capacity_violation_pct": 100.0 * 1693 / 1200, "ticks": 1200})
    assert capacity.violating_ticks(rec) == (1693, 1200)
    assert capacity.violating_ticks(_record("p", 30, 0, {"haps_capacity_violation_pct": 0.0, "ticks": 1200})) == (
        0,
        1200,
    )
    # not a whole number of ticks, no ticks, no share: not counted
    assert capacity.violating_ticks(_record("p", 30, 0, {"haps_capacity_violation_pct": 1.0, "ticks": 1201})) is None
    assert capacity.violating_ticks(_record("p", 30, 0, {"haps_capacity_violation_pct": 1.0})) is None
    assert capacity.violating_ticks(_record("p", 30, 0, {"ticks": 1200})) is None


def test_cell_counts_pool_the_ticks_and_split_them_by_the_tick(tmp_path):
    rows = capacity.cell_rows(load_results(_results(tmp_path)))
    p30 = _row(rows, "proposed", 30)
    assert (p30["episodes"], p30["n_missing"], p30["violating_ticks"], p30["ticks"]) == (3, 0, 11, 120)
    assert float(p30["violating_pct_of_ticks"]) == pytest.approx(100 * 11 / 120)
    assert p30["episodes_with_ticks_csv"] == 3
    assert p30["violating_with_haps_decision"] == 2  # the offload and the recall
    assert p30["violating_with_handover"] == 3  # ticks with all_handovers 1, 2 and 1
    assert p30["violating_at_haps_quota"] == 10  # haps_users 5 or 6 against Q = 5; one tick at 4
    meta = _row(rows, "no-meta", 30)
    assert (meta["episodes"], meta["n_missing"], meta["violating_ticks"], meta["ticks"]) == (2, 1, 70, 80)
    assert meta["episodes_with_ticks_csv"] == 0 and meta["violating_with_handover"] == ""
    p5 = _row(rows, "proposed", 5)  # a shorter episode weighs by its ticks
    assert (p5["violating_ticks"], p5["ticks"], float(p5["violating_pct_of_ticks"])) == (5, 25, 20.0)


def test_a_ticks_csv_that_disagrees_with_its_metrics_is_an_error(tmp_path):
    d = _results(tmp_path)
    _ticks_csv(d / "episodes" / "p0" / "ticks.csv", [(1, "", 0, 5)] * 3 + [(0, "", 0, 5)] * (TICKS - 3))
    with pytest.raises(ReportError, match=r"p0/ticks\.csv: 3 ticks with haps_violation.*says 4"):
        capacity.cell_rows(load_results(d))
    (d / "episodes" / "p0" / "ticks.csv").write_text("tick,haps_violation\n0,1\n")
    with pytest.raises(ReportError, match="missing column"):
        capacity.cell_rows(load_results(d))


def test_the_report_writes_the_counts_and_summarises_them(tmp_path):
    rep = build_report(_results(tmp_path), tmp_path / "out")
    path = tmp_path / "out" / "capacity_violations.csv"
    assert path in rep.written
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == list(capacity.COLUMNS)
    p30 = next(r for r in rows if r["method"] == "proposed" and r["n_uavs"] == "30")
    assert (p30["violating_ticks"], p30["ticks"], p30["violating_with_handover"]) == ("11", "120", "3")
    summary = (tmp_path / "out" / "summary.md").read_text()
    assert "## HAPS capacity violations" in summary
    assert "| 30 | 3 | 11 / 120 | 9.17 % | 2 | 3 | 10 |" in summary
    assert "| 30 | 2 | 70 / 80 | 87.50 % | — | — | — |" in summary
