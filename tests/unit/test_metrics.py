"""Transfer metrics on tiny hand-computed arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from modbench import metrics
from modbench.stats import bootstrap_two_sample_ci

X = np.array([0.0, 1.0, 2.0, 3.0])  # epochs
TRANSFER = np.array([[0.2, 0.6, 0.8, 1.0], [0.4, 0.4, 0.6, 0.8]])  # 2 seeds
SCRATCH = np.array([[0.0, 0.2, 0.4, 0.6], [0.0, 0.0, 0.2, 0.4]])
NEVER = np.array([[0.0, 0.1, 0.3, 0.5]])  # never reaches 0.6


def test_initial_performance_and_jumpstart():
    assert metrics.initial_performance(TRANSFER).tolist() == [0.2, 0.4]
    assert metrics.jumpstart(TRANSFER, SCRATCH) == pytest.approx(0.3)  # (0.2+0.4)/2 - 0
    # first two evaluations: transfer (0.2+0.6+0.4+0.4)/4 = 0.4, scratch (0+0.2+0+0)/4 = 0.05
    assert metrics.jumpstart(TRANSFER, SCRATCH, first=2) == pytest.approx(0.35)


def test_asymptotic_performance():
    assert metrics.asymptotic_performance(TRANSFER, last=2).tolist() == pytest.approx([0.9, 0.7])
    assert metrics.asymptotic_performance(TRANSFER, last=10).tolist() == pytest.approx([0.65, 0.55])


def test_area_under_curve_is_the_trapezoid_mean_level():
    # seed 0: trapezoids (0.2+0.6)/2 + (0.6+0.8)/2 + (0.8+1.0)/2 = 0.4+0.7+0.9 = 2.0 over 3 epochs
    assert metrics.area_under_curve(TRANSFER, X)[0] == pytest.approx(2.0 / 3.0)
    # uneven x: [0, 1, 3] with values [0, 1, 1]: 0.5 + 2.0 = 2.5 over 3
    assert metrics.area_under_curve(np.array([[0.0, 1.0, 1.0]]), np.array([0.0, 1.0, 3.0]))[
        0
    ] == pytest.approx(2.5 / 3.0)
    assert metrics.area_under_curve(np.array([[0.7]]), np.array([0.0])).tolist() == [0.7]  # a single point
    with pytest.raises(ValueError, match="points"):
        metrics.area_under_curve(TRANSFER, X[:3])


def test_transfer_ratio_and_forward_transfer():
    area_t = metrics.area_under_curve(TRANSFER, X)  # [2.0/3, 1.6/3]
    area_s = metrics.area_under_curve(SCRATCH, X)  # [0.1+0.3+0.5 = 0.9, 0+0.1+0.3 = 0.4] / 3
    assert metrics.transfer_ratio(area_t, area_s) == pytest.approx((1.8 / 3) / (0.65 / 3))
    base = 0.65 / 3
    assert metrics.forward_transfer(area_t, area_s) == pytest.approx((area_t - base) / (1 - base))
    assert math.isnan(metrics.transfer_ratio(area_t, np.zeros(2)))  # nothing to compare with
    assert np.isnan(metrics.forward_transfer(area_t, np.ones(2))).all()


def test_time_to_threshold_censors_a_curve_that_never_reaches_it():
    assert metrics.time_to_threshold(TRANSFER, X).tolist() == [1.0, 2.0]
    assert metrics.time_to_threshold(SCRATCH, X).tolist() == [3.0, math.inf]
    assert metrics.time_to_threshold(NEVER, X).tolist() == [math.inf]
    steps = X * 5000
    assert metrics.time_to_threshold(TRANSFER, steps).tolist() == [5000.0, 10000.0]


def test_ttt_reduction_exact_and_bounds():
    exact = metrics.ttt_reduction(np.array([1.0, 2.0]), np.array([3.0, 3.0]), horizon=3.0)
    assert exact == metrics.Reduction(pytest.approx(0.5), "exact")  # 1 - 1.5/3
    # scratch seed 1 censored: counted as the budget 3 -> 1 - 1.5/3, and the truth is at least that
    lower = metrics.ttt_reduction(np.array([1.0, 2.0]), np.array([3.0, math.inf]), horizon=3.0)
    assert lower.kind == "lower bound" and lower.value == pytest.approx(0.5)
    upper = metrics.ttt_reduction(np.array([1.0, math.inf]), np.array([3.0, 3.0]), horizon=4.0)
    assert upper.kind == "upper bound" and upper.value == pytest.approx(1 - 2.5 / 3.0)
    both = metrics.ttt_reduction(np.array([math.inf]), np.array([math.inf]), horizon=3.0)
    assert both.kind == "undefined" and math.isnan(both.value)


def test_single_seed_gives_a_point_interval():
    point, low, high = bootstrap_two_sample_ci(
        np.array([0.9]), np.array([0.1]), lambda a, b: a.mean() - b.mean()
    )
    assert (point, low, high) == (pytest.approx(0.8), pytest.approx(0.8), pytest.approx(0.8))
    assert metrics.jumpstart(TRANSFER[:1], SCRATCH[:1]) == pytest.approx(0.2)
    assert metrics.time_to_threshold(NEVER, X)[0] == math.inf


def test_two_sample_interval_brackets_the_difference():
    a, b = np.array([0.5, 0.7, 0.9]), np.array([0.1, 0.2, 0.3])
    point, low, high = bootstrap_two_sample_ci(a, b, lambda x, y: x.mean() - y.mean())
    assert point == pytest.approx(0.5)
    assert 0.2 <= low <= point <= high <= 0.8  # the extreme resamples: 0.5-0.3 and 0.9-0.1


def test_iqm_and_probability_of_improvement():
    scores = np.array([[0.0], [1.0], [2.0], [3.0], [4.0], [100.0], [5.0], [6.0]])
    # 8 values; the middle 50% are 2, 3, 4, 5 -> 3.5 (the outlier 100 and the tails are trimmed)
    assert metrics.iqm(scores) == pytest.approx(3.5)
    x, y = np.array([[1.0], [2.0]]), np.array([[0.0], [1.5]])
    # pairs (x>y): 1>0 yes, 1>1.5 no, 2>0 yes, 2>1.5 yes -> 3/4
    assert metrics.probability_of_improvement(x, y) == pytest.approx(0.75)
    assert metrics.probability_of_improvement(y, y) == pytest.approx(0.5)  # ties count half
    with pytest.raises(ValueError, match="tasks"):
        metrics.probability_of_improvement(x, np.ones((2, 2)))


def test_curves_must_be_two_dimensional():
    with pytest.raises(ValueError, match="n_runs, n_points"):
        metrics.initial_performance(np.array([0.1, 0.2]))
