"""HAPS capacity violations as tick counts per (method, M): ``capacity_violations.csv`` of
``skylane lab report`` and its table in ``summary.md`` (definitions in docs/metrics.md).

``haps_capacity_violation_pct`` (metrics.json) is the share of an episode's ticks whose HAPS load ℓ exceeds
C_max; cells.csv averages it over episodes. This module counts instead: a cell's **violating ticks** are
the sum over its ok episodes of ``round(haps_capacity_violation_pct × ticks / 100)`` (the sim computes the
share as 100 × violating ticks / ticks, so the product is that integer; a record where it is not within
1e-6 of one is counted as missing), over the cell's **ticks** (the sum of ``ticks``). Their ratio is the
pooled share of ticks, which equals the mean of the episodes' shares when every episode has the same
number of ticks.

Where every counted episode of the cell has its ``ticks.csv`` (and ``scenario.json`` for the quota), the
violating ticks are also split by what happened in the tick (columns ``haps_violation``, ``haps_action``,
``all_handovers``, ``haps_users``): with a meta-controller decision (any ``haps_action``), with a serving-node
change of any UAV (``all_handovers`` > 0), and with the HAPS at its user quota Q_H
(``haps_users`` ≥ the scenario's ``channel.quota_per_node``). Otherwise those columns are empty.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

from .records import EpisodeRecord
from .results import ReportError, Results

PCT_KEY = "haps_capacity_violation_pct"
TICKS_FILE = "ticks.csv"
SCENARIO_FILE = "scenario.json"
TICK_NEEDS = ("haps_violation", "haps_action", "all_handovers", "haps_users")

COLUMNS = (
    "method",
    "n_uavs",
    "episodes",
    "n_missing",
    "violating_ticks",
    "ticks",
    "violating_pct_of_ticks",
    "episodes_with_ticks_csv",
    "violating_with_haps_decision",
    "violating_with_handover",
    "violating_at_haps_quota",
)


def violating_ticks(rec: EpisodeRecord) -> tuple[int, int] | None:
    """(violating ticks, ticks) of one episode from its metrics; None when the record lacks them or the
    share is not a whole number of its ticks."""
    pct, ticks = rec.metrics.get(PCT_KEY), rec.metrics.get("ticks")
    if isinstance(pct, bool) or not isinstance(pct, int | float) or not math.isfinite(pct):
        return None
    if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks <= 0:
        return None
    k = pct * ticks / 100.0
    if abs(k - round(k)) > 1e-6:
        return None
    return round(k), ticks


@dataclass
class TickSplit:
    """What the violating ticks of one episode's ticks.csv had in the same tick."""

    violating: int = 0
    with_haps_decision: int = 0
    with_handover: int = 0
    at_quota: int = 0


def split_ticks(path: Path, quota: int) -> TickSplit:
    """Count the violating ticks of ``path`` (a ticks.csv) by what else happened in the tick."""
    out = TickSplit()
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in TICK_NEEDS if c not in (reader.fieldnames or ())]
        if missing:
            raise ReportError(f"{path}: missing column(s) {', '.join(missing)}")
        for line_no, row in enumerate(reader, 2):
            try:
                if int(row["haps_violation"]) == 0:
                    continue
                out.violating += 1
                out.with_haps_decision += bool((row["haps_action"] or "").strip())
                out.with_handover += int(row["all_handovers"]) > 0
                out.at_quota += int(row["haps_users"]) >= quota
            except (TypeError, ValueError):
                raise ReportError(f"{path}:{line_no}: not a ticks.csv row") from None
    return out


def _quota(res: Results, rec: EpisodeRecord) -> int | None:
    from skylane.schemas import ScenarioConfig

    p = res.artifact(rec, SCENARIO_FILE)
    if p is None:
        return None
    try:
        return ScenarioConfig.model_validate_json(p.read_text()).episode_channel().quota_per_node
    except ValueError as exc:
        raise ReportError(f"{p}: not a scenario ({str(exc).splitlines()[0]})") from None


def cell_row(res: Results, method: str, n_uavs: int) -> dict[str, str | int]:
    cell = res.cell(method, n_uavs)
    assert cell is not None
    counted = [(rec, c) for rec in cell.ok.values() if (c := violating_ticks(rec)) is not None]
    v, t = sum(c[0] for _, c in counted), sum(c[1] for _, c in counted)
    row: dict[str, str | int] = {
        "method": method,
        "n_uavs": n_uavs,
        "episodes": len(counted),
        "n_missing": len(cell.ok) - len(counted),
        "violating_ticks": v if counted else "",
        "ticks": t if counted else "",
        "violating_pct_of_ticks": repr(100.0 * v / t) if t else "",
        "episodes_with_ticks_csv": 0,
        "violating_with_haps_decision": "",
        "violating_with_handover": "",
        "violating_at_haps_quota": "",
    }
    splits = []
    for rec, (k, _) in counted:
        p = res.artifact(rec, TICKS_FILE)
        if p is None or (quota := _quota(res, rec)) is None:
            continue
        s = split_ticks(p, quota) if k else TickSplit()  # nothing to split: the file is not read
        if s.violating != k:
            raise ReportError(f"{p}: {s.violating} ticks with haps_violation, its metrics.json's share says {k}")
        splits.append(s)
    row["episodes_with_ticks_csv"] = len(splits)
    if counted and len(splits) == len(counted):
        row.update(
            violating_with_haps_decision=sum(s.with_haps_decision for s in splits),
            violating_with_handover=sum(s.with_handover for s in splits),
            violating_at_haps_quota=sum(s.at_quota for s in splits),
        )
    return row


def cell_rows(res: Results) -> list[dict]:
    return [cell_row(res, method, n) for n in res.densities for method in res.methods if res.cell(method, n)]


def summary_lines(rows: list[dict], label) -> list[str]:
    """The table of summary.md. ``label(method)`` names the method."""
    lines = [
        "## HAPS capacity violations (ticks with load ℓ > C_max, summed over a cell's ok episodes)",
        "",
        "Violating ticks / ticks per cell (docs/metrics.md, 'HAPS capacity violations in ticks'); of the "
        "violating ticks, those with a meta-controller decision, with a serving-node change and with the HAPS "
        "at its user quota, where every counted episode has its ticks.csv ('—' otherwise).",
        "",
        "| method | M | episodes | violating ticks / ticks | % of ticks | with HAPS decision | with handover "
        "| HAPS at quota |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        share = f"{r['violating_ticks']:,} / {r['ticks']:,}".replace(",", " ") if r["episodes"] else "missing"
        pct = f"{float(r['violating_pct_of_ticks']):.2f} %" if r["violating_pct_of_ticks"] != "" else "—"
        split = [str(r[k]) if r[k] != "" else "—" for k in COLUMNS[-3:]]
        lines.append(f"| {label(r['method'])} | {r['n_uavs']} | {r['episodes']} | {share} | {pct} | " +
                     " | ".join(split) + " |")  # fmt: skip
    return lines
