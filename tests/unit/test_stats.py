import numpy as np
import pytest

from modbench.stats import bootstrap_ci, first_crossing


def test_bootstrap_ci_of_one_seed_is_that_value():
    assert bootstrap_ci(np.array([0.4])) == (0.4, 0.4, 0.4)


def test_bootstrap_ci_brackets_the_mean_and_is_reproducible():
    values = np.array([0.0, 0.2, 0.4, 0.6, 0.8])
    mean, low, high = bootstrap_ci(values, seed=3)
    assert mean == pytest.approx(0.4)
    assert 0.0 <= low < mean < high <= 0.8
    assert bootstrap_ci(values, seed=3) == (mean, low, high)


def test_bootstrap_ci_of_two_equal_seeds_has_no_width():
    assert bootstrap_ci(np.array([0.5, 0.5])) == (0.5, 0.5, 0.5)


def test_first_crossing_and_censoring():
    x = np.array([0, 1000, 2000, 3000])
    assert first_crossing(x, np.array([0.0, 0.5, 0.95, 0.9]), 0.9) == 2000.0
    assert first_crossing(x, np.array([0.0, 0.1, 0.2, 0.3]), 0.9) is None
