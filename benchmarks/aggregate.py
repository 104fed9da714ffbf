"""Aggregate scores over seeds: mean, standard deviation, and the interquartile mean (IQM) with a
95% percentile-bootstrap confidence interval, computed by ``rliable`` (Agarwal et al., 2021):

* IQM: ``rliable.metrics.aggregate_iqm``, the mean of the middle 50% of the scores
  (scipy.stats.trim_mean(x, 0.25): floor(0.25 n) scores dropped from each end; n < 4 drops none,
  so the IQM is then the mean).
* Interval: ``rliable.library.get_interval_estimates``, ``N_BOOT`` resamples of the n scores with
  replacement, the IQM of each, and the (2.5, 97.5) percentiles; seeded, so a page re-rendered
  from the same scores prints the same interval. A single score has no interval (NaN, NaN).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

N_BOOT = 2000
"""Bootstrap resamples of each interval."""
CONFIDENCE = 0.95
SEED = 0
"""Seed of the bootstrap's random state."""


def iqm(scores: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean of the scores (rliable's aggregate_iqm)."""
    from rliable import metrics

    x = _scores(scores)
    return float(metrics.aggregate_iqm(x))


def iqm_interval(
    scores: Sequence[float] | np.ndarray, n_boot: int = N_BOOT, confidence: float = CONFIDENCE, seed: int = SEED
) -> tuple[float, float]:
    """rliable's percentile-bootstrap interval of the IQM over the scores (NaN, NaN for one score)."""
    from rliable import library, metrics

    x = _scores(scores)
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if x.size < 2:
        return (math.nan, math.nan)
    # rliable's StratifiedBootstrap draws its resamples from numpy's global state whatever
    # random_state says (rliable 1.2.0): seed that state for the call and restore it afterwards.
    saved = np.random.get_state()  # noqa: NPY002 (the state rliable draws from)
    np.random.seed(seed)  # noqa: NPY002
    try:
        with warnings.catch_warnings():  # arch's notice that random_state will become generator
            warnings.simplefilter("ignore", FutureWarning)
            _, intervals = library.get_interval_estimates(
                {"scores": x.reshape(-1, 1)},  # runs x tasks: one task, its seeds the runs
                lambda s: np.array([metrics.aggregate_iqm(s)]),
                method="percentile",
                reps=n_boot,
                confidence_interval_size=confidence,
                random_state=np.random.RandomState(seed),
            )
    finally:
        np.random.set_state(saved)  # noqa: NPY002
    lo, hi = intervals["scores"][:, 0]
    return float(lo), float(hi)


def _scores(scores: Sequence[float] | np.ndarray) -> np.ndarray:
    x = np.asarray(scores, dtype=float).ravel()
    if x.size == 0:
        raise ValueError("no scores")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"scores must be finite, got {x.tolist()}")
    return x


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


def summarize(scores: Sequence[float] | np.ndarray, n_boot: int = N_BOOT, seed: int = SEED) -> Summary:
    """Mean, std, IQM and its 95% bootstrap interval of the scores."""
    x = _scores(scores)
    lo, hi = iqm_interval(x, n_boot=n_boot, seed=seed)
    std = float(x.std(ddof=1)) if x.size > 1 else 0.0
    return Summary(n=int(x.size), mean=float(x.mean()), std=std, iqm=iqm(x), ci_low=lo, ci_high=hi)


REFERENCE_AGENTS = ("ik-pi", "ik-bc", "nn-mpc", "nn-mpc-paper", "nn-mpc-adaptive", "ik-bc-adaptive")
"""The reference controllers of the normalised score: the best of them on a task scores 1."""
FLOOR_AGENT = "hold"
"""The floor of the normalised score: holding the pulleys still scores 0."""


def normalised_scores(
    cells: Sequence[dict], floor: str = FLOOR_AGENT, references: Sequence[str] = REFERENCE_AGENTS
) -> dict[tuple[str, str], float | None]:
    """Per (agent, task) of the MSE ``cells``: where the agent's mean MSE lies between ``floor``'s and
    the best reference controller's on that task, on a log scale,

        score = log(MSE_floor / MSE_agent) / log(MSE_floor / MSE_best_reference),

    so 0 is holding still, 1 the best reference controller, above 1 better than every reference, below 0
    worse than holding still. None where the task lacks the floor or a reference, or where no
    reference beats the floor (the scale is then undefined)."""
    mse = {(c["agent"], c["task"]): c["mean"] for c in cells if c.get("metric", "mse") == "mse"}
    scores: dict[tuple[str, str], float | None] = {}
    for (agent, task), value in mse.items():
        low = mse.get((floor, task))
        refs = [mse[(r, task)] for r in references if (r, task) in mse]
        best = min(refs) if refs else None
        ok = low is not None and best is not None and 0 < best < low and value is not None and value > 0
        scores[(agent, task)] = math.log(low / value) / math.log(low / best) if ok else None
    return scores
