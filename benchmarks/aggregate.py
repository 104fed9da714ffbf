"""Aggregate scores over seeds: mean, standard deviation, and the interquartile mean (IQM) with a
percentile-bootstrap confidence interval, as rliable recommends (Agarwal et al., 2021).

Plain numpy, so the definitions are on the page:

* IQM: the mean of the middle 50% of the scores, i.e. scipy.stats.trim_mean(x, 0.25), which
  rliable uses: floor(0.25 n) scores are dropped from each end of the sorted scores (n < 4 drops
  none, so the IQM is then the mean).
* Interval: resample the n scores with replacement ``n_boot`` times, take the IQM of each resample,
  and report the (alpha/2, 1 - alpha/2) percentiles. A single score has no interval (NaN, NaN).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def iqm(scores: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean of the scores (trimmed mean with 25% cut from each end)."""
    x = np.sort(np.asarray(scores, dtype=float).ravel())
    if x.size == 0:
        raise ValueError("iqm of no scores")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"scores must be finite, got {x.tolist()}")
    cut = int(0.25 * x.size)
    return float(x[cut : x.size - cut].mean())


def bootstrap_ci(
    scores: Sequence[float] | np.ndarray,
    statistic=iqm,
    n_boot: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile-bootstrap interval of ``statistic`` over the scores (seeded, so reproducible)."""
    x = np.asarray(scores, dtype=float).ravel()
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if x.size < 2:
        return (math.nan, math.nan)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(n_boot, x.size))
    stats = np.array([statistic(x[i]) for i in idx])
    alpha = 1 - confidence
    lo, hi = np.percentile(stats, [100 * alpha / 2, 100 * (1 - alpha / 2)])
    return float(lo), float(hi)


@dataclass(frozen=True)
class Summary:
    """Aggregate of one leaderboard cell (one agent on one task over its seeds)."""

    n: int
    """Number of scores (seeds) behind the cell."""
    mean: float
    std: float
    """Sample standard deviation (ddof=1); 0 for a single score."""
    iqm: float
    ci_low: float
    """Lower end of the 95% bootstrap interval of the IQM (NaN for a single score)."""
    ci_high: float


def summarize(scores: Sequence[float] | np.ndarray, n_boot: int = 2000, seed: int = 0) -> Summary:
    """Mean, std, IQM and its 95% bootstrap interval of the scores."""
    x = np.asarray(scores, dtype=float).ravel()
    if x.size == 0:
        raise ValueError("summarize needs at least one score")
    lo, hi = bootstrap_ci(x, iqm, n_boot=n_boot, seed=seed)
    std = float(x.std(ddof=1)) if x.size > 1 else 0.0
    return Summary(n=int(x.size), mean=float(x.mean()), std=std, iqm=iqm(x), ci_low=lo, ci_high=hi)
