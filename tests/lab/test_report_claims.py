"""The claims rule (skylane.lab.claims) on hand cases with known outcomes."""

from __future__ import annotations

from pathlib import Path

import pytest

from skylane.lab import claims as cl
from skylane.lab.results import load_results

from .hand_results import write_results


def _results(tmp_path: Path, values: dict[tuple[str, int], list[dict]]):
    """values[(method, M)] = per-seed metrics dicts (seed = index)."""
    episodes = {(method, m, seed): met for (method, m), per in values.items() for seed, met in enumerate(per)}
    return load_results(write_results(tmp_path, episodes))


def _claim(**kw) -> cl.Claim:
    base = {"id": "x", "source": "test", "text": "t"}
    return cl.Claim(**(base | kw))


def _tran(values: list[float]) -> list[dict]:
    return [{"transport_reward": v} for v in values]


BASE = [1.0, 1.1, 0.9, 1.05, 0.95, 1.2, 0.8, 1.0]


@pytest.mark.parametrize(
    ("factor", "status"),
    [
        (1.14, cl.REPRODUCED),  # the paper's +14 % exactly
        (1.30, cl.REPRODUCED),  # a larger effect
        (1.05, cl.NOT_REPRODUCED),  # the sign holds, the effect is smaller
        (0.90, cl.NOT_REPRODUCED),  # the opposite sign
    ],
)
def test_relative_claim(tmp_path: Path, factor: float, status: str) -> None:
    res = _results(
        tmp_path,
        {
            ("proposed", 10): _tran([factor * v + 0.001 * i for i, v in enumerate(BASE)]),
            ("ddqn-joint", 10): _tran(BASE),
        },
    )
    c = _claim(kind="relative", metric="transport_reward", method="proposed", baseline="ddqn-joint", paper_value=14)
    r = cl.evaluate(c, res)
    assert r.status == status, r
    assert r.n == len(BASE)


def test_negative_relative_claim_on_collision_rates(tmp_path: Path) -> None:
    base = [0.2, 0.1, 0.3, 0.2, 0.1, 0.3, 0.2, 0.2]
    res = _results(
        tmp_path,
        {
            ("proposed", 30): [{"collision_rate": 0.7 * v} for v in base],  # −30 %: at least as large as −23 %
            ("envelope-morl", 30): [{"collision_rate": v} for v in base],
        },
    )
    c = _claim(kind="relative", metric="collision_rate", method="proposed", baseline="envelope-morl", paper_value=-23)
    assert cl.evaluate(c, res).status == cl.REPRODUCED


def test_absolute_difference_claim_over_a_zero_baseline(tmp_path: Path) -> None:
    res = _results(
        tmp_path,
        {
            ("proposed", 30): [{"haps_capacity_violation_pct": 0.0}] * 4,
            ("no-meta", 30): [{"haps_capacity_violation_pct": v} for v in (80.0, 85.0, 90.0, 83.0)],
        },
    )
    c = next(c for c in cl.CLAIMS if c.id == "t1-cv-meta")
    r = cl.evaluate(c, res)
    assert r.status == cl.REPRODUCED, r  # +84.5 points inside [80.75, 87.5]-ish


def test_value_claim_inside_and_outside_the_ci(tmp_path: Path) -> None:
    res = _results(
        tmp_path,
        {
            ("proposed", 30): [{"collision_rate": v} for v in (0.05, 0.06, 0.07, 0.08, 0.09)],
            ("no-memory", 30): [{"collision_rate": v} for v in (0.05, 0.06, 0.07, 0.08, 0.09)],
        },
    )
    ok = next(c for c in cl.CLAIMS if c.id == "t1-coll-proposed")
    bad = next(c for c in cl.CLAIMS if c.id == "t1-coll-no-memory")  # 0.19, outside [0.058, 0.082]
    assert cl.evaluate(ok, res).status == cl.REPRODUCED
    assert cl.evaluate(bad, res).status == cl.NOT_REPRODUCED
    nometa = next(c for c in cl.CLAIMS if c.id == "t1-coll-no-meta")
    r = cl.evaluate(nometa, res)
    assert r.status == cl.NOT_EVALUATED and "no-meta" in r.note


def test_a_value_the_paper_parameters_cannot_give_is_marked_not_reproducible(tmp_path: Path) -> None:
    res = _results(tmp_path, {("proposed", 30): [{"aggregate_rate_gbps": v} for v in (0.7, 0.75, 0.8, 0.78)]})
    c = next(c for c in cl.CLAIMS if c.id == "t1-rate-proposed")
    r = cl.evaluate(c, res)
    assert r.status == cl.NOT_REPRODUCIBLE and "channel-model.md" in r.note
    # ... unless our numbers do reach it (then the rule says reproduced)
    res2 = _results(tmp_path, {("proposed", 30): [{"aggregate_rate_gbps": v} for v in (1.1, 1.2, 1.25, 1.15)]})
    assert cl.evaluate(c, res2).status == cl.REPRODUCED


def test_order_claim_needs_every_density(tmp_path: Path) -> None:
    better = {("proposed", m): _tran([v + 0.5 for v in BASE]) for m in (5, 10)}
    worse = {("no-meta", 5): _tran(BASE), ("no-meta", 10): _tran([v + 0.6 for v in BASE])}  # M=10: no-meta ahead
    res = _results(tmp_path, better | worse)
    c = next(c for c in cl.CLAIMS if c.id == "f9a-best-no-meta")
    r = cl.evaluate(c, res)
    assert r.status == cl.NOT_REPRODUCED and r.note.startswith("1/2 densities")
    res2 = _results(tmp_path, better | {("no-meta", m): _tran(BASE) for m in (5, 10)})
    assert cl.evaluate(c, res2).status == cl.REPRODUCED
    small = _results(tmp_path, {("proposed", 2): _tran([v + 0.5 for v in BASE]), ("no-meta", 2): _tran(BASE)})
    assert cl.evaluate(c, small).status == cl.NOT_EVALUATED  # M = 2 is not one of Fig. 9's densities


def test_order_claim_on_a_lower_is_better_metric(tmp_path: Path) -> None:
    ho = [0.01, 0.02, 0.015, 0.012, 0.018]
    res = _results(
        tmp_path,
        {
            ("proposed", 5): [{"vertical_handover_probability": v} for v in ho],
            ("no-memory", 5): [{"vertical_handover_probability": v + 0.005} for v in ho],
        },
    )
    c = next(c for c in cl.CLAIMS if c.id == "f9b-lowest-no-memory")
    assert cl.evaluate(c, res).status == cl.REPRODUCED


def test_trend_claims(tmp_path: Path) -> None:
    res = _results(
        tmp_path,
        {
            ("proposed", 5): _tran([v + 1.0 for v in BASE]),
            ("proposed", 15): _tran(BASE),
            ("proposed", 30): _tran(BASE),  # flat after 15: no rise
        },
    )
    down = next(c for c in cl.CLAIMS if c.id == "f9a-down-proposed")
    up = next(c for c in cl.CLAIMS if c.id == "f9a-up-proposed")
    assert cl.evaluate(down, res).status == cl.REPRODUCED
    assert cl.evaluate(up, res).status == cl.NOT_REPRODUCED


def test_count_claims_from_snapshots() -> None:
    c = next(c for c in cl.CLAIMS if c.id == "f7-m7")
    res = None  # counts need no records
    assert cl.evaluate(c, res, {7: [(5, 2), (5, 2)]}).status == cl.REPRODUCED  # type: ignore[arg-type]
    r = cl.evaluate(c, res, {7: [(5, 2), (6, 1)]})  # type: ignore[arg-type]
    assert r.status == cl.NOT_REPRODUCED and r.note == "1/2 episodes match"
    assert cl.evaluate(c, res, {}).status == cl.NOT_EVALUATED  # type: ignore[arg-type]


def test_claims_with_an_absent_baseline_are_not_evaluated(tmp_path: Path) -> None:
    res = _results(tmp_path, {("proposed", 10): _tran(BASE)})
    for c in cl.CLAIMS:
        if c.baseline in cl.BASELINES:
            assert cl.evaluate(c, res).status == cl.NOT_EVALUATED


def test_claim_table_is_complete_and_unique() -> None:
    ids = [c.id for c in cl.CLAIMS]
    assert len(ids) == len(set(ids))
    values = {c.id: c.paper_value for c in cl.CLAIMS}
    assert values["abs-tran-ddqn-joint"] == 14 and values["abs-rate-envelope-morl"] == 25
    assert values["abs-coll-ddqn-joint"] == -23
    assert (values["t1-coll-proposed"], values["t1-coll-no-memory"], values["t1-coll-no-meta"]) == (0.07, 0.19, 0.08)
    assert (values["t1-rate-proposed"], values["t1-rate-no-memory"], values["t1-rate-no-meta"]) == (1.18, 1.15, 0.62)
    assert (values["t1-cv-proposed"], values["t1-cv-no-memory"], values["t1-cv-no-meta"]) == (0.0, 0.0, 84.5)
    counts = {c.n_uavs: c.counts for c in cl.CLAIMS if c.kind == "count"}
    assert counts == {4: (4, 0), 7: (5, 2), 10: (5, 5)}
    assert {c.source for c in cl.CLAIMS} >= {"abstract", "Table I (M = 30)", "Fig. 9a", "Fig. 9b", "Fig. 7"}


def test_case_claims_from_case_study_statistics() -> None:
    att = next(c for c in cl.CLAIMS if c.id == "f5-attitude")
    rate = next(c for c in cl.CLAIMS if c.id == "f5-rate")
    calm = {"n_uavs": 2, "max_abs_roll_deg": 12.0, "max_abs_pitch_deg": 9.0}
    wild = {"n_uavs": 3, "max_abs_roll_deg": 16.0, "max_abs_pitch_deg": 9.0}
    assert cl.evaluate(att, None, cases=[calm]).status == cl.REPRODUCED  # type: ignore[arg-type]
    r = cl.evaluate(att, None, cases=[calm, wild])  # type: ignore[arg-type]
    assert r.status == cl.NOT_REPRODUCED and r.note.startswith("1/2 episodes")
    band = {"n_uavs": 3, "aggregate_rate_gbps_min": 1.16, "aggregate_rate_gbps_max": 1.19}
    low = {"n_uavs": 2, "aggregate_rate_gbps_min": 0.3, "aggregate_rate_gbps_max": 0.5}
    assert cl.evaluate(rate, None, cases=[band]).status == cl.REPRODUCED  # type: ignore[arg-type]
    assert cl.evaluate(rate, None, cases=[low]).status == cl.NOT_REPRODUCIBLE  # type: ignore[arg-type]
    assert cl.evaluate(rate, None, cases=[]).status == cl.NOT_EVALUATED  # type: ignore[arg-type]
