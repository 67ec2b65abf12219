"""Statistics of a sweep: a cell's mean with a bootstrap confidence interval, and paired differences.

Every interval here is a **percentile bootstrap** over episodes (``scipy.stats.bootstrap``,
``method="percentile"``, ``N_RESAMPLES`` resamples, 95 %) with a generator seeded by ``SEED`` on every
call, so a report is deterministic and does not depend on the order its cells are computed in.

Why percentile and not BCa: the percentile interval always lies inside the range of the resampled
statistic, so a rate that is mostly 0 (collision rate, capacity violations) gets an interval in [0, max]
that never goes negative, and BCa's acceleration is undefined (NaN) for samples with many ties, which
per-episode rates of 0 produce. At 0 the bootstrap of episode rates is fine, with one caveat stated in
docs/results.md: when *every* episode has 0, the interval is [0, 0] (flagged ``constant``), which says
"no event in n episodes", not "the rate is exactly 0".

Degenerate samples never crash: n = 0 gives no estimate (``flag="empty"``), n = 1 gives CI = the value
(``flag="n=1"``), a constant sample gives CI = the value (``flag="constant"``).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict
from scipy import stats

CONFIDENCE = 0.95
N_RESAMPLES = 9999
SEED = 20240501
METHOD = "percentile"


class Estimate(BaseModel):
    """A mean (or a difference of means) with its 95 % bootstrap CI over ``n`` episodes (or pairs)."""

    model_config = ConfigDict(frozen=True)

    mean: float | None
    lo: float | None
    hi: float | None
    n: int
    flag: str = ""  # "", "empty", "n=1", "constant", "undefined" (a ratio over a zero mean)

    @property
    def ok(self) -> bool:
        return self.mean is not None


EMPTY = Estimate(mean=None, lo=None, hi=None, n=0, flag="empty")


def _ci(samples: tuple[np.ndarray, ...], statistic: Callable[..., float], paired: bool) -> tuple[float, float]:
    with warnings.catch_warnings():
        # a resample whose statistic is NaN (a relative difference over a zero mean) makes scipy warn about
        # BCa even for the percentile method; the caller reports such an interval as undefined
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        res = stats.bootstrap(
            samples,
            statistic,
            paired=paired,
            vectorized=True,
            n_resamples=N_RESAMPLES,
            confidence_level=CONFIDENCE,
            method=METHOD,
            rng=np.random.default_rng(SEED),
        )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def _array(values: Sequence[float]) -> np.ndarray:
    x = np.asarray(values, dtype=float)
    if x.ndim != 1 or not np.all(np.isfinite(x)):
        raise ValueError(f"expected a 1-d sample of finite numbers, got {x!r}")
    return x


def _constant(x: np.ndarray) -> bool:
    """All equal up to rounding (a constant shift computed as a − b differs in the last bits)."""
    return bool(np.ptp(x) <= 1e-12 * max(1.0, float(np.max(np.abs(x)))))


def mean_ci(values: Sequence[float]) -> Estimate:
    """Mean of the per-episode values with its percentile-bootstrap 95 % CI."""
    x = _array(values)
    n = x.size
    if n == 0:
        return EMPTY
    m = float(x.mean())
    if n == 1:
        return Estimate(mean=m, lo=m, hi=m, n=1, flag="n=1")
    if _constant(x):
        return Estimate(mean=m, lo=m, hi=m, n=n, flag="constant")
    lo, hi = _ci((x,), np.mean, paired=False)
    return Estimate(mean=m, lo=min(lo, m), hi=max(hi, m), n=n)


def _relative_pct(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    """100 · (mean a − mean b) / |mean b| along ``axis`` (NaN where mean b is 0); vectorized for the bootstrap."""
    ma, mb = np.mean(a, axis=axis), np.mean(b, axis=axis)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(mb == 0, np.nan, 100.0 * (ma - mb) / np.abs(mb))


def _mean_difference(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(a, axis=axis) - np.mean(b, axis=axis)


def paired_difference(a: Sequence[float], b: Sequence[float]) -> tuple[Estimate, Estimate]:
    """``a − b`` over pairs (a[i], b[i]) of the same (M, seed): the mean difference with the bootstrap CI of
    the paired differences, and the relative difference 100 · (mean a − mean b) / |mean b| (%) with the CI
    of the same statistic over the same resampled pairs. A relative difference over a baseline whose mean
    is 0 is undefined (``flag="undefined"``)."""
    x, y = _array(a), _array(b)
    if x.size != y.size:
        raise ValueError(f"paired samples differ in length: {x.size} vs {y.size}")
    n = x.size
    if n == 0:
        return EMPTY, EMPTY
    absolute = mean_ci(x - y)
    rel = float(_relative_pct(x, y))
    if math.isnan(rel):
        return absolute, Estimate(mean=None, lo=None, hi=None, n=n, flag="undefined")
    if n == 1 or (_constant(x) and _constant(y)):
        return absolute, Estimate(mean=rel, lo=rel, hi=rel, n=n, flag="n=1" if n == 1 else "constant")
    # A resample whose baseline mean is 0 has no relative difference (NaN): the interval is then reported
    # as undefined rather than computed over the other resamples.
    lo, hi = _ci((x, y), _relative_pct, paired=True)
    if math.isnan(lo) or math.isnan(hi):
        return absolute, Estimate(mean=rel, lo=None, hi=None, n=n, flag="undefined")
    return absolute, Estimate(mean=rel, lo=min(lo, rel), hi=max(hi, rel), n=n)


def independent_difference(a: Sequence[float], b: Sequence[float]) -> Estimate:
    """``mean a − mean b`` of two independent samples (e.g. one method at two densities, whose scenarios
    differ), with the percentile-bootstrap CI resampling each sample on its own."""
    x, y = _array(a), _array(b)
    if x.size == 0 or y.size == 0:
        return EMPTY
    d = float(x.mean() - y.mean())
    n = min(x.size, y.size)
    if x.size == 1 or y.size == 1:
        return Estimate(mean=d, lo=d, hi=d, n=n, flag="n=1")
    if _constant(x) and _constant(y):
        return Estimate(mean=d, lo=d, hi=d, n=n, flag="constant")
    lo, hi = _ci((x, y), _mean_difference, paired=False)
    return Estimate(mean=d, lo=min(lo, d), hi=max(hi, d), n=n)


def crossed_mean_ci(values: np.ndarray) -> Estimate:
    """The grand mean of ``values`` (S, n) — S training seeds of a learned policy, each evaluated on the same
    n episodes (the same (M, seed) missions) — with a 95 % CI from a **crossed** percentile bootstrap: every
    resample draws S training seeds and, independently, n episodes with replacement, and takes the mean of
    that S × n sub-table. Both sources of variation (which policy training produced, which missions were
    flown) are in the interval; with few training seeds it is wide, as it should be. ``n`` is the episodes per
    training seed. One training seed: the episode bootstrap of :func:`mean_ci` (flag ``one training seed``).
    Deterministic (generator seeded with ``SEED``)."""
    x = np.asarray(values, dtype=float)
    if x.ndim != 2 or not np.all(np.isfinite(x)):
        raise ValueError(f"expected an (S, n) table of finite numbers, got shape {x.shape}")
    s, n = x.shape
    if s == 0 or n == 0:
        return EMPTY
    if s == 1:
        e = mean_ci(x[0])
        return e.model_copy(update={"flag": e.flag or "one training seed"})
    m = float(x.mean())
    if _constant(x.reshape(-1)):
        return Estimate(mean=m, lo=m, hi=m, n=n, flag="constant")
    rng = np.random.default_rng(SEED)
    cols = rng.integers(0, n, size=(N_RESAMPLES, n))
    rows = rng.integers(0, s, size=(N_RESAMPLES, s))
    # (S, B): each training seed's mean over the resampled episodes, in blocks of resamples (bounded memory)
    blocks = np.array_split(cols, -(-s * n * N_RESAMPLES // 2_000_000))
    per_seed = np.concatenate([x[:, c].mean(axis=2) for c in blocks], axis=1)
    stat = np.take_along_axis(per_seed.T, rows, axis=1).mean(axis=1)  # (B,)
    alpha = (1.0 - CONFIDENCE) / 2.0
    lo, hi = (float(v) for v in np.quantile(stat, [alpha, 1.0 - alpha]))
    return Estimate(mean=m, lo=min(lo, m), hi=max(hi, m), n=n)
