"""Intervals that say what they are: none from 1 seed, the range from 2-4, a 95% CI from 5."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from modbench.analysis import metrics
from modbench.analysis.aggregate_table import aggregates
from modbench.analysis.results import ArmCurves, ResultSet, ScenarioInfo
from modbench.analysis.stats import (
    NO_INTERVAL,
    bootstrap_ci,
    bootstrap_two_sample_ci,
    interval_label,
    seed_interval,
    two_sample_interval,
)


def mean_difference(a: np.ndarray, b: np.ndarray) -> float:
    return float(a.mean() - b.mean())


def test_labels_follow_the_number_of_seeds():
    assert interval_label(1) == NO_INTERVAL == "1 seed: no interval"
    assert [interval_label(n) for n in (2, 4)] == ["range (n=2)", "range (n=4)"]
    assert interval_label(5) == "95% CI (n=5)"
    assert interval_label(2, 3) == "range (n=2 vs 3)"
    assert interval_label(5, 6) == "95% CI (n=5 vs 6)"
    assert interval_label(5, 4) == "range (n=5 vs 4)"  # the smaller side decides
    assert interval_label(1, 5) == NO_INTERVAL


def test_seed_interval_is_none_then_the_range_then_the_bootstrap():
    value, low, high = seed_interval(np.array([0.4]))
    assert value == 0.4 and math.isnan(low) and math.isnan(high)
    assert seed_interval(np.array([0.1, 0.5, 0.3])) == (pytest.approx(0.3), 0.1, 0.5)
    assert seed_interval(np.array([0.1, 0.9, 0.5, 0.3])) == (pytest.approx(0.45), 0.1, 0.9)
    five = np.array([0.0, 0.2, 0.4, 0.6, 0.8])
    assert seed_interval(five) == bootstrap_ci(five)
    assert 0.0 < seed_interval(five)[1] < 0.4 < seed_interval(five)[2] < 0.8  # narrower than the range


def test_with_two_or_three_seeds_the_bootstrap_interval_is_the_range():
    # what stats' docstring states: the percentile bootstrap adds nothing to the range at 2-3 seeds
    for values in ([0.1, 0.5], [0.1, 0.9, 0.5]):
        _, low, high = bootstrap_ci(np.array(values))
        assert (low, high) == (pytest.approx(min(values)), pytest.approx(max(values)))
    a, b = np.array([0.2, 0.6]), np.array([0.0, 0.1])
    assert bootstrap_two_sample_ci(a, b, mean_difference)[1:] == pytest.approx((0.1, 0.6))


def test_two_sample_interval_is_the_range_of_single_seed_comparisons():
    a, b = np.array([0.2, 0.6]), np.array([0.0, 0.1])
    # point 0.4 - 0.05; pairs 0.2-0.1 = 0.1 ... 0.6-0.0 = 0.6
    assert two_sample_interval(a, b, mean_difference) == (pytest.approx(0.35), pytest.approx(0.1), 0.6)
    ratio = two_sample_interval(np.array([0.2, 0.4]), np.array([0.5, 0.25]), metrics.transfer_ratio)
    assert ratio == (pytest.approx(0.3 / 0.375), pytest.approx(0.4), pytest.approx(1.6))  # 0.2/0.5, 0.4/0.25
    one = two_sample_interval(np.array([0.9]), np.array([0.1, 0.3]), mean_difference)
    assert one[0] == pytest.approx(0.7) and math.isnan(one[1]) and math.isnan(one[2])
    five_a, five_b = np.linspace(0.5, 0.9, 5), np.linspace(0.0, 0.4, 5)
    assert two_sample_interval(five_a, five_b, mean_difference) == bootstrap_two_sample_ci(
        five_a, five_b, mean_difference
    )


def constant_arm(scenario: str, arm: str, agent: str, levels: list[float]) -> ArmCurves:
    """An arm whose runs hold one success level each over 3 evaluations: its AUC is that level."""
    n = len(levels)
    success = np.repeat(np.array(levels)[:, None], 3, axis=1)
    return ArmCurves(
        scenario, arm, agent, "t", tuple(range(n)), np.arange(3.0), np.arange(3.0) * 100, success, success,
        {}, np.ones(n), np.ones((n, 3)), np.zeros(n, dtype=int), np.full(n, 3), np.zeros(n, dtype=bool),
    )  # fmt: skip


def scores_results(arm_levels: dict[str, list[float]], reference_levels: dict[str, list[float]]) -> ResultSet:
    arms = (("m", "mddpg"), ("ref", "ddpg_her"))
    scenarios = [ScenarioInfo(s, "", "t", arms) for s in arm_levels]
    curves = {}
    for s in arm_levels:
        curves[(s, "m")] = constant_arm(s, "m", "mddpg", arm_levels[s])
        curves[(s, "ref")] = constant_arm(s, "ref", "ddpg_her", reference_levels[s])
    return ResultSet(Path("r"), "m", "", {"epochs": 2}, (0, 1), scenarios, curves, [], [], [])


def task_auc(results: ResultSet, arm: str):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        found = aggregates(results, reps=200)
    return next(a for a in found if a.arm == arm and a.score == "task success AUC")


def test_aggregates_from_one_seed_have_no_interval():
    results = scores_results({"A": [0.2], "B": [0.4]}, {"A": [0.1], "B": [0.5]})
    m = task_auc(results, "m")
    assert m.iqm[0] == pytest.approx(0.3) and math.isnan(m.iqm[1]) and math.isnan(m.iqm[2])
    assert m.iqm_label == m.improvement_label == NO_INTERVAL
    assert m.improvement is not None and m.improvement[0] == pytest.approx(0.5)  # 1 of 2 scenarios
    assert math.isnan(m.improvement[1]) and math.isnan(m.improvement[2])
    assert task_auc(results, "ref").improvement is None  # the reference itself


def test_aggregates_from_two_seeds_give_the_range_of_the_bootstrap():
    results = scores_results({"A": [0.2, 0.6], "B": [0.4, 0.8]}, {"A": [0.1, 0.3], "B": [0.5, 0.9]})
    m = task_auc(results, "m")
    # IQM of [0.2, 0.4, 0.6, 0.8] trims one value at each end: 0.5; at each scenario's worst run
    # [0.2, 0.2, 0.4, 0.4] -> 0.3, at its best [0.6, 0.6, 0.8, 0.8] -> 0.7
    assert m.iqm == pytest.approx((0.5, 0.3, 0.7)) and m.iqm_label == "range (n=2)"
    # P(m > ref): scenario A 3/4, B 1/4 -> 0.5; worst runs of m against the best of ref: 0; the reverse: 1
    assert m.improvement == pytest.approx((0.5, 0.0, 1.0)) and m.improvement_label == "range (n=2 vs 2)"


def test_aggregates_from_five_seeds_give_the_stratified_bootstrap_ci():
    levels = [0.1, 0.3, 0.5, 0.7, 0.9]
    results = scores_results({"A": levels, "B": levels}, {"A": [0.0] * 5, "B": [0.2] * 5})
    m = task_auc(results, "m")
    assert m.iqm_label == "95% CI (n=5)" and m.improvement_label == "95% CI (n=5 vs 5)"
    assert m.iqm[0] == pytest.approx(0.5) and 0.1 < m.iqm[1] < 0.5 < m.iqm[2] < 0.9  # inside the range
