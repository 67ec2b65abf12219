"""A learned baseline over several training seeds: each seed's numbers, and the seeds pooled.

A learned policy is one draw of its training: another training seed gives another policy, and a comparison
against one checkpoint is a comparison against that draw. The method ``<base>-s<S>``
(:func:`skylane.lab.methods.training_seed_of`) flies ``<base>``'s shipped checkpoint of training seed S;
``<base>`` itself is training seed 0. Where a sweep's results hold at least two training seeds of a method,
the report pools them (``training_seeds.csv``, ``training_seeds.png`` and a section of ``summary.md``):

* per (method, M, metric) and over every M at once (``n_uavs = all``, the (M, seed) pairs): each training
  seed's mean over the episodes that every one of its training seeds flew, the mean over the training seeds
  and its 95 % CI by the crossed bootstrap of :func:`skylane.lab.stats.crossed_mean_ci` (training seeds and
  episodes both resampled: the training seeds fly the same missions, so the two are crossed);
* the paired difference from ``proposed`` (the same (M, seed) missions), per training seed and pooled the
  same way, over the episodes that ``proposed`` and every training seed flew.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from . import stats
from .methods import training_seed_of
from .results import PROPOSED, Results

COLUMNS = (
    "method",
    "training_seeds",
    "n_uavs",
    "metric",
    "n",
    "seed_means",
    "mean",
    "ci_lo",
    "ci_hi",
    "seed_min",
    "seed_max",
    "flag",
    "n_paired",
    "diff_vs_proposed_by_seed",
    "diff_vs_proposed",
    "diff_ci_lo",
    "diff_ci_hi",
    "diff_flag",
)
#: The metrics of the summary's table (the CSV has every metric of the results).
SUMMARY_METRICS = (
    "transport_reward",
    "telecom_reward",
    "vertical_handover_probability",
    "collision_rate",
    "mission_completion",
)


def families(res: Results) -> dict[str, dict[int, str]]:
    """base method → {training seed: method name} for every method of the results with ≥ 2 training seeds."""
    out: dict[str, dict[int, str]] = {}
    for name in res.methods:
        base, seed = training_seed_of(name)
        out.setdefault(base, {})[seed] = name
    return {b: dict(sorted(s.items())) for b, s in out.items() if len(s) >= 2}


def _values(res: Results, method: str, metric: str, n_uavs: list[int]) -> dict[tuple[int, int], float]:
    """(M, seed) → the metric's value, over the cells of ``method`` at ``n_uavs``."""
    out = {}
    for m in n_uavs:
        cell = res.cell(method, m)
        if cell is not None:
            out.update({(m, seed): v for seed, v in cell.values(metric).items()})
    return out


def _g(v: float | None) -> str:
    return "" if v is None else repr(float(v))


def family_rows(res: Results, base: str, seeds: dict[int, str], metric: str) -> list[dict]:
    """The CSV rows of one method's training seeds for one metric: one per M and one over every M."""
    rows = []
    for label, ms in [*((str(m), [m]) for m in res.densities), ("all", res.densities)]:
        by_seed = [_values(res, name, metric, ms) for name in seeds.values()]
        keys = sorted(set.intersection(*(set(v) for v in by_seed)))
        if not keys:
            continue
        table = np.asarray([[v[k] for k in keys] for v in by_seed])
        est = stats.crossed_mean_ci(table)
        means = table.mean(axis=1)
        row = {
            "method": base,
            "training_seeds": ",".join(map(str, seeds)),
            "n_uavs": label,
            "metric": metric,
            "n": len(keys),
            "seed_means": "|".join(repr(float(x)) for x in means),
            "mean": _g(est.mean),
            "ci_lo": _g(est.lo),
            "ci_hi": _g(est.hi),
            "seed_min": repr(float(means.min())),
            "seed_max": repr(float(means.max())),
            "flag": est.flag,
        }
        ref = _values(res, PROPOSED, metric, ms)  # never one of the family: proposed flies no joint checkpoint
        paired = [k for k in keys if k in ref]
        if paired:
            diff = np.asarray([[v[k] - ref[k] for k in paired] for v in by_seed])
            d = stats.crossed_mean_ci(diff)
            row |= {
                "n_paired": len(paired),
                "diff_vs_proposed_by_seed": "|".join(repr(float(x)) for x in diff.mean(axis=1)),
                "diff_vs_proposed": _g(d.mean),
                "diff_ci_lo": _g(d.lo),
                "diff_ci_hi": _g(d.hi),
                "diff_flag": d.flag,
            }
        rows.append(row)
    return rows


def rows(res: Results) -> list[dict]:
    """Every CSV row: each family of training seeds × every metric of the results."""
    return [
        r
        for base, seeds in families(res).items()
        for metric in res.metric_names
        for r in family_rows(res, base, seeds, metric)
    ]


def estimates_by_m(csv_rows: list[dict], base: str, metric: str) -> dict[int, stats.Estimate]:
    """M → the pooled estimate of ``base`` for ``metric`` (the figure's points)."""
    out = {}
    for r in csv_rows:
        if r["method"] == base and r["metric"] == metric and r["n_uavs"] != "all" and r["mean"] != "":
            out[int(r["n_uavs"])] = stats.Estimate(
                mean=float(r["mean"]), lo=float(r["ci_lo"]), hi=float(r["ci_hi"]), n=int(r["n"]), flag=r["flag"]
            )
    return out


def figure(
    path: Path,
    res: Results,
    csv_rows: list[dict],
    label: Callable[[str], str],
    metric: str,
    reference: dict[int, stats.Estimate],
) -> Path | None:
    """``metric`` vs M: each family's training seeds pooled (crossed-bootstrap CI), and ``reference`` (M →
    ``proposed``'s episode estimate; may be empty) beside them; None when no family has the metric."""
    from . import figures

    pooled = []
    for k, (base, seeds) in enumerate(families(res).items(), start=1):
        est = estimates_by_m(csv_rows, base, metric)
        if est:
            pooled.append((f"{label(base)} — training seeds {', '.join(map(str, seeds))} pooled", est, k, "-"))
    if not pooled:
        return None
    lines = [(label(PROPOSED), reference, 0, "-"), *pooled] if reference else pooled
    spec_label = metric.replace("_", " ")
    return figures.metric_vs_m(
        path,
        lines,
        title=f"{spec_label} vs M — learned baselines over their training seeds (CI: seeds × episodes)",
        ylabel=spec_label,
    )


def summary_lines(csv_rows: list[dict], label: Callable[[str], str]) -> list[str]:
    """The summary's section: every M pooled, per family and metric."""
    pooled = [r for r in csv_rows if r["n_uavs"] == "all" and r["metric"] in SUMMARY_METRICS]
    if not pooled:
        return []

    def g(v: str) -> str:
        return "—" if v == "" else f"{float(v):.4g}"

    lines = [
        "## Training seeds",
        "",
        "Learned baselines flown from several training seeds' checkpoints, every M pooled ((M, seed) pairs flown "
        "by every training seed); CI: crossed bootstrap over training seeds and episodes; Δ: paired by (M, seed) "
        "against `proposed`.",
        "",
        "| method | training seeds | metric | n | per seed | pooled [95 % CI] | Δ vs proposed per seed | "
        "Δ pooled [95 % CI] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in pooled:
        per = ", ".join(g(x) for x in r["seed_means"].split("|"))
        dper = ", ".join(g(x) for x in r.get("diff_vs_proposed_by_seed", "").split("|") if x) or "—"
        dpool = (
            f"{g(r['diff_vs_proposed'])} [{g(r['diff_ci_lo'])}, {g(r['diff_ci_hi'])}]"
            if r.get("diff_vs_proposed", "") != ""
            else "—"
        )
        lines.append(
            f"| {label(r['method'])} | {r['training_seeds']} | {r['metric']} | {r['n']} | {per} | "
            f"{g(r['mean'])} [{g(r['ci_lo'])}, {g(r['ci_hi'])}] | {dper} | {dpool} |"
        )
    return lines
