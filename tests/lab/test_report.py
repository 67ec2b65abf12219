"""``skylane lab report`` on hand-built results: every CSV and PNG from known numbers, bad input."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from typer.testing import CliRunner

from skylane.lab.records import EPISODES_FILE, EpisodeKey, EpisodeRecord
from skylane.lab.report import SERIES_NEEDS, build_report
from skylane.lab.results import ReportError, load_results
from skylane.runtime.version import CodeVersion
from skylane.schemas import ScenarioConfig

CODE = CodeVersion(version="0.1.0", commit="a" * 40, dirty=False)
OTHER = CodeVersion(version="0.1.0", commit="b" * 40, dirty=True)
SEEDS = range(5)
DENSITIES = (4, 7, 10, 30)
SHIFT = {"proposed": 0.0, "no-memory": -0.2, "no-meta": -0.5}  # transport reward, a constant paired shift
COLL = {"proposed": 0.07, "no-memory": 0.19, "no-meta": 0.3}
SERIES_M = {4: (4, 0), 7: (5, 2), 10: (5, 5)}  # M → (HAPS, TBS) users after the offload


def transport(method: str, m: int, seed: int) -> float:
    return 1.0 + 0.01 * seed + m / 100 + SHIFT[method]


def metrics(method: str, m: int, seed: int) -> dict:
    return {
        "transport_reward": transport(method, m, seed),
        "vertical_handover_probability": 0.001 * (1 + seed) * (2 if method == "no-meta" else 1),
        "all_handover_probability": 0.002 * (1 + seed),
        "collision_rate": COLL[method] + 0.01 * (seed - 2),  # seeds 0..4: mean = COLL
        "collision_events": seed,
        "close_encounters": 3 + seed,
        "avg_data_rate_mbps": 40.0 + seed,
        "aggregate_rate_gbps": (40.0 + seed) * m / 1000,
        "haps_capacity_violation_pct": 84.5 + (seed - 2) if method == "no-meta" else 0.0,
        "mission_completion": 1.0,
        "decision_outcomes": {"uav": {"rule": 10}, "haps": {"rule": 2}},
    }


def _series_and_ticks(d: Path, m: int) -> None:
    """Ticks 0..4 of 0.05 s; every UAV on the HAPS until it offloads at tick 2, so from tick 3 on the
    HAPS and the TBSs serve SERIES_M[m]."""
    rows = []
    for k in range(5):
        for u in range(m):
            on_haps = m if k < 3 else SERIES_M[m][0]  # all on the HAPS until its offload at tick 2
            srv = -1 if u < on_haps else u % 4
            rows.append(
                {
                    "tick": k,
                    "sim_time_s": k * 0.05,
                    "uav": u,
                    "active": 1,
                    "x_m": 100.0 + 20 * k + u,
                    "y_m": 500.0 + 10 * u,
                    "z_m": 100.0 + u,
                    "vx_mps": 10.0,
                    "vy_mps": 0.0,
                    "vz_mps": 0.0,
                    "roll_rad": 0.01 * np.sin(k + u),
                    "pitch_rad": 0.02 * np.cos(k + u),
                    "yaw_rad": 0.0,
                    "p_radps": 0.1 * k,
                    "q_radps": -0.1 * k,
                    "r_radps": 0.05,
                    "serving_node": srv,
                    "sinr_db": 3.0,
                    "rate_mbps": 20.0 + u + k,
                    "distance_to_target_m": 800.0 - 20 * k,
                }
            )
    with open(d / "uav_series.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    with open(d / "ticks.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["tick", "sim_time_s", "haps_action"])
        w.writeheader()
        for k in range(5):
            w.writerow({"tick": k, "sim_time_s": k * 0.05, "haps_action": {0: "idle", 2: "offload"}.get(k, "")})


def _record(method: str, m: int, seed: int, **kw) -> EpisodeRecord:
    return EpisodeRecord(
        experiment="synthetic",
        key=EpisodeKey(method=method, n_uavs=m, seed=seed, scenario_hash="0" * 16, code=kw.get("code", CODE).label),
        seed_index=seed,
        code_version=kw.pop("code", CODE),
        status=kw.pop("status", "ok"),
        metrics=kw.pop("metrics", metrics(method, m, seed)),
        **kw,
    )


def build_results(root: Path) -> Path:
    d = root / "results"
    lines = []
    for m in DENSITIES:
        for method in SHIFT:
            for seed in SEEDS:
                rec_kw: dict = {}
                art = Path("episodes") / f"{method}-m{m}-s{seed}"
                if method == "proposed" and m in SERIES_M:
                    (d / art).mkdir(parents=True)
                    _series_and_ticks(d / art, m)
                    (d / art / "scenario.json").write_text(ScenarioConfig(n_uavs=m, seed=seed).model_dump_json())
                    rec_kw["artifacts"] = str(art)
                if (method, m, seed) == ("proposed", 30, 0):  # failed once, then ok
                    lines.append(_record(method, m, seed, status="failed", error="boom", metrics={}))
                    rec_kw["attempt"] = 2
                if (method, m, seed) == ("no-memory", 30, 1):  # an older record without close_encounters
                    met = metrics(method, m, seed)
                    del met["close_encounters"]
                    rec_kw["metrics"] = met
                if (method, m, seed) == ("no-memory", 4, 4):
                    rec_kw["code"] = OTHER
                lines.append(_record(method, m, seed, **rec_kw))
    # a no-meta episode at M = 30 that failed on both attempts
    for attempt in (1, 2):
        lines.append(_record("no-meta", 30, 5, status="failed", error="RuntimeError: x", metrics={}, attempt=attempt))
    d.mkdir(parents=True, exist_ok=True)
    (d / EPISODES_FILE).write_text("".join(r.model_dump_json() + "\n" for r in lines))
    return d


def _csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _row(rows: list[dict], **match) -> dict:
    hits = [r for r in rows if all(r[k] == str(v) for k, v in match.items())]
    assert len(hits) == 1, (match, hits)
    return hits[0]


def _not_blank(path: Path) -> None:
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300, img.shape
    rgb = img[..., :3]
    ink = (rgb < 0.9).any(axis=-1).mean()  # share of pixels that are not (near) white
    assert ink > 0.01, f"{path.name}: blank ({ink:.4f} of the pixels drawn)"
    assert np.unique(rgb.reshape(-1, 3), axis=0).shape[0] > 20, f"{path.name}: too few colours"


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    d = build_results(tmp_path_factory.mktemp("rep"))
    rep = build_report(d, d / "out")
    return d, rep


def test_every_csv_and_png_is_written_with_data(report) -> None:
    d, rep = report
    out = d / "out"
    names = {p.name for p in rep.written}
    for f in ("cells", "fig9a", "fig9b", "table1", "fig5", "fig7", "claims"):
        assert f"{f}.csv" in names, f
        assert len(_csv(out / f"{f}.csv")) > 0
    for f in ("fig9a", "fig9b", "table1", "fig5", "fig7"):
        assert f"{f}.png" in names, f
        _not_blank(out / f"{f}.png")
    assert rep.skipped == {}
    assert (out / "summary.md").is_file() and json.loads((out / "report.json").read_text())["files"]


def test_fig9a_values_and_paired_shift(report) -> None:
    d, _ = report
    rows = _csv(d / "out" / "fig9a.csv")
    assert {r["metric"] for r in rows} == {"transport_reward"}
    r = _row(rows, method="proposed", n_uavs=10)
    want = np.mean([transport("proposed", 10, s) for s in SEEDS])
    assert float(r["mean"]) == pytest.approx(want)
    assert float(r["ci_lo"]) <= want <= float(r["ci_hi"]) and r["n"] == "5" and r["n_failed"] == "0"
    assert r["diff_vs_proposed"] == ""  # proposed is the reference
    nm = _row(rows, method="no-memory", n_uavs=10)
    assert float(nm["diff_vs_proposed"]) == pytest.approx(-0.2)
    assert float(nm["diff_ci_lo"]) == pytest.approx(-0.2) and float(nm["diff_ci_hi"]) == pytest.approx(-0.2)
    assert float(nm["rel_vs_proposed_pct"]) == pytest.approx(-100 * 0.2 / want)
    assert nm["n_pairs"] == "5"


def test_fig9b_has_vertical_and_all_handovers(report) -> None:
    d, _ = report
    rows = _csv(d / "out" / "fig9b.csv")
    assert {r["metric"] for r in rows} == {"vertical_handover_probability", "all_handover_probability"}
    r = _row(rows, metric="vertical_handover_probability", method="no-meta", n_uavs=7)
    assert float(r["mean"]) == pytest.approx(0.006)  # 2 · 0.001 · mean(1..5)
    assert float(r["diff_vs_proposed"]) == pytest.approx(0.003)


def test_table1_counts_failures_retries_and_missing_metrics(report) -> None:
    d, _ = report
    rows = _csv(d / "out" / "table1.csv")
    assert {r["n_uavs"] for r in rows} == {"30"}
    assert {r["metric"] for r in rows} == {
        "collision_rate",
        "avg_data_rate_gbps",
        "aggregate_rate_gbps",
        "haps_capacity_violation_pct",
        "close_encounters",
        "collision_events",
    }
    cr = _row(rows, metric="collision_rate", method="no-memory")
    assert float(cr["mean"]) == pytest.approx(0.19)
    meta = _row(rows, metric="haps_capacity_violation_pct", method="no-meta")
    assert float(meta["mean"]) == pytest.approx(84.5) and meta["n_failed"] == "1" and meta["n_ok"] == "5"
    prop = _row(rows, metric="haps_capacity_violation_pct", method="proposed")
    assert (prop["mean"], prop["ci_lo"], prop["ci_hi"], prop["ci_flag"]) == ("0.0", "0.0", "0.0", "constant")
    assert float(meta["diff_vs_proposed"]) == pytest.approx(84.5) and meta["rel_vs_proposed_pct"] == ""
    rate = _row(rows, metric="avg_data_rate_gbps", method="proposed")
    assert float(rate["mean"]) == pytest.approx(0.042)  # 42 Mb/s per UAV, in Gb/s
    agg = _row(rows, metric="aggregate_rate_gbps", method="proposed")
    assert float(agg["mean"]) == pytest.approx(42 * 30 / 1000)
    ce = _row(rows, metric="close_encounters", method="no-memory")
    assert (ce["n"], ce["n_missing"], ce["n_ok"]) == ("4", "1", "5")  # missing, never filled in
    assert float(ce["mean"]) == pytest.approx(np.mean([3, 5, 6, 7]))
    res = load_results(d)
    assert res.cell("proposed", 30).retried == 1 and res.superseded == 2


def test_fig7_counts_at_the_snapshot_and_fig5_from_the_smallest_series(report) -> None:
    d, rep = report
    rows = _csv(d / "out" / "fig7.csv")
    for m, (h, t) in SERIES_M.items():
        for seed in SEEDS:
            r = _row(rows, n_uavs=m, seed=seed)
            assert (r["tick"], r["haps_users"], r["tbs_users"], r["no_node"]) == ("3", str(h), str(t), "0")
            assert "offload" in r["snapshot"]
    f5 = _csv(d / "out" / "fig5.csv")
    assert {r["uav"] for r in f5} == {"0", "1", "2", "3"}  # M = 4, the smallest with a series
    assert len(f5) == 4 * 5
    by_id = {r.claim.id: r for r in rep.claims}
    assert by_id["f7-m7"].status == "reproduced" and by_id["f7-m10"].status == "reproduced"
    cases = _csv(d / "out" / "fig5_episodes.csv")  # every proposed episode with a series
    assert len(cases) == len(SERIES_M) * len(SEEDS)
    c4 = _row(cases, n_uavs=4, seed=0)
    # M = 4, tick k: Σ_u (20 + u + k) Mb/s = 86 + 4k, k = 0..4
    assert float(c4["aggregate_rate_gbps_mean"]) == pytest.approx(0.094)
    assert float(c4["aggregate_rate_gbps_min"]) == pytest.approx(0.086)
    assert float(c4["aggregate_rate_gbps_max"]) == pytest.approx(0.102)
    assert float(c4["max_abs_body_rate_radps"]) == pytest.approx(0.4)  # p = 0.1·k
    assert 0 < float(c4["max_abs_roll_deg"]) <= np.degrees(0.01) + 1e-9
    assert by_id["f5-attitude"].status == "reproduced" and by_id["f5-attitude"].n == 15
    assert by_id["f5-rate"].status == "not reproducible with the paper's parameters"


def test_summary_names_versions_counts_labels_and_claims(report) -> None:
    d, _ = report
    text = (d / "out" / "summary.md").read_text()
    assert "MIXED" in text and CODE.label in text and OTHER.label in text
    assert "Proposed (rule-based reasoner)" in text  # the catalogue label, filled from the scenario
    assert "5 / 1" in text  # no-meta at M = 30: 5 ok, 1 failed
    assert "`close_encounters` (1)" in text
    assert "no-meta, M = 30, seed 5: RuntimeError: x" in text
    assert "| t1-coll-proposed | Table I (M = 30) |" in text
    assert "percentile bootstrap" in text


def test_the_report_is_deterministic(report, tmp_path: Path) -> None:
    d, _ = report
    build_report(d, tmp_path / "again")
    for f in ("cells.csv", "table1.csv", "claims.csv", "summary.md"):
        assert (tmp_path / "again" / f).read_text() == (d / "out" / f).read_text(), f


def test_the_report_does_not_depend_on_the_order_episodes_finished(report, tmp_path: Path) -> None:
    """Workers finish episodes in any order, and episodes.jsonl holds them in that order: the same records in
    another order give the same report (the bootstrap CIs resample by position, so a cell's values must come
    in seed order, not file order)."""
    d, _ = report
    lines = (d / EPISODES_FILE).read_text().splitlines(keepends=True)
    ok = [ln for ln in lines if '"status":"ok"' in ln]
    rest = [ln for ln in lines if ln not in ok]  # the failed attempts keep their place before their retries
    shuffled = tmp_path / "shuffled"
    shutil.copytree(d, shuffled, ignore=shutil.ignore_patterns("out"))
    (shuffled / EPISODES_FILE).write_text("".join(rest + ok[::-1]))
    build_report(shuffled, tmp_path / "out")
    for f in ("cells.csv", "table1.csv", "fig9a.csv", "fig9b.csv", "claims.csv"):
        assert (tmp_path / "out" / f).read_text() == (d / "out" / f).read_text(), f


def test_missing_results_file_names_it(tmp_path: Path) -> None:
    with pytest.raises(ReportError, match=r"episodes\.jsonl: no such file"):
        build_report(tmp_path)


def test_a_corrupted_line_names_file_and_line(tmp_path: Path) -> None:
    good = _record("proposed", 5, 0).model_dump_json()
    (tmp_path / EPISODES_FILE).write_text(good + "\n{not json\n" + good + "\n")
    with pytest.raises(ReportError, match=r"episodes\.jsonl:2: not an episode record") as exc:
        load_results(tmp_path)
    assert "\n" not in str(exc.value)


def test_a_bad_series_file_names_file_and_column(tmp_path: Path) -> None:
    d = build_results(tmp_path)
    series = d / "episodes" / "proposed-m4-s0" / "uav_series.csv"
    series.write_text(",".join(c for c in SERIES_NEEDS if c != "roll_rad") + "\n")
    with pytest.raises(ReportError, match=r"uav_series\.csv: missing column\(s\) roll_rad"):
        build_report(d, tmp_path / "out")


def test_the_experiment_copy_picks_figures_and_snapshot_times(tmp_path: Path) -> None:
    d = build_results(tmp_path)
    info = {"name": "synthetic", "methods": list(SHIFT), "episodes": 5, "figures": ["fig7"], "snapshots_s": [0.1, 0.15]}
    (d / "experiment.json").write_text(json.dumps(info))
    rep = build_report(d, tmp_path / "out")
    assert {p.name for p in rep.written} >= {"cells.csv", "fig7.csv", "fig7.png", "claims.csv", "summary.md"}
    assert set(rep.skipped) == {"fig9a", "fig9b", "table1", "fig5"}
    rows = _csv(tmp_path / "out" / "fig7.csv")
    before = _row(rows, n_uavs=7, seed=0, tick=2)  # t = 0.1 s: before the offload
    after = _row(rows, n_uavs=7, seed=0, tick=3)
    assert (before["haps_users"], before["tbs_users"]) == ("7", "0")
    assert (after["haps_users"], after["tbs_users"]) == ("5", "2")
    assert {r.claim.id: r.status for r in rep.claims}["f7-m7"] == "reproduced"  # from the last snapshot
    text = (tmp_path / "out" / "summary.md").read_text()
    assert "of 5 asked for" in text and "experiment.json" in text


def test_cli_report_and_its_one_line_error(tmp_path: Path) -> None:
    from skylane.cli import app

    runner = CliRunner()
    d = tmp_path / "r"
    d.mkdir()
    (d / EPISODES_FILE).write_text(_record("proposed", 5, 0).model_dump_json() + "\n{bad\n\n")
    res = runner.invoke(app, ["lab", "report", str(d)])
    assert res.exit_code == 2
    err = res.output.strip().splitlines()
    assert len(err) == 1 and f"{d / EPISODES_FILE}:2" in err[0], res.output
    (d / EPISODES_FILE).write_text(_record("proposed", 5, 0).model_dump_json() + "\n")
    res = runner.invoke(app, ["lab", "report", str(d), "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "o" / "summary.md").is_file() and (tmp_path / "o" / "fig9a.png").is_file()
