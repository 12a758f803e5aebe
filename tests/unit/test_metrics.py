"""Transfer metrics on tiny hand-computed arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from modbench.analysis import metrics
from modbench.analysis.stats import bootstrap_two_sample_ci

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
    # window=1 is the first single-evaluation crossing (the definition before the running mean of 3;
    # these expectations are the old ones, now asked for explicitly)
    assert metrics.time_to_threshold(TRANSFER, X, window=1).tolist() == [1.0, 2.0]
    assert metrics.time_to_threshold(SCRATCH, X, window=1).tolist() == [3.0, math.inf]
    assert metrics.time_to_threshold(NEVER, X, window=1).tolist() == [math.inf]
    steps = X * 5000
    assert metrics.time_to_threshold(TRANSFER, steps, window=1).tolist() == [5000.0, 10000.0]
    # the default is the running mean of 3: seed 0's means [., ., 0.53, 0.8] -> epoch 3;
    # seed 1's [., ., 0.47, 0.6] -> epoch 3
    assert metrics.TTT_WINDOW == 3
    assert metrics.time_to_threshold(TRANSFER, X).tolist() == [3.0, 3.0]
    assert metrics.time_to_threshold(SCRATCH, X).tolist() == [
        math.inf,
        math.inf,
    ]  # means 0.2/0.4 and 0.07/0.2


def test_running_mean_is_placed_at_the_last_evaluation_of_its_window():
    means = metrics.running_mean(np.array([[0.0, 0.3, 0.6, 0.9, np.nan]]), window=3)
    assert np.isnan(means[0, :2]).all()  # not enough evaluations yet
    assert means[0, 2:4].tolist() == pytest.approx([0.3, 0.6])
    assert np.isnan(means[0, 4])  # a window holding an evaluation the run does not have
    assert np.isnan(metrics.running_mean(np.array([[0.9, 0.9]]), window=3)).all()  # shorter than a window
    assert metrics.running_mean(TRANSFER, window=1).tolist() == TRANSFER.tolist()


def test_one_lucky_evaluation_is_not_reaching_the_threshold():
    epochs = np.arange(6.0)
    touch = np.array([[0.0, 0.2, 0.6, 0.3, 0.2, 0.1]])  # touches 60% once, at epoch 2, and falls back
    assert metrics.time_to_threshold(touch, epochs, window=1).tolist() == [2.0]
    assert metrics.time_to_threshold(touch, epochs, window=3).tolist() == [math.inf]  # means <= 0.37
    rise = np.array([[0.0, 0.5, 0.7, 0.7, 0.9, 0.9]])  # means [., ., 0.4, 0.63, ...]: epochs 1-3 average 0.63
    assert metrics.time_to_threshold(rise, epochs, window=3).tolist() == [3.0]  # the window's last epoch
    assert metrics.time_to_threshold(rise, epochs, window=1).tolist() == [2.0]


def test_time_to_threshold_of_runs_of_unequal_length():
    epochs = np.arange(5.0)
    # NaN: evaluations a run does not have. Run 0 stopped at epoch 3 (means [., ., 0.5, 0.8]); run 1
    # stopped at epoch 2 by a stop rule on one evaluation (0.7), its mean of 3 only 0.33; run 2 ran on
    curves = np.array(
        [[0.0, 0.7, 0.8, 0.9, np.nan], [0.0, 0.3, 0.7, np.nan, np.nan], [0.0, 0.1, 0.2, 0.3, 0.4]]
    )
    assert metrics.time_to_threshold(curves, epochs).tolist() == [3.0, math.inf, math.inf]
    # told that run 1 reached the threshold when it stopped, it counts at its last evaluation, epoch 2
    reached = np.array([False, True, False])
    assert metrics.time_to_threshold(curves, epochs, reached_at_end=reached).tolist() == [3.0, 2.0, math.inf]
    assert metrics.time_to_threshold(curves, epochs, window=1).tolist() == [1.0, 2.0, math.inf]


def test_seed_mean_crossing_is_read_off_the_mean_curve():
    epochs = np.arange(4.0)
    curves = np.array([[0.0, 0.4, 0.8, 0.8], [0.0, 0.6, 0.2, 0.5]])  # mean curve [0, 0.5, 0.5, 0.65]
    assert metrics.seed_mean_crossing(curves, epochs) == 3.0
    # each run alone crosses earlier (epochs 2 and 1): the plot's reading is not the runs' mean time
    assert metrics.time_to_threshold(curves, epochs, window=1).tolist() == [2.0, 1.0]
    assert metrics.seed_mean_crossing(curves, epochs, window=3) == math.inf  # means [., ., 0.33, 0.55]
    assert metrics.seed_mean_crossing(NEVER, X) == math.inf


def test_restricted_mean_counts_censored_runs_as_the_horizon():
    assert metrics.restricted_mean_ttt(np.array([2.0, 4.0, 6.0]), horizon=10.0) == pytest.approx(4.0)
    ttt = np.array([3.0, math.inf, math.inf])  # 2 of 3 censored
    assert metrics.restricted_mean_ttt(ttt, horizon=5.0) == pytest.approx(13.0 / 3.0)  # (3 + 5 + 5) / 3
    assert metrics.censored_count(ttt) == 2
    assert metrics.restricted_mean_ttt(np.array([math.inf]), horizon=5.0) == 5.0


def test_kaplan_meier_median():
    # S after 2: 2/3, after 4: 1/3 <= 0.5 -> 4
    assert metrics.kaplan_meier_median(np.array([2.0, 4.0, math.inf]), horizon=10.0) == 4.0
    assert metrics.kaplan_meier_median(np.array([5.0, 1.0, 3.0]), horizon=10.0) == 3.0
    # exactly half reached: S falls to 0.5 at 4
    assert metrics.kaplan_meier_median(np.array([2.0, 4.0, math.inf, math.inf]), horizon=10.0) == 4.0
    assert metrics.kaplan_meier_median(np.array([2.0, 2.0, math.inf]), horizon=10.0) == 2.0  # a tie: S 1/3
    # reached at the horizon itself, two censored there: S 3/4 at 1, then 3/4 * (1 - 1/3) = 0.5 at 10
    assert metrics.kaplan_meier_median(np.array([10.0, math.inf, math.inf, 1.0]), horizon=10.0) == 10.0
    assert math.isnan(metrics.kaplan_meier_median(np.array([3.0, math.inf, math.inf]), horizon=5.0))
    assert math.isnan(metrics.kaplan_meier_median(np.array([math.inf]), horizon=5.0))


def test_floor_adjusted_success():
    adjusted = metrics.floor_adjusted(np.array([0.55, 0.05, 1.0, 0.1]), floor=0.1)
    # (0.55 - 0.1) / 0.9 = 0.5; below the floor is negative (not clipped); 1 stays 1; the floor is 0
    assert adjusted.tolist() == pytest.approx([0.5, -0.05 / 0.9, 1.0, 0.0])
    assert metrics.floor_adjusted(np.array([0.3]), floor=0.0).tolist() == pytest.approx([0.3])
    assert float(metrics.floor_adjusted(0.7, floor=0.4)) == pytest.approx(0.5)
    assert np.isnan(metrics.floor_adjusted(np.array([1.0]), floor=1.0)).all()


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
    # the scratch arm ran to its own cap of 10: its censored run counts as 10, not as the arm's 3
    capped = metrics.ttt_reduction(np.array([1.0, 2.0]), np.array([4.0, math.inf]), 3.0, scratch_horizon=10.0)
    assert capped.kind == "lower bound" and capped.value == pytest.approx(1 - 1.5 / 7.0)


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
