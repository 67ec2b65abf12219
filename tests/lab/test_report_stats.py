"""The report's statistics on hand-made samples with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from skylane.lab import stats


def test_mean_ci_covers_the_mean_and_is_deterministic() -> None:
    x = np.random.default_rng(3).normal(10.0, 2.0, 40)
    e = stats.mean_ci(x)
    assert e.mean == pytest.approx(float(x.mean()))
    assert e.lo < e.mean < e.hi and e.n == 40 and e.flag == ""
    # a 95 % interval of the mean of 40 draws of sd 2: about ±1.96·2/√40 = ±0.62
    assert 0.4 < (e.hi - e.lo) / 2 < 0.9
    assert stats.mean_ci(x) == e  # same random state on every call


def test_bootstrap_ci_of_the_mean_matches_the_normal_interval_on_a_large_sample() -> None:
    x = np.random.default_rng(4).exponential(1.0, 400)
    e = stats.mean_ci(x)
    half = 1.96 * x.std(ddof=1) / np.sqrt(x.size)
    assert e.lo == pytest.approx(x.mean() - half, abs=0.25 * half)
    assert e.hi == pytest.approx(x.mean() + half, abs=0.25 * half)


def test_degenerate_samples() -> None:
    assert stats.mean_ci([]) == stats.EMPTY
    one = stats.mean_ci([0.3])
    assert (one.mean, one.lo, one.hi, one.n, one.flag) == (0.3, 0.3, 0.3, 1, "n=1")
    const = stats.mean_ci([2.5] * 7)
    assert (const.mean, const.lo, const.hi, const.n, const.flag) == (2.5, 2.5, 2.5, 7, "constant")
    with pytest.raises(ValueError, match="finite"):
        stats.mean_ci([1.0, float("nan")])


def test_rates_mostly_zero_stay_inside_zero_and_the_maximum() -> None:
    x = [0.0] * 18 + [0.1, 0.2]
    e = stats.mean_ci(x)
    assert e.mean == pytest.approx(0.015)
    assert 0.0 <= e.lo < e.mean < e.hi <= 0.2
    zeros = stats.mean_ci([0.0] * 10)
    assert (zeros.lo, zeros.hi, zeros.flag) == (0.0, 0.0, "constant")


def test_a_constant_shift_between_paired_methods_is_that_shift_with_a_zero_width_ci() -> None:
    base = np.random.default_rng(5).uniform(1.0, 3.0, 30)
    d, rel = stats.paired_difference(base + 0.25, base)
    assert d.mean == pytest.approx(0.25) and d.lo == pytest.approx(0.25) and d.hi == pytest.approx(0.25)
    assert d.flag == "constant"
    assert rel.mean == pytest.approx(100 * 0.25 / base.mean())
    assert rel.lo <= rel.mean <= rel.hi


def test_paired_relative_difference_of_a_scaled_method() -> None:
    rng = np.random.default_rng(6)
    base = rng.uniform(1.0, 2.0, 50)
    d, rel = stats.paired_difference(1.14 * base, base)
    assert rel.mean == pytest.approx(14.0)
    assert rel.lo == pytest.approx(14.0) and rel.hi == pytest.approx(14.0)  # every resample's ratio is 1.14
    assert d.lo > 0


def test_pairing_removes_scenario_luck() -> None:
    rng = np.random.default_rng(7)
    luck = rng.normal(0.0, 5.0, 40)  # shared by both methods of an (M, seed)
    a, b = luck + 1.0 + rng.normal(0, 0.1, 40), luck + rng.normal(0, 0.1, 40)
    d, _ = stats.paired_difference(a, b)
    assert 0.9 < d.lo < d.mean < d.hi < 1.1
    unpaired = stats.independent_difference(a, b)
    assert unpaired.lo < 0 < unpaired.hi  # the same data unpaired cannot tell them apart


def test_paired_relative_over_a_zero_baseline_is_undefined_and_lengths_must_match() -> None:
    d, rel = stats.paired_difference([0.0, 0.1, 0.0], [0.0, 0.0, 0.0])
    assert d.mean == pytest.approx(0.1 / 3) and rel.flag == "undefined" and rel.mean is None
    assert stats.paired_difference([1.0], [0.5])[0].flag == "n=1"
    with pytest.raises(ValueError, match="length"):
        stats.paired_difference([1.0, 2.0], [1.0])


def test_independent_difference() -> None:
    x = np.arange(20, dtype=float)
    e = stats.independent_difference(x + 3.0, x)
    assert e.mean == pytest.approx(3.0) and e.lo < 3.0 < e.hi
    assert stats.independent_difference([], x) == stats.EMPTY
    c = stats.independent_difference([2.0, 2.0], [1.0, 1.0, 1.0])
    assert (c.mean, c.lo, c.hi, c.flag) == (1.0, 1.0, 1.0, "constant")
