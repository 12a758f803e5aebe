"""Statistics across seeds: pure functions on arrays."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def bootstrap_ci(
    values: np.ndarray, confidence: float = 0.95, n_boot: int = 10_000, seed: int = 0
) -> tuple[float, float, float]:
    """Mean of ``values`` (shape ``(n_runs,)``) and its percentile-bootstrap confidence interval.

    With one run the interval is the single value (no spread can be estimated from one seed).
    Returns ``(mean, low, high)``.
    """
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    if values.size == 0:
        raise ValueError("bootstrap_ci needs at least one value")
    mean = float(values.mean())
    if values.size == 1:
        return mean, mean, mean
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, values.size, size=(n_boot, values.size))].mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    return mean, float(low), float(high)


def first_crossing(x: np.ndarray, y: np.ndarray, threshold: float) -> float | None:
    """The first ``x`` at which ``y >= threshold`` (``x``, ``y``: shape ``(n_points,)``), else None."""
    hits = np.flatnonzero(np.asarray(y) >= threshold)
    return float(np.asarray(x)[hits[0]]) if hits.size else None


def bootstrap_two_sample_ci(
    a: np.ndarray,
    b: np.ndarray,
    statistic: Callable[[np.ndarray, np.ndarray], float],
    confidence: float = 0.95,
    n_boot: int = 5_000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``statistic(a, b)`` and its percentile-bootstrap interval, resampling ``a`` (shape ``(n_a,)``)
    and ``b`` (shape ``(n_b,)``) independently: for differences and ratios between two arms.

    With one value on both sides the interval is the point. NaN resamples (a ratio over 0) are
    left out of the interval; if all are NaN the interval is NaN. Returns ``(point, low, high)``.
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1)
    b = np.asarray(b, dtype=np.float64).reshape(-1)
    if a.size == 0 or b.size == 0:
        raise ValueError("bootstrap_two_sample_ci needs at least one value on each side")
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
        return point, float("nan"), float("nan")
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(draws, [alpha, 1.0 - alpha])
    return point, float(low), float(high)
