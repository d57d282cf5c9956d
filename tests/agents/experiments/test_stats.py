"""The experiment statistics against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fuzzc.agents.experiments import stats


def test_iqm_is_the_mean_of_the_middle_half() -> None:
    # 8 values: the lowest 2 and the highest 2 go, the mean of 3, 4, 5, 6 stays.
    assert stats.iqm([1, 2, 3, 4, 5, 6, 7, 100]) == pytest.approx(4.5)
    assert stats.iqm([5.0]) == 5.0
    assert math.isnan(stats.iqm([]))


def test_probability_of_improvement_of_dominated_and_identical_samples() -> None:
    better, worse = np.array([3.0, 4.0, 5.0]), np.array([0.0, 1.0, 2.0])
    assert stats.pairwise_improvement(better, worse) == 1.0
    assert stats.pairwise_improvement(worse, better) == 0.0
    assert stats.pairwise_improvement(better, better.copy()) == 0.5
    # Two of four pairs win, one ties: (2 + 0.5) / 4.
    assert stats.pairwise_improvement(np.array([1.0, 3.0]), np.array([1.0, 2.0])) == 0.625
    point, low, high = stats.probability_of_improvement([better], [worse], reps=300)
    assert (point, low, high) == (1.0, 1.0, 1.0)
    point, low, high = stats.probability_of_improvement([better], [better.copy()], reps=300)
    assert point == 0.5 and low < 0.5 < high


def test_probability_of_improvement_averages_over_tasks() -> None:
    a = [np.array([1.0, 1.0]), np.array([0.0, 0.0])]
    b = [np.array([0.0, 0.0]), np.array([0.0, 0.0])]
    assert stats.probability_of_improvement(a, b, reps=200)[0] == pytest.approx(0.75)


def test_the_bootstrap_interval_is_seeded_and_brackets_the_point() -> None:
    values = np.arange(20, dtype=float)
    first = stats.iqm_interval(values, reps=500, seed=3)
    assert first == stats.iqm_interval(values, reps=500, seed=3)
    point, low, high = first
    assert point == pytest.approx(9.5)
    assert low < point < high
    assert stats.iqm_interval([2.0, 2.0, 2.0], reps=200) == (2.0, 2.0, 2.0)
    point, low, high = stats.iqm_interval([2.0], reps=200)
    assert point == 2.0 and math.isnan(low) and math.isnan(high)  # one run: no interval


def test_stratified_resampling_keeps_each_task_apart() -> None:
    # A statistic that sees the strata: stratum 0 always holds only 0s, stratum 1 only 1s,
    # however they are resampled.
    point, low, high = stats.interval(
        [np.zeros(4), np.ones(3)], lambda g: float(g[1].mean() - g[0].mean()), reps=200
    )
    assert (point, low, high) == (1.0, 1.0, 1.0)


def test_performance_profile_and_verdicts() -> None:
    shares = stats.profile([0.1, 0.5, 0.9], np.array([0.0, 0.5, 1.0]))
    assert shares.tolist() == pytest.approx([1.0, 1 / 3, 0.0])
    assert stats.verdict(0.6, 0.9, 0.5) == "better"
    assert stats.verdict(0.1, 0.4, 0.5) == "worse"
    assert stats.verdict(0.4, 0.6, 0.5) == "undecided"
    assert stats.verdict(math.nan, math.nan, 0.5) == "undecided"


def test_the_vectorised_iqm_interval_draws_what_the_general_one_draws() -> None:
    values = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    general = stats.interval([values], lambda g: stats.iqm(g[0]), reps=400, seed=5)
    assert stats.iqm_interval(values, reps=400, seed=5) == pytest.approx(general)


def test_a_ratio_of_paired_iqms() -> None:
    assert stats.ratio_interval(np.array([2.0, 4.0, 6.0]), np.array([1.0, 2.0, 3.0])) == (
        2.0,
        2.0,
        2.0,
    )
    point, low, high = stats.ratio_interval(np.array([1.0, 1.0]), np.array([0.0, 0.0]))
    assert math.isnan(point) and math.isnan(low)  # nothing to be relative to
