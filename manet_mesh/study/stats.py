"""Intervals for a study's summary: Wilson for rates, a seeded percentile bootstrap for medians.

Why these: a study cell has few runs (5-20) and rates near 0 or 1, where the normal
approximation gives intervals outside [0, 1] or of zero width; the Wilson score interval does
not.  Outcomes such as the goal time are skewed and bounded (a run ends), so the summary gives
medians, and a percentile bootstrap makes no shape assumption (BCa fails on the degenerate
samples that deterministic runs give).  The bootstrap is seeded, so a summary is a function of
its rows: the same study gives the same summary.csv.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

CONFIDENCE = 0.95
RESAMPLES = 2000
BOOTSTRAP_SEED = 20261216


def wilson(successes: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval of a rate; (nan, nan) for no trials."""
    if n == 0:
        return math.nan, math.nan
    if not 0 <= successes <= n:
        raise ValueError(f"wilson: successes {successes} not in [0, {n}]")
    from scipy.stats import binomtest

    ci = binomtest(successes, n).proportion_ci(confidence, method="wilson")
    return float(ci.low), float(ci.high)


def min_n_for_median_ci(confidence: float = CONFIDENCE) -> int:
    """The fewest values for which an interval can hold the median with `confidence`: no
    interval within [min, max] (a bootstrap median's) covers it with more than
    1 - 2 * 0.5**n, so below that n there is no honest interval (6 for 95 %)."""
    n = 1
    while 1.0 - 2.0 * 0.5**n < confidence:
        n += 1
    return n


def median_ci(values: Sequence[float], confidence: float = CONFIDENCE
              ) -> tuple[float, float, float]:
    """(median, low, high) of the finite values; NaN where there is nothing to say: no value
    gives all NaN, fewer than min_n_for_median_ci() values (6) a median without an interval,
    identical values a zero-width one."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if x.size == 0:
        return math.nan, math.nan, math.nan
    med = float(np.median(x))
    if x.size < min_n_for_median_ci(confidence):
        return med, math.nan, math.nan
    if np.all(x == x[0]):
        return med, med, med
    from scipy.stats import bootstrap

    res = bootstrap((x,), np.median, confidence_level=confidence, n_resamples=RESAMPLES,
                    method="percentile", vectorized=True,
                    rng=np.random.default_rng(BOOTSTRAP_SEED))
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    # a resampled median lies in [min, max]; the percentiles' interpolation can step an ulp out
    return med, max(lo, float(x.min())), min(hi, float(x.max()))
