"""Statistics as rliable does them (Agarwal et al., 2021), on scipy and numpy.

- `iqm`: the interquartile mean, scipy.stats.trim_mean with 25% cut from each end;
- `interval`: a percentile interval from a stratified bootstrap: each replicate resamples the runs
  of every task (stratum) with replacement, separately, then computes the statistic;
- `probability_of_improvement`: P(X > Y) + P(X = Y) / 2 for a run X of one variant and a run Y of
  another on the same task (the Mann-Whitney U statistic over all pairs, divided by their number),
  averaged over tasks;
- `profile`: a performance profile, the share of runs whose score is above each threshold.

Every interval is seeded: the same scores give the same interval.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from scipy import stats

Statistic = Callable[[Sequence[np.ndarray]], float]


def iqm(values: Sequence[float] | np.ndarray) -> float:
    data = np.asarray(values, dtype=float)
    if data.size == 0:
        return float("nan")
    return float(stats.trim_mean(data, 0.25))


def interval(
    strata: Sequence[Sequence[float] | np.ndarray],
    statistic: Statistic,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
    method: str = "linear",
) -> tuple[float, float, float]:
    """(point, low, high): `statistic(strata)` and its stratified bootstrap percentile interval.

    `method` is numpy.percentile's: "nearest" keeps the ends actual replicate values (for a
    statistic that may be infinite, such as a speed-up from a curve that starts at the target).
    """
    groups = [np.asarray(s, dtype=float) for s in strata]
    point = statistic(groups)
    if any(g.size < 2 for g in groups):  # one run cannot say how much another would differ
        return point, float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    draws = [g[rng.integers(0, g.size, size=(reps, g.size))] for g in groups]
    values = np.array([statistic([d[i] for d in draws]) for i in range(reps)])
    values = values[~np.isnan(values)]
    if values.size == 0:
        return point, float("nan"), float("nan")
    tail = (1 - confidence) / 2 * 100
    low, high = np.percentile(values, [tail, 100 - tail], method=method)
    return point, float(low), float(high)


def resampled(size: int, reps: int, seed: int) -> np.ndarray:
    """(reps, size) indices: each row one bootstrap resample of `size` runs."""
    return np.random.default_rng(seed).integers(0, size, size=(reps, size))


def percentile_interval(values: np.ndarray, confidence: float) -> tuple[float, float]:
    values = values[~np.isnan(values)]
    if values.size == 0:
        return float("nan"), float("nan")
    tail = (1 - confidence) / 2 * 100
    low, high = np.percentile(values, [tail, 100 - tail])
    return float(low), float(high)


def iqm_interval(
    values: Sequence[float] | np.ndarray, reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """The IQM over one cell's runs and its bootstrap interval (one stratum). All replicates
    in one trim_mean call: the same draws as `interval`, a few hundred times faster."""
    data = np.asarray(values, dtype=float)
    point = iqm(data)
    if data.size < 2:
        return point, float("nan"), float("nan")
    replicates = stats.trim_mean(data[resampled(data.size, reps, seed)], 0.25, axis=1)
    return (point, *percentile_interval(replicates, confidence))


def ratio_interval(
    numerator: np.ndarray,
    denominator: np.ndarray,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """IQM(numerator) / IQM(denominator) over paired runs (resampled together), with its
    interval; nan where the denominator's IQM is 0."""
    a, b = np.asarray(numerator, dtype=float), np.asarray(denominator, dtype=float)
    below = iqm(b)
    point = iqm(a) / below if below else float("nan")
    if a.size < 2:
        return point, float("nan"), float("nan")
    index = resampled(a.size, reps, seed)
    tops = stats.trim_mean(a[index], 0.25, axis=1)
    bottoms = stats.trim_mean(b[index], 0.25, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = np.where(bottoms != 0, tops / np.where(bottoms != 0, bottoms, 1), np.nan)
    return (point, *percentile_interval(ratios, confidence))


def pairwise_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) + P(X = Y) / 2 over all pairs of x's and y's entries (higher is better)."""
    x, y = np.asarray(x, dtype=float)[:, None], np.asarray(y, dtype=float)[None, :]
    return float(np.mean((x > y) + 0.5 * (x == y)))


def probability_of_improvement(
    xs: Sequence[np.ndarray],
    ys: Sequence[np.ndarray],
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """P(X > Y) averaged over tasks (xs[m], ys[m]: task m's runs, higher is better) and its
    stratified bootstrap interval (X's and Y's runs resampled separately within each task)."""
    m = len(xs)
    if m != len(ys) or m == 0:
        raise ValueError("xs and ys need the same, non-zero number of tasks")

    def statistic(groups: Sequence[np.ndarray]) -> float:
        return float(np.mean([pairwise_improvement(groups[i], groups[m + i]) for i in range(m)]))

    return interval([*xs, *ys], statistic, reps, confidence, seed)


def profile(values: Sequence[float] | np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """The share of `values` above each threshold (a performance profile, higher is better)."""
    data = np.asarray(values, dtype=float)
    return (data[None, :] > np.asarray(thresholds)[:, None]).mean(axis=1)


def verdict(low: float, high: float, neutral: float) -> str:
    """What an interval around a comparison says: `better`, `worse` or `undecided` (it holds
    `neutral`, or it is unknown)."""
    if np.isnan(low) or np.isnan(high):
        return "undecided"
    if low > neutral:
        return "better"
    if high < neutral:
        return "worse"
    return "undecided"
