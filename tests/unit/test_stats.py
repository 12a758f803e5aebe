import numpy as np
import pytest

from modbench.analysis.stats import bootstrap_ci, bootstrap_two_sample_ci, first_crossing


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


def _coverage(interval, truth, draws):
    """The fraction of ``draws`` whose ``interval(draw, seed)`` holds ``truth``."""
    bounds = [interval(sample, i)[1:] for i, sample in enumerate(draws)]
    return float(np.mean([low <= truth <= high for low, high in bounds]))


def test_bootstrap_intervals_cover_the_true_value_at_their_measured_rate():
    """Coverage, not only bracketing: seeds drawn from a known normal distribution, many times.
    The percentile bootstrap under-covers at few seeds (measured: ~84% at 5 seeds, ~91% at 10,
    as README and the report say); an interval cut to half its coverage fails here."""
    rng = np.random.default_rng(0)
    five = [rng.normal(0.4, 0.1, 5) for _ in range(400)]
    ten = [rng.normal(0.4, 0.1, 10) for _ in range(400)]
    one_sample = lambda values, seed: bootstrap_ci(values, n_boot=2000, seed=seed)  # noqa: E731
    assert 0.78 <= _coverage(one_sample, 0.4, five) <= 0.90
    assert 0.86 <= _coverage(one_sample, 0.4, ten) <= 0.97
    pairs = [(rng.normal(0.4, 0.1, 10), rng.normal(0.2, 0.1, 10)) for _ in range(150)]

    def difference(pair, seed):
        return bootstrap_two_sample_ci(*pair, lambda a, b: a.mean() - b.mean(), n_boot=1000, seed=seed)

    assert 0.86 <= _coverage(difference, 0.2, pairs) <= 0.99
