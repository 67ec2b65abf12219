"""What a sweep's episodes cost: model calls, prompt / generated tokens, wall time and fallback rate, per
episode and per (method, M) — the cost columns of ``skylane lab report`` (``cost_episodes.csv``,
``cost.csv`` and the cost table of ``summary.md``).

Sources, per episode record: ``wall_s`` and ``cpu_s`` (the worker's), ``llm`` (what the episode's LLM tiers
cost, counted by :mod:`skylane.cognition.usage` around the episode: outcomes, fallbacks, model calls,
replayed exchanges, prompt / cached / generated tokens, LLM wall time) and ``metrics.decision_outcomes``
(every directive by source, rule ones included), from which the fallback rate per tier is the share of
directives that came from a safe fallback (for the HAPS tier this includes the sim's Idle stand-ins for
directives haps-meta did not deliver). A record from before ``llm`` was counted leaves those columns
empty, never zero; a rule-based tier has zero model calls.
"""

from __future__ import annotations

from .records import EpisodeRecord
from .results import Results

TIERS = ("uav", "haps")
#: Per-tier counters of EpisodeRecord.llm shown in the CSVs (skylane.cognition.usage.FIELDS).
LLM_FIELDS = ("model_calls", "replayed", "prompt_tokens", "cached_tokens", "completion_tokens", "latency_s")

EPISODE_COLUMNS = (
    "method",
    "n_uavs",
    "seed",
    "status",
    "wall_s",
    "cpu_s",
    *(f"{t}_{k}" for t in TIERS for k in ("decisions", "fallbacks", "fallback_rate", *LLM_FIELDS)),
)
METHOD_COLUMNS = (
    "method",
    "n_uavs",
    "episodes",
    "episodes_counted",
    "wall_s_mean",
    "wall_s_total",
    "cpu_s_mean",
    *(
        f"{t}_{k}"
        for t in TIERS
        for k in (
            "decisions",
            "fallback_rate",
            "model_calls",
            "model_calls_per_episode",
            "prompt_tokens_per_episode",
            "cached_tokens_per_episode",
            "completion_tokens_per_episode",
            "llm_latency_s_per_decision",
        )
    ),
)


def _decisions(rec: EpisodeRecord, tier: str) -> tuple[int, int]:
    """(directives, of them from a fallback) of one tier, from metrics.decision_outcomes."""
    counts = (rec.metrics.get("decision_outcomes") or {}).get(tier) or {}
    return sum(int(v) for v in counts.values()), int(counts.get("fallback", 0))


def episode_row(method: str, n_uavs: int, seed: int, rec: EpisodeRecord) -> dict:
    row: dict = {
        "method": method,
        "n_uavs": n_uavs,
        "seed": seed,
        "status": rec.status,
        "wall_s": round(rec.wall_s, 3),
        "cpu_s": "" if rec.cpu_s is None else round(rec.cpu_s, 3),
    }
    for t in TIERS:
        n, fb = _decisions(rec, t)
        row[f"{t}_decisions"] = n
        row[f"{t}_fallbacks"] = fb
        row[f"{t}_fallback_rate"] = round(fb / n, 4) if n else ""
        used = None if rec.llm is None else rec.llm.get(t, {})
        for k in LLM_FIELDS:
            row[f"{t}_{k}"] = "" if used is None else used.get(k, 0)
    return row


def episode_rows(res: Results) -> list[dict]:
    """One row per episode (ok and failed), in cell order then seed order."""
    rows = []
    for (method, n_uavs), cell in res.cells.items():
        recs = {**cell.failed, **cell.ok}
        rows += [episode_row(method, n_uavs, s, recs[s]) for s in sorted(recs)]
    return rows


def method_rows(res: Results) -> list[dict]:
    """One row per (method, M) over its ok episodes: totals and means per episode; ``episodes_counted`` of
    them carry the LLM counters (older records do not)."""
    rows = []
    for (method, n_uavs), cell in res.cells.items():
        recs = list(cell.ok.values())
        counted = [r for r in recs if r.llm is not None]
        n = len(recs)
        row: dict = {
            "method": method,
            "n_uavs": n_uavs,
            "episodes": n,
            "episodes_counted": len(counted),
            "wall_s_mean": round(sum(r.wall_s for r in recs) / n, 3) if n else "",
            "wall_s_total": round(sum(r.wall_s for r in recs), 3),
            "cpu_s_mean": _mean([r.cpu_s for r in recs if r.cpu_s is not None]),
        }
        for t in TIERS:
            dec = [_decisions(r, t) for r in recs]
            total, fb = sum(d for d, _ in dec), sum(f for _, f in dec)
            row[f"{t}_decisions"] = total
            row[f"{t}_fallback_rate"] = round(fb / total, 4) if total else ""
            used = [r.llm.get(t, {}) for r in counted]
            calls = sum(u.get("model_calls", 0) for u in used)
            row[f"{t}_model_calls"] = calls if counted else ""
            for k in ("model_calls", "prompt_tokens", "cached_tokens", "completion_tokens"):
                row[f"{t}_{k}_per_episode"] = _mean([u.get(k, 0) for u in used])
            outcomes = sum(u.get("outcomes", 0) for u in used)
            lat = sum(u.get("latency_s", 0.0) for u in used)
            row[f"{t}_llm_latency_s_per_decision"] = round(lat / outcomes, 4) if outcomes else ""
        rows.append(row)
    return rows


def _mean(xs: list[float]) -> float | str:
    return round(sum(xs) / len(xs), 3) if xs else ""


def _cell(v: object) -> str:
    if v == "" or v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:,.0f}"
    return f"{v:,}" if isinstance(v, int) else str(v)


def summary_lines(res: Results, label) -> list[str]:
    """The cost table of summary.md: one line per (method, M). ``label(method)`` names the method."""
    lines = [
        "## Cost (per method and M, means per ok episode)",
        "",
        "Model calls and tokens as the LLM servers reported them (skylane.cognition.usage); fallback rate = "
        "directives from a safe fallback / all directives of the tier (metrics.json decision_outcomes). "
        "'—': not counted (a tier without decisions, or records from before the counters).",
        "",
        "| method | M | episodes | wall s | UAV model calls | UAV prompt tokens (cached) | UAV generated tokens "
        "| UAV fallback rate | HAPS model calls | HAPS prompt tokens (cached) | HAPS generated tokens "
        "| HAPS fallback rate |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in method_rows(res):
        cols = [label(r["method"]), str(r["n_uavs"]), str(r["episodes"]), _cell(r["wall_s_mean"])]
        for t in TIERS:
            cached = r[f"{t}_cached_tokens_per_episode"]
            prompt = _cell(r[f"{t}_prompt_tokens_per_episode"])
            cols += [
                _cell(r[f"{t}_model_calls_per_episode"]),
                prompt + (f" ({_cell(cached)})" if cached != "" else ""),
                _cell(r[f"{t}_completion_tokens_per_episode"]),
                _cell(r[f"{t}_fallback_rate"]),
            ]
        lines.append("| " + " | ".join(cols) + " |")
    return lines
