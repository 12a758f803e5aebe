"""Statistics across seeds: pure functions on arrays."""

from __future__ import annotations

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
