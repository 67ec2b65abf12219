"""Every claim of the paper's evaluation (one table, ``CLAIMS``) and the rule that marks each one against a
sweep's results. The rule is documented in docs/results.md ("How a claim is marked"):

* **relative** (method vs baseline, e.g. +14 % transport efficiency): *reproduced* when the paired CI of
  the difference (same M and seed) excludes 0 on the claim's side **and** the paper's value is inside our
  CI of the relative difference or the effect is at least as large (CI upper end ≥ a positive paper
  value, lower end ≤ a negative one); otherwise *not reproduced*. ``absolute=True`` claims compare
  differences in the metric's unit (a relative change over a baseline of 0 % is undefined).
* **value** (Table I's numbers): *reproduced* when the paper's value is inside our 95 % CI of the mean.
* **order** (Fig. 9: "A is better than B at every M"): *reproduced* when at every M of Fig. 9 (5 … 30)
  that the results hold for both methods, the paired CI of A − B excludes 0 on A's better side.
* **trend** (Fig. 9a: "declines from M = 5 to 15"): *reproduced* when the CI of the difference of the two
  densities' means (independent samples: different scenarios) excludes 0 on the claimed side.
* **count** (Fig. 7: HAPS keeps 5 users, offloads 2 / 5): *reproduced* when every episode at that M shows
  exactly the paper's counts in the snapshot.
* **case** (Fig. 5's case study: "roll and pitch within ±15°", "average data rate between 1.15 and 1.20
  Gb/s"): *reproduced* when the named statistics of every case-study episode (``report.case_stats``) lie
  inside the paper's bounds.

A claim that is not reproduced and whose entry names a reason the paper's stated parameters cannot give
it (``not_reproducible``, e.g. docs/channel-model.md §10 for the 1.15–1.2 Gb/s) is marked *not
reproducible with the paper's parameters*. A claim whose methods, densities or metric are absent from the
results is *not evaluated* (never guessed).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict

from . import stats
from .results import METRICS, PROPOSED, Results

REPRODUCED = "reproduced"
NOT_REPRODUCED = "not reproduced"
NOT_REPRODUCIBLE = "not reproducible with the paper's parameters"
NOT_EVALUATED = "not evaluated"

BASELINES = ("ddqn-joint", "envelope-morl")
VARIANTS = ("no-memory", "no-meta")
ALL_METHODS = (PROPOSED, *VARIANTS, *BASELINES)
FIG9_M = (5, 10, 15, 20, 25, 30)

RATE_OUT_OF_REACH = (
    "docs/channel-model.md §10: with the paper's one-carrier TBS model and C_max = 100 Mb/s, M = 30 gives "
    "Σ R = 0.65–0.94 Gb/s (median 0.77) at the first tick; 1.15–1.2 Gb/s needs interference-free TBS links "
    "(bs_reuse_factor = 4), which the paper does not state"
)


class Claim(BaseModel):
    model_config = ConfigDict(frozen=True)

    id: str
    source: str  # where in the paper
    text: str  # the claim, in the paper's terms
    kind: Literal["relative", "value", "order", "trend", "count", "case"]
    metric: str | None = None  # a METRICS name
    method: str = PROPOSED  # relative/order: the method claimed better; value/trend: the method measured
    baseline: str | None = None  # relative/order: the method compared with
    paper_value: float | None = None  # relative: %, (absolute=True: the metric's unit); value: the metric's unit
    absolute: bool = False
    n_uavs: int | None = None  # value/relative: the M it applies to (None: every M, pooled over pairs)
    densities: tuple[int, int] | None = None  # trend: (from M, to M)
    direction: Literal["increase", "decrease"] | None = None  # trend
    counts: tuple[int, int] | None = None  # count: (HAPS users, TBS users) at n_uavs
    case_keys: tuple[str, ...] = ()  # case: report.case_stats keys that must lie inside ``bounds``
    bounds: tuple[float, float] | None = None  # case: [lo, hi]
    interpretation: str = ""  # how an ambiguous sentence is read
    not_reproducible: str | None = None


def _relative(cid: str, source: str, text: str, metric: str, method: str, baseline: str, value: float, **kw) -> Claim:
    return Claim(
        id=cid,
        source=source,
        text=text,
        kind="relative",
        metric=metric,
        method=method,
        baseline=baseline,
        paper_value=value,
        **kw,
    )


def _order(cid: str, source: str, text: str, metric: str, better: str, worse: str) -> Claim:
    return Claim(id=cid, source=source, text=text, kind="order", metric=metric, method=better, baseline=worse)


_ABSTRACT_READING = (
    "the abstract names no baseline or M: read as the proposed framework vs each learned baseline, "
    "relative difference of means over every (M, seed) pair of the results"
)
_T1 = "Table I (M = 30)"

CLAIMS: tuple[Claim, ...] = (
    # --- abstract: relative to "state-of-the-art baselines" ------------------------------------------------
    *(
        _relative(
            f"abs-{short}-{b}",
            "abstract",
            f"{what} vs {b}",
            metric,
            PROPOSED,
            b,
            value,
            interpretation=_ABSTRACT_READING,
        )
        for short, what, metric, value in (
            ("tran", "+14 % transportation efficiency", "transport_reward", 14.0),
            ("rate", "+25 % telecommunication throughput", "aggregate_rate_gbps", 25.0),
            ("coll", "−23 % collision rate", "collision_rate", -23.0),
        )
        for b in BASELINES
    ),
    # --- Table I: values at M = 30 ---------------------------------------------------------------------------
    *(
        Claim(
            id=f"t1-{short}-{method}",
            source=_T1,
            text=f"{label} of {method} = {value:g}{unit}",
            kind="value",
            metric=metric,
            method=method,
            paper_value=value,
            n_uavs=30,
            interpretation=reading,
            not_reproducible=RATE_OUT_OF_REACH if short == "rate" and value > 1.0 else None,
        )
        for short, label, metric, unit, reading, values in (
            (
                "coll",
                "collision rate",
                "collision_rate",
                "",
                "C_safe undefined in the paper: read as the fraction of UAVs in ≥ 1 collision (docs/metrics.md)",
                (0.07, 0.19, 0.08),
            ),
            (
                "rate",
                "average data rate",
                "aggregate_rate_gbps",
                " Gb/s",
                "the text calls 0.62 Gb/s 'aggregate network throughput': read as the sum over UAVs",
                (1.18, 1.15, 0.62),
            ),
            (
                "cv",
                "HAPS capacity violations",
                "haps_capacity_violation_pct",
                " %",
                "the text: 'violating C_max in 84.5 % of the time steps'",
                (0.0, 0.0, 84.5),
            ),
        )
        for method, value in zip((PROPOSED, "no-memory", "no-meta"), values, strict=True)
    ),
    # --- Table I: the ablations' effects ---------------------------------------------------------------------
    _relative(
        "t1-coll-memory",
        _T1,
        "removing memory raises the collision rate 0.07 → 0.19 (+171 %)",
        "collision_rate",
        "no-memory",
        PROPOSED,
        100.0 * (0.19 - 0.07) / 0.07,
        n_uavs=30,
    ),
    _relative(
        "t1-rate-meta",
        _T1,
        "removing the meta-controller cuts the data rate 1.18 → 0.62 Gb/s (−47 %)",
        "aggregate_rate_gbps",
        "no-meta",
        PROPOSED,
        100.0 * (0.62 - 1.18) / 1.18,
        n_uavs=30,
    ),
    _relative(
        "t1-cv-meta",
        _T1,
        "removing the meta-controller raises capacity violations 0 → 84.5 % of ticks (+84.5 points)",
        "haps_capacity_violation_pct",
        "no-meta",
        PROPOSED,
        84.5,
        absolute=True,
        n_uavs=30,
    ),
    # --- Fig. 9a: transport reward vs M ------------------------------------------------------------------
    *(
        _order(
            f"f9a-best-{o}",
            "Fig. 9a",
            f"proposed has a higher transport reward than {o} at every M",
            "transport_reward",
            PROPOSED,
            o,
        )
        for o in (*VARIANTS, *BASELINES)
    ),
    *(
        _order(
            f"f9a-{v}-{b}",
            "Fig. 9a",
            f"{v} has a higher transport reward than {b} at every M",
            "transport_reward",
            v,
            b,
        )
        for v in VARIANTS
        for b in BASELINES
    ),
    _order(
        "f9a-env-ddqn",
        "Fig. 9a",
        "envelope-morl has a higher transport reward than ddqn-joint at every M",
        "transport_reward",
        "envelope-morl",
        "ddqn-joint",
    ),
    *(
        Claim(
            id=f"f9a-{d}-{m}",
            source="Fig. 9a",
            text=f"{m}: transport reward {'declines' if d == 'down' else 'rises'} from M = {a} to M = {b}",
            kind="trend",
            metric="transport_reward",
            method=m,
            densities=(a, b),
            direction="decrease" if d == "down" else "increase",
            interpretation="'degrades from 5 to 15, then slightly increases and saturates': read as "
            "mean(M=15) < mean(M=5) and mean(M=30) > mean(M=15)",
        )
        for m in ALL_METHODS
        for d, a, b in (("down", 5, 15), ("up", 15, 30))
    ),
    # --- Fig. 9b: vertical handover probability vs M -------------------------------------------------------
    *(
        _order(
            f"f9b-lowest-{o}",
            "Fig. 9b",
            f"proposed has a lower vertical handover probability than {o} at every M",
            "vertical_handover_probability",
            PROPOSED,
            o,
        )
        for o in (*VARIANTS, *BASELINES)
    ),
    *(
        _order(
            f"f9b-ddqn-{o}",
            "Fig. 9b",
            f"ddqn-joint has the highest vertical handover probability: above {o} at every M",
            "vertical_handover_probability",
            o,
            "ddqn-joint",
        )
        for o in (*VARIANTS, "envelope-morl")
    ),
    # --- Fig. 7: association snapshots after the meta-controller's first decisions --------------------------
    *(
        Claim(
            id=f"f7-m{m}",
            source="Fig. 7",
            text=f"M = {m}: the HAPS serves {h} UAVs, {t} on the TBSs" + (" (offloaded)" if t else ""),
            kind="count",
            n_uavs=m,
            counts=(h, t),
        )
        for m, h, t in ((4, 4, 0), (7, 5, 2), (10, 5, 5))
    ),
    # --- Fig. 5: the 20 s case study ----------------------------------------------------------------------
    Claim(
        id="f5-attitude",
        source="Fig. 5",
        text="roll and pitch stay within ±15°",
        kind="case",
        case_keys=("max_abs_roll_deg", "max_abs_pitch_deg"),
        bounds=(0.0, 15.0),
    ),
    Claim(
        id="f5-rate",
        source="Fig. 5",
        text="the average data rate stays between 1.15 and 1.20 Gb/s",
        kind="case",
        case_keys=("aggregate_rate_gbps_min", "aggregate_rate_gbps_max"),
        bounds=(1.15, 1.20),
        interpretation="'Average Datarate' of the UAVs together (the text: 'sustains the aggregate system data "
        "rate'): the per-tick sum over the flying UAVs, every tick inside the band",
        not_reproducible=RATE_OUT_OF_REACH,
    ),
)


class ClaimResult(BaseModel):
    claim: Claim
    status: str
    ours: str = ""  # our number(s), mean [95 % CI]
    n: int = 0  # episodes or pairs behind it
    note: str = ""


def fmt(e: stats.Estimate, digits: int = 3, unit: str = "") -> str:
    """``mean [lo, hi]`` (``—`` when there is no estimate)."""
    if e.mean is None:
        return "—"

    def g(v: float | None) -> str:
        return "?" if v is None else f"{v:.{digits}g}"

    out = f"{g(e.mean)}{unit} [{g(e.lo)}, {g(e.hi)}]"
    return out + (f" ({e.flag})" if e.flag else "")


def _sign_ok(e: stats.Estimate, positive: bool) -> bool:
    if e.lo is None or e.hi is None:
        return False
    return e.lo > 0 if positive else e.hi < 0


def _missing(res: Results, c: Claim) -> str | None:
    methods = {c.method} | ({c.baseline} if c.baseline else set())
    absent = sorted(m for m in methods if m not in res.methods)
    if absent:
        return f"no episodes of {', '.join(absent)} in the results"
    if c.n_uavs is not None and c.kind != "count" and c.n_uavs not in res.densities:
        return f"no episodes at M = {c.n_uavs}"
    return None


def _evaluate_relative(res: Results, c: Claim) -> ClaimResult:
    assert c.metric and c.baseline and c.paper_value is not None
    a, b = res.paired(c.metric, c.method, c.baseline, c.n_uavs)
    if not a:
        return ClaimResult(claim=c, status=NOT_EVALUATED, note=f"no paired episodes with {c.metric}")
    absolute, rel = stats.paired_difference(a, b)
    positive = c.paper_value > 0
    unit = METRICS[c.metric].unit
    shown = absolute if c.absolute else rel
    ours = fmt(shown, unit=(" " + unit) if c.absolute else " %")
    if not c.absolute:
        ours += f"; Δ = {fmt(absolute)}"
    if not _sign_ok(absolute, positive):
        return ClaimResult(
            claim=c, status=NOT_REPRODUCED, ours=ours, n=len(a), note="paired CI does not support the sign"
        )
    if shown.lo is None or shown.hi is None:
        return ClaimResult(claim=c, status=NOT_REPRODUCED, ours=ours, n=len(a), note="relative CI undefined")
    large_enough = shown.hi >= c.paper_value if positive else shown.lo <= c.paper_value
    if large_enough:
        return ClaimResult(claim=c, status=REPRODUCED, ours=ours, n=len(a))
    return ClaimResult(claim=c, status=NOT_REPRODUCED, ours=ours, n=len(a), note="sign holds, effect smaller")


def _evaluate_value(res: Results, c: Claim) -> ClaimResult:
    assert c.metric and c.n_uavs is not None and c.paper_value is not None
    cell = res.cell(c.method, c.n_uavs)
    values = list(cell.values(c.metric).values()) if cell else []
    if not values:
        return ClaimResult(claim=c, status=NOT_EVALUATED, note=f"no episodes with {c.metric}")
    e = stats.mean_ci(values)
    inside = e.lo is not None and e.hi is not None and e.lo <= c.paper_value <= e.hi
    return ClaimResult(
        claim=c,
        status=REPRODUCED if inside else NOT_REPRODUCED,
        ours=fmt(e, unit=""),
        n=e.n,
        note="" if inside else "paper's value outside our CI",
    )


def _evaluate_order(res: Results, c: Claim) -> ClaimResult:
    assert c.metric and c.baseline
    higher = METRICS[c.metric].better != "lower"
    supported, parts, n = 0, [], 0
    common = [m for m in res.densities if m in FIG9_M and res.cell(c.method, m) and res.cell(c.baseline, m)]
    if not common:
        return ClaimResult(claim=c, status=NOT_EVALUATED, note="no density of Fig. 9 (M = 5 … 30) in the results")
    for m in common:
        a, b = res.paired(c.metric, c.method, c.baseline, m)
        if not a:
            continue
        d, _ = stats.paired_difference(a, b)
        ok = _sign_ok(d, higher)
        supported += ok
        n += len(a)
        parts.append(f"M={m}: Δ {fmt(d)}{'' if ok else ' ✗'}")
    if not parts:
        return ClaimResult(claim=c, status=NOT_EVALUATED, note=f"no paired episodes with {c.metric}")
    status = REPRODUCED if supported == len(parts) else NOT_REPRODUCED
    note = f"{supported}/{len(parts)} densities supported"
    if set(common) != set(FIG9_M):
        note += f" (densities present: {', '.join(map(str, common))})"
    return ClaimResult(claim=c, status=status, ours="; ".join(parts), n=n, note=note)


def _evaluate_trend(res: Results, c: Claim) -> ClaimResult:
    assert c.metric and c.densities and c.direction
    lo_m, hi_m = c.densities
    cells = [res.cell(c.method, m) for m in (lo_m, hi_m)]
    if any(x is None for x in cells):
        return ClaimResult(claim=c, status=NOT_EVALUATED, note=f"needs M = {lo_m} and M = {hi_m}")
    va, vb = (list(x.values(c.metric).values()) for x in cells)  # type: ignore[union-attr]
    if not va or not vb:
        return ClaimResult(claim=c, status=NOT_EVALUATED, note=f"no episodes with {c.metric}")
    d = stats.independent_difference(vb, va)  # mean(to) − mean(from)
    ok = _sign_ok(d, c.direction == "increase")
    return ClaimResult(
        claim=c,
        status=REPRODUCED if ok else NOT_REPRODUCED,
        ours=f"mean(M={hi_m}) − mean(M={lo_m}) = {fmt(d)}",
        n=len(va) + len(vb),
        note="" if ok else "CI of the difference does not support the direction",
    )


def _evaluate_count(c: Claim, topology: dict[int, list[tuple[int, int]]]) -> ClaimResult:
    assert c.n_uavs is not None and c.counts is not None
    snaps = topology.get(c.n_uavs, [])
    if not snaps:
        return ClaimResult(claim=c, status=NOT_EVALUATED, note=f"no uav_series.csv snapshot at M = {c.n_uavs}")
    match = sum(tuple(s) == tuple(c.counts) for s in snaps)
    shown = ", ".join(f"HAPS {h} / TBS {t}" for h, t in snaps[:5]) + (" …" if len(snaps) > 5 else "")
    return ClaimResult(
        claim=c,
        status=REPRODUCED if match == len(snaps) else NOT_REPRODUCED,
        ours=shown,
        n=len(snaps),
        note=f"{match}/{len(snaps)} episodes match",
    )


def _evaluate_case(c: Claim, cases: list[dict]) -> ClaimResult:
    assert c.bounds is not None
    if not cases:
        return ClaimResult(claim=c, status=NOT_EVALUATED, note="no case-study episode with uav_series.csv")
    lo, hi = c.bounds
    inside = [all(lo <= case[k] <= hi for k in c.case_keys) for case in cases]
    shown = "; ".join(f"M={case['n_uavs']}: " + ", ".join(f"{k} {case[k]:.3g}" for k in c.case_keys) for case in cases)
    ok = all(inside)
    return ClaimResult(
        claim=c,
        status=REPRODUCED if ok else NOT_REPRODUCED,
        ours=shown,
        n=len(cases),
        note=f"{sum(inside)}/{len(cases)} episodes inside [{lo:g}, {hi:g}]",
    )


def evaluate(
    c: Claim,
    res: Results,
    topology: dict[int, list[tuple[int, int]]] | None = None,
    cases: list[dict] | None = None,
) -> ClaimResult:
    """Mark one claim against the results (``topology``: M → (HAPS users, TBS users) per Fig. 7 episode;
    ``cases``: report.case_stats of each Fig. 5 case-study episode)."""
    if c.kind == "count":
        r = _evaluate_count(c, topology or {})
    elif c.kind == "case":
        r = _evaluate_case(c, cases or [])
    elif (why := _missing(res, c)) is not None:
        r = ClaimResult(claim=c, status=NOT_EVALUATED, note=why)
    elif c.kind == "relative":
        r = _evaluate_relative(res, c)
    elif c.kind == "value":
        r = _evaluate_value(res, c)
    elif c.kind == "order":
        r = _evaluate_order(res, c)
    else:
        r = _evaluate_trend(res, c)
    if r.status == NOT_REPRODUCED and c.not_reproducible:
        r = r.model_copy(update={"status": NOT_REPRODUCIBLE, "note": f"{r.note}; {c.not_reproducible}"})
    return r


def evaluate_all(
    res: Results, topology: dict[int, list[tuple[int, int]]] | None = None, cases: list[dict] | None = None
) -> list[ClaimResult]:
    return [evaluate(c, res, topology, cases) for c in CLAIMS]
