"""Statistics across seeds: pure functions on arrays, and what kind of interval each one is.

The interval printed with a value depends on how many seeds it rests on (``interval_label``):

- 1 seed: no interval, the value alone ("1 seed: no interval"); ``low`` and ``high`` are NaN.
- 2 to 4 seeds: the range ("range (n=k)"), the smallest and largest value the statistic takes
  over every resample of the seeds: for a mean, the min and max of the per-seed values; for a
  comparison of two arms, the extremes over single-seed comparisons (one seed of each arm). A 95%
  percentile bootstrap interval is no more than that with so few seeds: with 2 or 3 seeds it IS
  the range (the resample made of the lowest seed alone has probability 1/4 or 1/27, above the
  2.5% tail; two arms of 2 seeds: 1/16), and with 4 it is a somewhat narrower cut of the same 35
  possible resample means whose 95% coverage is nominal only. Calling any of them a "95% CI"
  would claim a coverage that 2-4 seeds cannot give, so the range is what is shown.
- 5 seeds or more: the 95% percentile-bootstrap confidence interval ("95% CI (n=k)").
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

MIN_SEEDS_FOR_CI = 5  # from this many seeds an interval is a 95% bootstrap CI; below, the range
NO_INTERVAL = "1 seed: no interval"
Interval = tuple[float, float, float]  # (value, low, high)
NAN = float("nan")


def _runs(values: np.ndarray, caller: str, where: str = "") -> np.ndarray:
    """``values`` as a flat float64 array of at least one value (``caller`` names who asked)."""
    runs = np.asarray(values, dtype=np.float64).reshape(-1)
    if runs.size == 0:
        raise ValueError(f"{caller} needs at least one value{where}")
    return runs


def interval_label(n: int, n_other: int | None = None) -> str:
    """What ``seed_interval`` (``n`` seeds) or ``two_sample_interval`` (``n`` against ``n_other``)
    gives: ``"1 seed: no interval"``, ``"range (n=k)"`` or ``"95% CI (n=k)"`` (two samples:
    ``"n=k vs m"``); the kind follows the smaller sample."""
    smallest = n if n_other is None else min(n, n_other)
    counts = f"n={n}" if n_other is None else f"n={n} vs {n_other}"
    if smallest <= 1:
        return NO_INTERVAL
    return f"range ({counts})" if smallest < MIN_SEEDS_FOR_CI else f"95% CI ({counts})"


def seed_interval(values: np.ndarray, seed: int = 0) -> Interval:
    """Mean of ``values`` (shape ``(n_runs,)``) and its interval, of the kind ``interval_label``
    names: none (NaN) from 1 seed, the min-max range from 2-4, ``bootstrap_ci`` from 5."""
    values = _runs(values, "seed_interval")
    mean = float(values.mean())
    if values.size == 1:
        return mean, NAN, NAN
    if values.size < MIN_SEEDS_FOR_CI:
        return mean, float(values.min()), float(values.max())
    return bootstrap_ci(values, seed=seed)


def two_sample_interval(
    a: np.ndarray, b: np.ndarray, statistic: Callable[[np.ndarray, np.ndarray], float], seed: int = 0
) -> Interval:
    """``statistic(a, b)`` (``a``: ``(n_a,)``, ``b``: ``(n_b,)``) and its interval, of the kind
    ``interval_label(n_a, n_b)`` names: none (NaN) when a side has 1 seed or the value itself is
    undefined (NaN); from 2-4 seeds on the smaller side the range of ``statistic`` over single-seed
    comparisons ``(a[i], b[j])`` (the resamples at the extremes; NaN comparisons left out); from 5
    ``bootstrap_two_sample_ci``."""
    a, b = (_runs(x, "two_sample_interval", " on each side") for x in (a, b))
    point = float(statistic(a, b))
    if not np.isfinite(point) or min(a.size, b.size) == 1:
        return point, NAN, NAN
    if min(a.size, b.size) >= MIN_SEEDS_FOR_CI:
        return bootstrap_two_sample_ci(a, b, statistic, seed=seed)
    with np.errstate(divide="ignore", invalid="ignore"):
        pairs = np.array([statistic(a[i : i + 1], b[j : j + 1]) for i, j in np.ndindex(a.size, b.size)])
    pairs = pairs[np.isfinite(pairs)]
    if pairs.size == 0:
        return point, NAN, NAN
    return point, float(pairs.min()), float(pairs.max())


def bootstrap_ci(
    values: np.ndarray, confidence: float = 0.95, n_boot: int = 10_000, seed: int = 0
) -> Interval:
    """Mean of ``values`` (shape ``(n_runs,)``) and its percentile-bootstrap confidence interval.

    With one run the interval is the single value (no spread can be estimated from one seed).
    Returns ``(mean, low, high)``. Metric tables use ``seed_interval``, which calls this from 5 seeds.
    """
    values = _runs(values, "bootstrap_ci")
    mean = float(values.mean())
    if values.size == 1:
        return mean, mean, mean
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, values.size, size=(n_boot, values.size))].mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    return mean, float(low), float(high)


def first_crossing(x: np.ndarray, y: np.ndarray, threshold: float) -> float | None:
    """The first ``x`` at which ``y >= threshold`` (``x``, ``y``: shape ``(n_points,)``), else None.

    NaN values of ``y`` never cross."""
    hits = np.flatnonzero(np.asarray(y) >= threshold)
    return float(np.asarray(x)[hits[0]]) if hits.size else None


def bootstrap_two_sample_ci(
    a: np.ndarray,
    b: np.ndarray,
    statistic: Callable[[np.ndarray, np.ndarray], float],
    confidence: float = 0.95,
    n_boot: int = 5_000,
    seed: int = 0,
) -> Interval:
    """``statistic(a, b)`` and its percentile-bootstrap interval, resampling ``a`` (shape ``(n_a,)``)
    and ``b`` (shape ``(n_b,)``) independently: for differences and ratios between two arms.

    With one value on both sides the interval is the point. NaN resamples (a ratio over 0) are
    left out of the interval; if all are NaN the interval is NaN. Returns ``(point, low, high)``.
    """
    a, b = (_runs(x, "bootstrap_two_sample_ci", " on each side") for x in (a, b))
    point = float(statistic(a, b))
    if a.size == 1 and b.size == 1:
        return point, point, point
    rng = np.random.default_rng(seed)
    ia = rng.integers(0, a.size, size=(n_boot, a.size))
    ib = rng.integers(0, b.size, size=(n_boot, b.size))
    with np.errstate(divide="ignore", invalid="ignore"):
        draws = np.array([statistic(a[i], b[j]) for i, j in zip(ia, ib, strict=True)], dtype=np.float64)
    draws = draws[np.isfinite(draws)]
    if draws.size == 0:
        return point, NAN, NAN
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(draws, [alpha, 1.0 - alpha])
    return point, float(low), float(high)
