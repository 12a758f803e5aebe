"""Known answers of the group-sequential decision over seeds (modbench.analysis.sequential)."""

import itertools

import numpy as np
import pytest

from modbench.analysis.sequential import _rejection_boundary, sequential_decision
from modbench.core.errors import ModbenchError

FAST = np.array([20.0, 25.0, 30.0, 22.0, 28.0, 21.0, 27.0, 24.0, 29.0, 23.0])  # epochs to 60%
CENSORED = np.full(10, 200.0)  # never at 60% by the cap of 200 epochs: entered at the horizon
# two arms drawn from one distribution (normal(50, 8), rounded): equal means over 10 seeds
SAME_A = np.array([40.0, 55.0, 62.0, 48.0, 51.0, 45.0, 58.0, 60.0, 43.0, 52.0])
SAME_B = np.array([50.0, 44.0, 59.0, 53.0, 47.0, 61.0, 42.0, 56.0, 49.0, 54.0])


def _one(scores, n, k, pair=("a", "b"), **options):
    return sequential_decision(scores, [pair], n, k, **options)[0]


def test_clearly_faster_arm_is_decided_at_the_first_interim():
    """5 seeds per interim: only the 2 of the C(10, 5) = 252 relabellings that keep the two arms
    apart reach the observed |difference| (0.8%, below alpha / 3 = 1.7%), so interim 1 decides."""
    result = _one({"a": FAST[:5], "b": CENSORED[:5]}, 5, 3)
    assert (result.status, result.verdict, result.interim) == ("decided", "faster", 1)
    assert result.difference == pytest.approx(25.0 - 200.0)
    assert 0 < result.boundary < 175.0
    assert (result.n_first, result.n_second, result.more_seeds) == (5, 5, 0)
    assert result.reason.startswith("decided at interim 1 of 3: faster (mean difference -175.0 epochs beyond")


def test_with_3_seeds_per_interim_the_earliest_decision_is_interim_2():
    """3 seeds: 2 of C(6, 3) = 20 relabellings (10%) reach the observed |difference|, above
    alpha / 3, so no rejection is possible at interim 1; over two blocks 2 of 400 paths (0.5%) do."""
    first = _one({"a": FAST[:3], "b": CENSORED[:3]}, 3, 3)
    assert (first.status, first.interim, first.more_seeds) == ("continue", 1, 3)
    assert first.boundary == np.inf and "too few for any rejection" in first.reason
    second = _one({"a": FAST[:6], "b": CENSORED[:6]}, 3, 3)
    assert (second.status, second.verdict, second.interim) == ("decided", "faster", 2)


def test_the_decision_at_an_interim_ignores_later_runs():
    """The walk through the interims: a pair decided at interim 1 keeps that decision (and its
    numbers) when the runs of later interims are passed as well."""
    early = _one({"a": FAST[:5], "b": CENSORED[:5]}, 5, 2)
    late = _one({"a": FAST, "b": CENSORED}, 5, 2)
    assert early == late


def test_fewer_seeds_than_one_interim_continue_with_the_missing_seeds():
    result = _one({"a": FAST[:3], "b": CENSORED[:3]}, 5, 3)
    assert (result.status, result.verdict, result.interim, result.more_seeds) == ("continue", "", 0, 2)
    assert np.isnan(result.difference) and (result.n_first, result.n_second) == (0, 0)
    assert result.reason.startswith("continue: 2 more seeds of each (interim 1 of 3 needs 5 seeds per arm")
    uneven = _one({"a": FAST[:3], "b": CENSORED[:5]}, 5, 3)
    assert (uneven.more_first, uneven.more_second, uneven.more_seeds) == (2, 0, 2)
    no_runs = _one({"a": np.array([]), "b": CENSORED[:1]}, 5, 3)
    assert (no_runs.more_first, no_runs.more_second) == (5, 4)


def test_a_partial_second_interim_asks_for_the_rest_of_it():
    result = _one({"a": SAME_A[:7], "b": SAME_B[:5]}, 5, 3)
    assert (result.status, result.interim, result.more_first, result.more_second) == ("continue", 1, 3, 5)
    assert result.reason.startswith("continue: 3 more seeds of a and 5 of b (interim 1 of 3,")


def test_same_distribution_continues_then_is_equal_at_the_last_interim():
    first = _one({"a": SAME_A[:5], "b": SAME_B[:5]}, 5, 2)
    assert (first.status, first.verdict, first.interim, first.more_seeds) == ("continue", "", 1, 5)
    assert abs(first.difference) < first.boundary
    assert first.reason.startswith("continue: 5 more seeds of each (interim 1 of 2, |mean difference| 0.6")
    last = _one({"a": SAME_A, "b": SAME_B}, 5, 2)
    assert (last.status, last.verdict, last.interim, last.more_seeds) == ("decided", "equal", 2, 0)
    assert last.reason.endswith("at the last interim)")


def test_swapping_first_and_second_swaps_faster_and_slower():
    for n, k in ((5, 3), (3, 3)):
        scores = {"a": FAST[: 2 * n], "b": CENSORED[: 2 * n]}
        forward, backward = _one(scores, n, k), _one(scores, n, k, pair=("b", "a"))
        assert (forward.verdict, backward.verdict) == ("faster", "slower")
        assert backward.difference == pytest.approx(-forward.difference)
        assert (backward.interim, backward.boundary) == (forward.interim, forward.boundary)


def test_higher_is_better_turns_the_verdict():
    assert _one({"a": FAST[:5], "b": CENSORED[:5]}, 5, 3, lower_is_better=False).verdict == "slower"


def test_output_is_reproducible_and_follows_the_seed():
    rng = np.random.default_rng(5)
    scores = {"a": rng.normal(50.0, 10.0, 10), "b": rng.normal(50.0, 10.0, 10)}
    assert _one(scores, 5, 2, seed=3) == _one(scores, 5, 2, seed=3)
    assert _one(scores, 5, 2, seed=3).boundary != _one(scores, 5, 2, seed=4).boundary


def test_early_acceptance_decides_a_tiny_difference_equal():
    """Equal means and no matched runs: |difference| 0 is reached by 4 of the 252 relabellings
    (1.6%), within the 2.5% (early_accept / 2) that interim 1 of 2 may accept."""
    scores = {"a": np.array([11.0, 47.0, 63.0, 72.0, 87.0]), "b": np.array([23.0, 31.0, 54.0, 79.0, 93.0])}
    assert _one(scores, 5, 2).status == "continue"  # no early acceptance by default
    result = _one(scores, 5, 2, early_accept=0.05)
    assert (result.status, result.verdict, result.interim) == ("decided", "equal", 1)
    assert "early acceptance" in result.reason


def test_several_pairs_step_down():
    """a is fast; b and c are censored alike: a beats both at interim 1, b against c is equal at the
    last interim; the pair that waits only for other pairs' arms asks for nothing."""
    scores = {"a": FAST, "b": CENSORED, "c": CENSORED.copy()}
    results = sequential_decision(scores, [("a", "b"), ("c", "a"), ("b", "c")], 5, 2)
    assert [(r.verdict, r.interim) for r in results] == [("faster", 1), ("slower", 1), ("equal", 2)]
    waiting = sequential_decision(
        {"a": SAME_A, "b": SAME_B, "c": SAME_A[:5], "d": SAME_B[:5]}, [("a", "b"), ("c", "d")], 5, 2
    )
    assert [(r.status, r.interim, r.more_seeds) for r in waiting] == [("continue", 1, 0), ("continue", 1, 5)]
    assert "waits for the other comparisons' arms" in waiting[0].reason


def test_rejection_boundary_is_the_smallest_value_few_enough_draws_exceed():
    """The boundary step alone: 100 surviving draws, 5 of them allowed above the boundary."""
    assert _rejection_boundary(np.arange(1.0, 101.0), 5) == (95.0, 5)
    ties = np.repeat([1.0, 2.0], 50)  # a coarse distribution: half the draws at each value
    assert _rejection_boundary(ties, 50) == (1.0, 50)
    assert _rejection_boundary(ties, 10) == (np.inf, 0)  # only the largest value qualifies: no rejection


def _clipped(rng: np.random.Generator, mean: float, runs: int) -> np.ndarray:
    """TTT-like runs: normal(mean, 15) epochs within [1, 100]; a run at 100 is censored there."""
    return np.clip(rng.normal(mean, 15.0, runs), 1.0, 100.0)


def _rate(
    means: tuple[float, ...], verdicts: set[str], repetitions: int, n: int = 5, interims: int = 2
) -> float:
    """The share of ``repetitions`` simulated scenarios (one arm per mean, all pairs) in which some
    pair ends with a verdict in ``verdicts``, each given its full ``interims * n`` seeds."""
    rng = np.random.default_rng(2024)
    arms = [f"arm{i}" for i in range(len(means))]
    pairs = list(itertools.combinations(arms, 2))
    hits = 0
    for repetition in range(repetitions):
        scores = {arm: _clipped(rng, mean, interims * n) for arm, mean in zip(arms, means, strict=True)}
        results = sequential_decision(scores, pairs, n, interims, permutations=2000, seed=repetition)
        assert all(r.decided for r in results)
        hits += any(r.verdict in verdicts for r in results)
    return hits / repetitions


def test_measured_error_rate_and_power_on_simulated_seeds():
    """Two equal arms, 200 times: a "faster"/"slower" in at most ~5% (0.09 allows for the Monte
    Carlo error of 200 repetitions); means 30 vs 70 epochs: "faster" in at least 90% within the
    cap of 2 interims of 5 seeds."""
    error = _rate((50.0, 50.0), {"faster", "slower"}, 200)
    power = _rate((30.0, 70.0), {"faster"}, 200)
    print(f"two equal arms: wrong verdict in {error:.3f}; 30 vs 70 epochs: faster in {power:.3f}")
    assert error <= 0.09
    assert power >= 0.90


def test_measured_family_wise_error_over_three_equal_arms():
    """Three equal arms, all three pairs, 200 times: some wrong verdict in at most ~5%."""
    error = _rate((50.0, 50.0, 50.0), {"faster", "slower"}, 200)
    print(f"three equal arms: some wrong verdict in {error:.3f}")
    assert error <= 0.09


@pytest.mark.slow
def test_measured_error_rates_at_more_repetitions():
    """The same, 2000 times (Monte Carlo error about 0.005): 0.065 would be 3 standard errors."""
    rates = {arms: _rate((50.0,) * arms, {"faster", "slower"}, 2000) for arms in (2, 3)}
    print(f"wrong verdicts over 2000 repetitions: {rates}")
    assert all(rate <= 0.065 for rate in rates.values())


@pytest.mark.parametrize(
    ("scores", "pairs", "options", "message"),
    [
        ({"a": FAST}, [("a", "z")], {}, "unknown arm 'z'"),
        ({"a": FAST}, [("a", "a")], {}, "compares an arm with itself"),
        ({"a": FAST, "b": FAST}, [("a", "b"), ("b", "a")], {}, "is given twice"),
        ({"a": FAST, "b": FAST}, [], {}, "at least one pair"),
        ({"a": np.array([20.0, np.nan]), "b": FAST}, [("a", "b")], {}, "non-finite score (nan) at run 1"),
        ({"a": np.array([20.0, np.inf]), "b": FAST}, [("a", "b")], {}, "at its horizon"),
        ({"a": FAST.reshape(2, 5), "b": FAST}, [("a", "b")], {}, "1-D array"),
        ({"a": FAST, "b": FAST}, [("a", "b")], {"n_per_interim": 0}, "n_per_interim must be an integer >= 1"),
        ({"a": FAST, "b": FAST}, [("a", "b")], {"max_interims": 0}, "max_interims must be an integer >= 1"),
        ({"a": FAST, "b": FAST}, [("a", "b")], {"alpha": 1.5}, "alpha must be in (0, 1)"),
        ({"a": FAST, "b": FAST}, [("a", "b")], {"early_accept": -0.1}, "early_accept must be in [0, 1)"),
        ({"a": FAST, "b": FAST}, [("a", "b")], {"permutations": 30}, "use at least 40"),
    ],
)
def test_bad_input_raises_one_clear_line(scores, pairs, options, message):
    settings = {"n_per_interim": 5, "max_interims": 2} | options
    with pytest.raises(ModbenchError) as error:
        sequential_decision(scores, pairs, **settings)
    assert message in str(error.value) and "\n" not in str(error.value)
