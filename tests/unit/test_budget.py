"""The budget's stop rule (running mean of consecutive evaluations) and how a budget is recorded."""

import dataclasses

import pytest

from modbench.core.budget import Budget, EvalPoint
from modbench.core.errors import ModbenchError


def _curve(*rates: float) -> list[EvalPoint]:
    return [EvalPoint(i, 100 * i, 10 * i, 1.0 * i, r, -1.0) for i, r in enumerate(rates)]


def test_the_stop_rule_reads_the_mean_of_the_last_window_evaluations_after_epoch_0():
    budget = Budget(stop_at_success=0.6, stop_window=3)
    assert not budget.stops_after(_curve(0.9, 0.9, 0.9))  # epoch 0 does not count: two trained readings
    assert not budget.stops_after(_curve(0.0, 0.2, 0.9, 0.6))  # one lucky reading: mean 0.57
    assert budget.stops_after(_curve(0.0, 0.3, 0.6, 0.6, 0.6))
    assert Budget(stop_at_success=0.6).stops_after(_curve(0.0, 0.2, 0.7))  # window 1: first crossing
    assert not Budget().stops_after(_curve(0.0, 1.0, 1.0, 1.0))


def test_a_budget_without_a_window_is_recorded_as_before_the_window_existed():
    assert "stop_window" not in Budget().record()
    assert Budget().record() == {k: v for k, v in dataclasses.asdict(Budget()).items() if k != "stop_window"}
    assert Budget(stop_at_success=0.6, stop_window=3).record()["stop_window"] == 3
    windowed = Budget(stop_at_success=0.6, stop_window=3)
    assert Budget(**windowed.record()) == windowed


def test_a_window_below_one_is_refused():
    with pytest.raises(ModbenchError, match="stop_window must be an integer >= 1"):
        Budget(stop_window=0)


def test_a_stopped_run_counts_as_reaching_the_threshold_only_under_a_rule_as_strict():
    """Time to threshold reads a mean of 3 evaluations at 60%: a run one evaluation at 60% stopped
    has not shown it, nor has a rule at a lower level; a rule of 3 (or more) at 60% (or more) has."""
    assert Budget(stop_at_success=0.6, stop_window=3).stop_counts_as_reaching(0.6, 3)
    assert Budget(stop_at_success=0.7, stop_window=5).stop_counts_as_reaching(0.6, 3)
    assert not Budget(stop_at_success=0.6).stop_counts_as_reaching(0.6, 3)  # window 1
    assert not Budget(stop_at_success=0.5, stop_window=3).stop_counts_as_reaching(0.6, 3)
    assert not Budget().stop_counts_as_reaching(0.6, 1)  # no stop rule


def test_a_recorded_budget_is_read_back_typed_and_a_wrong_one_refused_in_one_line():
    windowed = Budget(epochs=7, stop_at_success=0.6, stop_window=3)
    assert Budget.from_record(windowed.record()) == windowed
    assert Budget.from_record({"epochs": 7}) == Budget(epochs=7)  # left-out fields: the defaults
    for record, message in (
        ([7], "config.json: budget: not a budget table"),
        ({"epochs": 7, "cylces": 5}, r"unknown budget field\(s\) \['cylces'\]"),
        ({"epochs": True}, "config.json: budget: epochs"),
        ({"stop_at_success": 1.5}, "stop_at_success must lie in"),
    ):
        with pytest.raises(ModbenchError, match=message):
            Budget.from_record(record, "config.json: budget")
