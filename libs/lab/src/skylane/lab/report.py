"""``skylane lab report DIR``: the CSVs, figures and claims summary of one sweep's results.

Reads ``DIR/episodes.jsonl`` (:mod:`skylane.lab.results`) and writes into ``--out`` (default
``DIR/report``):

* ``cost.csv`` / ``cost_episodes.csv``: what the episodes cost per (method, M) and per episode — model
  calls, prompt / cached / generated tokens, wall and CPU time, fallback rate per tier (:mod:`.cost`; also
  a table in ``summary.md``);
* ``capacity_violations.csv``: HAPS capacity violations per (method, M) as violating ticks / ticks, and
  (from the episodes' ``ticks.csv``) what the violating ticks had in the same tick (:mod:`.capacity`; also a
  table in ``summary.md``);
* ``cells.csv``: every metric of the catalogue for every (method, M): mean, 95 % CI, episode count, failed
  episodes, episodes missing the metric, and the paired difference from ``proposed`` (absolute and %);
* ``fig9a.csv`` / ``fig9a.png``: transport reward vs M per method;
* ``fig9b.csv`` / ``fig9b.png``: vertical handover probability vs M (and the all-handover probability);
* ``table1.csv`` / ``table1.png``: Table I at M = 30 (the largest M of the results when 30 is absent,
  said in the title): collision rate, per-UAV and aggregate data rate, capacity violations, close
  encounters and collisions, with the paired differences;
* ``fig5.csv`` / ``fig5.png``: the per-UAV series of one episode (from its ``uav_series.csv``);
* ``fig7.csv`` / ``fig7.png``: association snapshots at M = 4 / 7 / 10 after the meta-controller's first
  decisions (from ``uav_series.csv`` and ``ticks.csv``);
* ``claims.csv`` and ``summary.md``: every claim of the paper marked by the rule in
  :mod:`skylane.lab.claims`, the code versions the results mix and the episode counts.

A figure whose data the results do not hold is not drawn; ``summary.md`` says which and why.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from skylane.schemas.nodes import HAPS

from . import capacity, cost, stats, training_seeds
from . import claims as cl
from .records import EpisodeRecord
from .results import PROPOSED, Cell, ReportError, Results, decision_sources, load_results, metric_spec

FIG9A = ("transport_reward",)
FIG9B = ("vertical_handover_probability", "all_handover_probability")
#: Table I's columns: metric → column header.
TABLE1 = {
    "collision_rate": "collision rate",
    "avg_data_rate_gbps": "data rate per UAV (Gb/s)",
    "aggregate_rate_gbps": "aggregate rate (Gb/s)",
    "haps_capacity_violation_pct": "capacity violations (% ticks)",
    "close_encounters": "close encounters / episode",
    "collision_events": "collisions / episode",
}
TABLE1_M = 30
FIG7_M = (4, 7, 10)
SERIES_FILE = "uav_series.csv"
TICKS_FILE = "ticks.csv"
SCENARIO_FILE = "scenario.json"

CELL_COLUMNS = (
    "metric",
    "unit",
    "method",
    "n_uavs",
    "n",
    "mean",
    "ci_lo",
    "ci_hi",
    "ci_flag",
    "n_ok",
    "n_failed",
    "n_missing",
    "n_pairs",
    "diff_vs_proposed",
    "diff_ci_lo",
    "diff_ci_hi",
    "rel_vs_proposed_pct",
    "rel_ci_lo_pct",
    "rel_ci_hi_pct",
)


@dataclass
class Report:
    out: Path
    written: list[Path] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)  # figure → why it was not drawn
    claims: list[cl.ClaimResult] = field(default_factory=list)
    capacity: list[dict] = field(default_factory=list)  # capacity.cell_rows
    training_seeds: list[str] = field(default_factory=list)  # the summary's section (training_seeds.summary_lines)


# ---------------------------------------------------------------------------------------------------------
# cells


def _num(v: float | None) -> str:
    return "" if v is None else repr(float(v))


def cell_row(res: Results, metric: str, method: str, n_uavs: int) -> dict[str, str | int]:
    """One CSV row: the cell's estimate and its paired difference from ``proposed`` (same M and seeds)."""
    cell = res.cell(method, n_uavs)
    assert cell is not None
    e = stats.mean_ci(list(cell.values(metric).values()))
    row: dict[str, str | int] = {
        "metric": metric,
        "unit": metric_spec(metric).unit,
        "method": method,
        "n_uavs": n_uavs,
        "n": e.n,
        "mean": _num(e.mean),
        "ci_lo": _num(e.lo),
        "ci_hi": _num(e.hi),
        "ci_flag": e.flag,
        "n_ok": len(cell.ok),
        "n_failed": len(cell.failed),
        "n_missing": cell.n_missing(metric),
    }
    d = r = stats.EMPTY
    n_pairs = 0
    if method != PROPOSED and res.cell(PROPOSED, n_uavs) is not None:
        a, b = res.paired(metric, method, PROPOSED, n_uavs)
        n_pairs = len(a)
        if a:
            d, r = stats.paired_difference(a, b)
    row.update(
        n_pairs=n_pairs,
        diff_vs_proposed=_num(d.mean),
        diff_ci_lo=_num(d.lo),
        diff_ci_hi=_num(d.hi),
        rel_vs_proposed_pct=_num(r.mean),
        rel_ci_lo_pct=_num(r.lo),
        rel_ci_hi_pct=_num(r.hi),
    )
    return row


def cell_rows(res: Results, metrics: tuple[str, ...], densities: list[int] | None = None) -> list[dict]:
    rows = []
    for metric in metrics:
        for n in densities if densities is not None else res.densities:
            for method in res.methods:
                if res.cell(method, n) is not None:
                    rows.append(cell_row(res, metric, method, n))
    return rows


def write_csv(path: Path, rows: list[dict], columns: tuple[str, ...] | None = None) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = list(columns or (rows[0].keys() if rows else ()))
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    return path


def estimates(res: Results, metric: str, method: str) -> dict[int, stats.Estimate]:
    """M → the method's estimate of the metric (cells with at least one value)."""
    out = {}
    for n in res.densities:
        cell = res.cell(method, n)
        if cell is not None and (vals := list(cell.values(metric).values())):
            out[n] = stats.mean_ci(vals)
    return out


# ---------------------------------------------------------------------------------------------------------
# labels


def _scenario(res: Results, rec: EpisodeRecord):
    from skylane.schemas import ScenarioConfig

    p = res.artifact(rec, SCENARIO_FILE)
    if p is None:
        return None
    try:
        return ScenarioConfig.model_validate_json(p.read_text())
    except ValueError as exc:
        raise ReportError(f"{p}: not a scenario ({str(exc).splitlines()[0]})") from None


def method_label(res: Results, method: str) -> str:
    """The method catalogue's truthful label, filled from a scenario the method really ran (its episodes'
    scenario.json); without one, the name and the decision sources its episodes report."""
    from . import methods as catalogue

    for n in res.densities:
        cell = res.cell(method, n)
        for rec in cell.ok.values() if cell else ():
            sc = _scenario(res, rec)
            if sc is not None and (m := catalogue.variant(method)) is not None:
                return m.label_for(sc)
            break
    sources = {}
    for n in res.densities:
        cell = res.cell(method, n)
        if cell:
            for tier, s in decision_sources(cell).items():
                sources.setdefault(tier, set()).update(s)
    if not sources:
        return method
    return f"{method} (decisions: " + "; ".join(f"{t} {'/'.join(sorted(s))}" for t, s in sorted(sources.items())) + ")"


# ---------------------------------------------------------------------------------------------------------
# per-UAV series (Fig. 5, Fig. 7)

SERIES_NEEDS = (
    "tick",
    "sim_time_s",
    "uav",
    "active",
    "x_m",
    "y_m",
    "z_m",
    "roll_rad",
    "pitch_rad",
    "p_radps",
    "q_radps",
    "r_radps",
    "serving_node",
    "rate_mbps",
    "distance_to_target_m",
)


def read_series(path: Path) -> dict[str, np.ndarray]:
    """uav_series.csv as column → float array (an empty field is NaN). A missing column or a bad number is
    a ReportError naming the file (and line)."""
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None:
            raise ReportError(f"{path}: empty file")
        missing = [c for c in SERIES_NEEDS if c not in header]
        if missing:
            raise ReportError(f"{path}: missing column(s) {', '.join(missing)}")
        idx = [header.index(c) for c in SERIES_NEEDS]
        rows = []
        for line_no, row in enumerate(reader, 2):
            try:
                rows.append([float(row[i]) if row[i] != "" else math.nan for i in idx])
            except (ValueError, IndexError):
                raise ReportError(f"{path}:{line_no}: not a uav_series row") from None
    data = np.array(rows, dtype=float).reshape(-1, len(SERIES_NEEDS))
    return {c: data[:, i] for i, c in enumerate(SERIES_NEEDS)}


def _node_positions(sc) -> tuple[np.ndarray | None, np.ndarray | None]:
    if sc is None:
        return None, None
    from skylane.channel.geometry import bs_positions_m, haps_position_m

    ch = sc.episode_channel()
    return bs_positions_m(ch), haps_position_m(ch)


def _with_series(res: Results, methods_first: list[str]) -> list[tuple[Cell, int, EpisodeRecord, Path]]:
    out = []
    for n in res.densities:
        for method in methods_first:
            cell = res.cell(method, n)
            for seed, rec in sorted(cell.ok.items()) if cell else ():
                p = res.artifact(rec, SERIES_FILE)
                if p is not None:
                    out.append((cell, seed, rec, p))
    return out


def case_stats(s: dict[str, np.ndarray]) -> dict[str, float]:
    """What Fig. 5's text claims about one episode, from its series (flying UAVs only): the largest |roll|
    and |pitch| (deg), the largest body rate |ω| (rad/s), and the aggregate data rate (the sum over the
    flying UAVs of their rate, per tick) as mean, min and max over the ticks (Gb/s)."""
    act = s["active"] > 0
    ticks, inv = np.unique(s["tick"][act], return_inverse=True)
    agg = np.bincount(inv, weights=np.nan_to_num(s["rate_mbps"][act])) / 1e3 if ticks.size else np.zeros(1)
    rates = np.abs(np.column_stack([s["p_radps"], s["q_radps"], s["r_radps"]])[act])
    return {
        "max_abs_roll_deg": float(np.degrees(np.nanmax(np.abs(s["roll_rad"][act]), initial=0.0))),
        "max_abs_pitch_deg": float(np.degrees(np.nanmax(np.abs(s["pitch_rad"][act]), initial=0.0))),
        "max_abs_body_rate_radps": float(np.nanmax(rates, initial=0.0)),
        "aggregate_rate_gbps_mean": float(agg.mean()),
        "aggregate_rate_gbps_min": float(agg.min()),
        "aggregate_rate_gbps_max": float(agg.max()),
    }


def fig5(res: Results, out: Path, rep: Report) -> list[dict]:
    """Draw Fig. 5 from the smallest-M episode with a series (proposed first); returns :func:`case_stats`
    of every such episode (also written to fig5_episodes.csv), for the Fig. 5 claims."""
    eps = _with_series(res, res.methods)
    if not eps:
        rep.skipped["fig5"] = f"no episode with {SERIES_FILE} (run paper-fig5)"
        return []
    cases = [
        {"method": c.method, "n_uavs": c.n_uavs, "seed": sd, **case_stats(read_series(p))}
        for c, sd, _r, p in eps
        if c.method == PROPOSED
    ]
    if cases:
        rep.written.append(write_csv(out / "fig5_episodes.csv", cases))
    cell, seed, rec, path = min(eps, key=lambda e: (e[0].n_uavs, e[0].method != PROPOSED))
    s = read_series(path)
    bs, haps = _node_positions(_scenario(res, rec))
    active = s["active"] > 0
    per_uav, rows = {}, []
    for u in sorted({int(x) for x in s["uav"]}):
        sel = (s["uav"] == u) & active
        if not sel.any():
            continue
        pos = np.column_stack([s["x_m"][sel], s["y_m"][sel], s["z_m"][sel]])
        srv = s["serving_node"][sel]
        if bs is not None:
            dist = np.full(sel.sum(), math.nan)
            for i, node in enumerate(srv):
                if node == HAPS:
                    dist[i] = float(np.linalg.norm(pos[i] - haps))
                elif not math.isnan(node):
                    dist[i] = float(np.linalg.norm(pos[i] - bs[int(node)]))
        else:
            dist = s["distance_to_target_m"][sel]
        per_uav[u] = {
            "t": s["sim_time_s"][sel],
            "roll": s["roll_rad"][sel],
            "pitch": s["pitch_rad"][sel],
            "p": s["p_radps"][sel],
            "q": s["q_radps"][sel],
            "r": s["r_radps"][sel],
            "x": pos[:, 0],
            "y": pos[:, 1],
            "z": pos[:, 2],
            "distance": dist,
            "rate_mbps": s["rate_mbps"][sel],
        }
        for i in range(int(sel.sum())):
            rows.append({"uav": u, **{k: repr(float(v[i])) for k, v in per_uav[u].items()}, "serving_node": srv[i]})
    from . import figures

    dist_label = "distance to serving node (m)" if bs is not None else "distance to target (m; no scenario.json)"
    rep.written.append(write_csv(out / "fig5.csv", rows))
    rep.written.append(
        figures.case_study(
            out / "fig5.png",
            per_uav,
            title=f"Fig. 5 — {method_label(res, cell.method)}, M = {cell.n_uavs}, seed {seed}, "
            f"{per_uav[min(per_uav)]['t'][-1]:.1f} s",
            distance_label=dist_label,
        )
    )
    return cases


def snapshot_tick(ticks_path: Path | None) -> tuple[int, str]:
    """The tick Fig. 7 shows: the tick after the meta-controller's first directive that changed the
    association (offload/recall); else after its first directive; else tick 1 (no meta-controller)."""
    if ticks_path is None:
        return 1, f"no {TICKS_FILE}: tick 1"
    first_any = None
    with open(ticks_path, newline="") as fh:
        for row in csv.DictReader(fh):
            action = (row.get("haps_action") or "").strip()
            if not action:
                continue
            k = int(row["tick"])
            if action != "idle":
                return k + 1, f"after the first {action} (tick {k})"
            if first_any is None:
                first_any = k
    if first_any is not None:
        return first_any + 1, f"after the first directive (idle, tick {first_any})"
    return 1, "no HAPS directive: tick 1"


def snapshot_ticks(res: Results, rec: EpisodeRecord, s: dict[str, np.ndarray]) -> list[tuple[int, str]]:
    """The ticks Fig. 7 shows for one episode: the experiment's ``snapshots_s`` (the series' tick nearest each
    time); without them, :func:`snapshot_tick`. A tick past the series' end becomes its last tick."""
    ticks = np.unique(s["tick"]).astype(int)
    times = s["sim_time_s"]
    out = []
    wanted = list(res.experiment.snapshots_s) if res.experiment is not None else []
    if wanted:
        for t in wanted:
            k = int(s["tick"][np.argmin(np.abs(times - t))])
            out.append((k, f"t = {t:g} s (experiment snapshots_s)"))
    else:
        out.append(snapshot_tick(res.artifact(rec, TICKS_FILE)))
    fixed = []
    for k, why in out:
        if k not in ticks:
            k, why = int(ticks.max()), f"{why}; the series ends first: its last tick {int(ticks.max())}"
        fixed.append((k, why))
    return fixed


def fig7(res: Results, out: Path, rep: Report) -> dict[int, list[tuple[int, int]]]:
    """Snapshots of every episode with a series at M ∈ FIG7_M; the figure shows one episode per M (proposed
    first), one panel per snapshot. Returns M → (HAPS users, TBS users) in the last snapshot of each of the
    proposed method's episodes (the state after the meta-controller's first decisions), for the claims."""
    eps = _with_series(res, res.methods)
    rows, panels, topology = [], {}, {}
    for cell, seed, rec, path in eps:
        if cell.n_uavs not in FIG7_M:
            continue
        s = read_series(path)
        snaps = snapshot_ticks(res, rec, s)
        first_of_m = cell.n_uavs not in panels
        if first_of_m:
            panels[cell.n_uavs] = []
            bs, haps = _node_positions(_scenario(res, rec))
        for j, (tick, why) in enumerate(snaps):
            sel = (s["tick"] == tick) & (s["active"] > 0)
            srv = s["serving_node"][sel]
            n_h, n_t, n_0 = int((srv == HAPS).sum()), int((srv >= 0).sum()), int(np.isnan(srv).sum())
            t_s = float(s["sim_time_s"][sel][0]) if sel.any() else math.nan
            rows.append(
                {
                    "method": cell.method,
                    "n_uavs": cell.n_uavs,
                    "seed": seed,
                    "tick": tick,
                    "sim_time_s": t_s,
                    "haps_users": n_h,
                    "tbs_users": n_t,
                    "no_node": n_0,
                    "snapshot": why,
                }
            )
            if cell.method == PROPOSED and j == len(snaps) - 1:
                topology.setdefault(cell.n_uavs, []).append((n_h, n_t))
            if first_of_m:
                pos = np.column_stack([s["x_m"][sel], s["y_m"][sel], s["z_m"][sel]])
                panels[cell.n_uavs].append(
                    {
                        "m": cell.n_uavs,
                        "seed": seed,
                        "tick": tick,
                        "t_s": t_s,
                        "pos": pos,
                        "serving": srv,
                        "bs": bs,
                        "haps": haps,
                        "method": cell.method,
                    }
                )
    if not rows:
        rep.skipped["fig7"] = f"no episode with {SERIES_FILE} at M ∈ {{4, 7, 10}} (run paper-fig7)"
        return topology
    from . import figures

    rep.written.append(write_csv(out / "fig7.csv", rows))
    methods = sorted({p[0]["method"] for p in panels.values()})
    rep.written.append(
        figures.topologies(
            out / "fig7.png",
            [panels[m] for m in sorted(panels)],
            title="Fig. 7 — who serves whom after the meta-controller's first decisions: "
            + ", ".join(method_label(res, m) for m in methods),
        )
    )
    return topology


# ---------------------------------------------------------------------------------------------------------
# Fig. 9, Table I


def _fig9(res: Results, out: Path, rep: Report, name: str, metrics: tuple[str, ...], title: str, ylabel: str) -> None:
    rows = cell_rows(res, metrics)
    if not any(r["n"] for r in rows):
        rep.skipped[name] = f"no episode carries {' or '.join(metrics)}"
        if rows:
            rep.written.append(write_csv(out / f"{name}.csv", rows, CELL_COLUMNS))
        return
    rep.written.append(write_csv(out / f"{name}.csv", rows, CELL_COLUMNS))
    from . import figures

    lines = []
    for j, metric in enumerate(metrics):
        for k, method in enumerate(res.methods):
            est = estimates(res, metric, method)
            if est:
                suffix = "" if len(metrics) == 1 else f" — {metric.replace('_probability', '')}"
                lines.append((method_label(res, method) + suffix, est, k, "-" if j == 0 else "--"))
    rep.written.append(figures.metric_vs_m(out / f"{name}.png", lines, title=title, ylabel=ylabel))


def table1_m(res: Results) -> int:
    return TABLE1_M if TABLE1_M in res.densities else max(res.densities)


def _table1(res: Results, out: Path, rep: Report) -> None:
    m = table1_m(res)
    rows = cell_rows(res, tuple(TABLE1), [m])
    rep.written.append(write_csv(out / "table1.csv", rows, CELL_COLUMNS))
    from . import figures

    header = [
        "method",
        "n (failed)",
        *TABLE1.values(),
    ]
    body = []
    for method in res.methods:
        cell = res.cell(method, m)
        if cell is None:
            continue
        line = [method_label(res, method), f"{len(cell.ok)} ({len(cell.failed)})"]
        for k in TABLE1:
            e = stats.mean_ci(list(cell.values(k).values()))
            line.append(cl.fmt(e, digits=3).replace(" [", "\n[") if e.ok else "missing")
        body.append(line)
    title = f"Table I — M = {m}" + ("" if m == TABLE1_M else f" (no M = {TABLE1_M} in the results)")
    rep.written.append(figures.table(out / "table1.png", header, body, title=title + ", mean [95 % CI]"))


def _training_seeds(res: Results, out: Path, rep: Report) -> None:
    """The learned baselines flown from several training seeds, pooled (:mod:`.training_seeds`): only when the
    results hold such a method."""
    rows = training_seeds.rows(res)
    if not rows:
        return
    rep.written.append(write_csv(out / "training_seeds.csv", rows, training_seeds.COLUMNS))
    label = lambda m: method_label(res, m)  # noqa: E731
    metric = FIG9A[0]
    reference = estimates(res, metric, PROPOSED) if PROPOSED in res.methods else {}
    png = training_seeds.figure(out / "training_seeds.png", res, rows, label, metric, reference)
    if png is None:
        rep.skipped["training_seeds"] = f"no learned baseline with several training seeds carries {metric}"
    else:
        rep.written.append(png)
    rep.training_seeds = training_seeds.summary_lines(rows, label)


# ---------------------------------------------------------------------------------------------------------
# summary


def _claims_csv(results: list[cl.ClaimResult]) -> list[dict]:
    return [
        {
            "id": r.claim.id,
            "source": r.claim.source,
            "claim": r.claim.text,
            "status": r.status,
            "ours": r.ours,
            "n": r.n,
            "note": r.note,
            "interpretation": r.claim.interpretation,
        }
        for r in results
    ]


def summary_md(res: Results, rep: Report) -> str:
    lines = [f"# Report: {res.dir}", ""]
    lines.append(
        f"Experiment(s): {', '.join(res.experiments)}. Records superseded by a later one of the same "
        f"(method, M, seed) (retries): {res.superseded}."
    )
    if res.experiment is not None:
        lines.append(f"Experiment definition: {res.experiment_source}.")
    lines.append("")
    mixed = len(res.versions) > 1
    lines.append(
        "Code versions" + (" — **MIXED**: these results come from more than one code version" if mixed else "") + ":"
    )
    lines += [f"- `{v}`: {n} episodes" for v, n in sorted(res.versions.items())]
    expected = res.expected()
    lines += [
        "",
        "## Episodes per cell (ok / failed"
        + (f" of {expected} asked for" if expected else "")
        + "; of the ok ones, retried after a failure in brackets)",
        "",
    ]
    lines.append("| method | " + " | ".join(f"M = {n}" for n in res.densities) + " |")
    lines.append("|---|" + "---|" * len(res.densities))
    for method in res.methods:
        cells = []
        for n in res.densities:
            c = res.cell(method, n)
            cells.append(
                "—" if c is None else f"{len(c.ok)} / {len(c.failed)}" + (f" ({c.retried})" if c.retried else "")
            )
        lines.append(f"| {method_label(res, method)} | " + " | ".join(cells) + " |")
    missing = {k: sum(c.n_missing(k) for c in res.cells.values()) for k in res.metric_names}
    missing = {k: v for k, v in missing.items() if v}
    if missing:
        lines += [
            "",
            "Metrics missing in some ok episodes (older records; shown as missing, never filled in): "
            + ", ".join(f"`{k}` ({v})" for k, v in missing.items())
            + ".",
        ]
    if res.experiment is not None and res.experiment.metrics:
        n_ok = sum(len(c.ok) for c in res.cells.values())
        absent = [
            k
            for k in res.experiment.metrics
            if not any(k in r.metrics for c in res.cells.values() for r in c.ok.values())
        ]
        if absent:
            lines += [
                "",
                f"The experiment's metrics absent from all {n_ok} ok episodes: "
                + ", ".join(f"`{k}`" for k in absent)
                + ".",
            ]
    failed = [(c, s, r) for c in res.cells.values() for s, r in sorted(c.failed.items())]
    if failed:
        lines += ["", "Failed episodes (last error):", ""]
        lines += [
            f"- {c.method}, M = {c.n_uavs}, seed {s}: {(r.error or '').splitlines()[0][:200] if r.error else '?'}"
            for c, s, r in failed[:20]
        ]
        if len(failed) > 20:
            lines.append(f"- … {len(failed) - 20} more")
    lines += ["", *cost.summary_lines(res, lambda m: method_label(res, m))]
    lines += ["", *capacity.summary_lines(rep.capacity, lambda m: method_label(res, m))]
    if rep.training_seeds:
        lines += ["", *rep.training_seeds]
    lines += [
        "",
        f"Statistics: mean per cell, 95 % CI by {stats.METHOD} bootstrap over episodes ({stats.N_RESAMPLES} "
        f"resamples, seed {stats.SEED}); differences are paired by (M, seed) against `proposed`.",
        "",
        "## Claims",
        "",
        "| id | source | paper | Skylane: mean [95 % CI] | n | status | note |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rep.claims:
        note = "; ".join(x for x in (r.note, r.claim.interpretation) if x)
        lines.append(
            f"| {r.claim.id} | {r.claim.source} | {r.claim.text} | {r.ours or '—'} | {r.n} | {r.status} | {note} |"
        )
    lines += ["", "## Files", ""]
    lines += [f"- `{p.name}`" for p in rep.written]
    for name, why in rep.skipped.items():
        lines.append(f"- {name}: not drawn — {why}")
    return "\n".join(lines) + "\n"


ALL_FIGURES = ("fig9a", "fig9b", "table1", "fig5", "fig7")


def figures_for(res: Results) -> tuple[str, ...]:
    """The experiment's ``figures`` when the experiment is known and lists some; else every figure (each is
    drawn only where the results hold its data)."""
    if res.experiment is not None and res.experiment.figures:
        return tuple(f for f in ALL_FIGURES if f in res.experiment.figures)
    return ALL_FIGURES


def build_report(results_dir: Path | str, out: Path | str | None = None) -> Report:
    """Write every CSV, figure and summary.md for ``results_dir`` into ``out`` (default results_dir/report)."""
    res = load_results(results_dir)
    out_dir = Path(out) if out is not None else Path(results_dir) / "report"
    out_dir.mkdir(parents=True, exist_ok=True)
    rep = Report(out=out_dir)
    rep.written.append(write_csv(out_dir / "cells.csv", cell_rows(res, tuple(res.metric_names)), CELL_COLUMNS))
    rep.written.append(write_csv(out_dir / "cost.csv", cost.method_rows(res), cost.METHOD_COLUMNS))
    rep.written.append(write_csv(out_dir / "cost_episodes.csv", cost.episode_rows(res), cost.EPISODE_COLUMNS))
    rep.capacity = capacity.cell_rows(res)
    rep.written.append(write_csv(out_dir / "capacity_violations.csv", rep.capacity, capacity.COLUMNS))
    wanted = figures_for(res)
    for name in ALL_FIGURES:
        if name not in wanted:
            rep.skipped[name] = f"not among experiment {res.experiment.name!r}'s figures"
    if "fig9a" in wanted:
        _fig9(res, out_dir, rep, "fig9a", FIG9A, "Fig. 9a — transport reward vs M", "transport reward R_tran")
    if "fig9b" in wanted:
        _fig9(
            res,
            out_dir,
            rep,
            "fig9b",
            FIG9B,
            "Fig. 9b — vertical handover probability (—) and all handovers (- -)",
            "probability per UAV-tick",
        )
    if "table1" in wanted:
        _table1(res, out_dir, rep)
    cases = fig5(res, out_dir, rep) if "fig5" in wanted else []
    topology = fig7(res, out_dir, rep) if "fig7" in wanted else {}
    _training_seeds(res, out_dir, rep)
    rep.claims = cl.evaluate_all(res, topology, cases)
    rep.written.append(write_csv(out_dir / "claims.csv", _claims_csv(rep.claims)))
    summary = out_dir / "summary.md"
    rep.written.append(summary)
    summary.write_text(summary_md(res, rep))
    (out_dir / "report.json").write_text(
        json.dumps(
            {
                "results": str(res.dir),
                "versions": dict(res.versions),
                "experiments": res.experiments,
                "files": [p.name for p in rep.written],
                "skipped": rep.skipped,
            },
            indent=2,
        )
        + "\n"
    )
    return rep
