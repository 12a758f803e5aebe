"""Transfer metrics: pure functions on arrays.

Shapes, as every docstring states them:

- ``curves``: ``(n_runs, n_points)``, one learning curve per run (seed), the value (test success
  rate, a module's success rate, or the mean return) at each evaluation; column 0 is the
  evaluation before any training (epoch 0).
- ``x``: ``(n_points,)``, where each evaluation was taken (epochs or env steps), increasing.
- ``scores``: ``(n_runs, n_tasks)``, one scalar per run and scenario, for the aggregates.

"transfer" arrays come from an arm that transfers, "scratch" arrays from the reference arm
that learns from scratch (the thesis' DDPG+HER). Conversion from a results folder into these
arrays happens in one place, ``modbench.analysis``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from modbench.stats import first_crossing

THRESHOLD = 0.6  # the thesis' "epochs to reach 60% success"


def initial_performance(curves: np.ndarray, first: int = 1) -> np.ndarray:
    """Mean of each run's first ``first`` evaluations; ``(n_runs, n_points)`` -> ``(n_runs,)``."""
    curves = _curves(curves)
    return curves[:, :first].mean(axis=1)


def jumpstart(transfer: np.ndarray, scratch: np.ndarray, first: int = 1) -> float:
    """Initial performance with transfer minus without (means over runs).

    ``transfer``: ``(n_t, n_points)``, ``scratch``: ``(n_s, n_points)``.
    """
    return float(initial_performance(transfer, first).mean() - initial_performance(scratch, first).mean())


def asymptotic_performance(curves: np.ndarray, last: int = 3) -> np.ndarray:
    """Mean of each run's last ``last`` evaluations; ``(n_runs, n_points)`` -> ``(n_runs,)``."""
    curves = _curves(curves)
    return curves[:, -min(last, curves.shape[1]) :].mean(axis=1)


def area_under_curve(curves: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Trapezoid area under each curve divided by the x range: the curve's mean level over training.

    ``(n_runs, n_points)`` and ``x`` ``(n_points,)`` -> ``(n_runs,)``; for a success curve it lies
    in [0, 1] ("total reward" of the thesis when the curve is the mean return). One point: its value.
    """
    curves, x = _curves(curves), np.asarray(x, dtype=np.float64)
    if curves.shape[1] != x.shape[0]:
        raise ValueError(f"curves have {curves.shape[1]} points but x has {x.shape[0]}")
    if x.shape[0] == 1:
        return curves[:, 0].copy()
    widths = np.diff(x)
    return ((curves[:, 1:] + curves[:, :-1]) / 2.0 * widths).sum(axis=1) / (x[-1] - x[0])


def transfer_ratio(area_transfer: np.ndarray, area_scratch: np.ndarray) -> float:
    """Mean area with transfer over mean area without; ``(n_t,)``, ``(n_s,)`` -> float.

    NaN when the scratch area is 0 (the ratio is not defined: nothing to compare with).
    """
    scratch = float(np.mean(area_scratch))
    return float(np.mean(area_transfer)) / scratch if scratch > 0 else float("nan")


def forward_transfer(area_transfer: np.ndarray, area_scratch: np.ndarray) -> np.ndarray:
    """Continual World's forward transfer of each transfer run: ``(AUC - AUC_b) / (1 - AUC_b)``.

    ``area_transfer``: ``(n_t,)`` areas of success curves (in [0, 1]), ``area_scratch``: ``(n_s,)``;
    ``AUC_b`` is the mean scratch area. Returns ``(n_t,)``; NaN where ``AUC_b`` is 1 (nothing left
    to gain).
    """
    base = float(np.mean(area_scratch))
    area = np.asarray(area_transfer, dtype=np.float64)
    if base >= 1.0:
        return np.full(area.shape, np.nan)
    return (area - base) / (1.0 - base)


def time_to_threshold(curves: np.ndarray, x: np.ndarray, threshold: float = THRESHOLD) -> np.ndarray:
    """The first ``x`` at which each run's curve reaches ``threshold``; ``inf`` if it never does.

    ``(n_runs, n_points)``, ``x`` ``(n_points,)`` -> ``(n_runs,)``. An ``inf`` is a censored
    observation: the run did not reach the threshold within its budget (``x[-1]``).
    """
    curves = _curves(curves)
    out = np.empty(curves.shape[0])
    for i, curve in enumerate(curves):
        hit = first_crossing(np.asarray(x), curve, threshold)
        out[i] = np.inf if hit is None else hit
    return out


@dataclass(frozen=True)
class Reduction:
    """``1 - TTT_transfer / TTT_scratch`` and what kind of number it is.

    ``kind``: ``exact`` (every run reached the threshold), ``lower bound`` (some scratch runs never
    did: their time counts as the budget, so the true reduction is at least ``value``), ``upper
    bound`` (some transfer runs never did) or ``undefined`` (censored on both sides, or nothing
    reached it: ``value`` is NaN).
    """

    value: float
    kind: str


def ttt_reduction(ttt_transfer: np.ndarray, ttt_scratch: np.ndarray, horizon: float) -> Reduction:
    """The thesis' headline: reduction in time to threshold, from mean times over runs.

    ``ttt_transfer``: ``(n_t,)``, ``ttt_scratch``: ``(n_s,)`` from ``time_to_threshold`` (``inf``
    = censored); ``horizon``: the budget (last ``x``), used as the time of censored runs.
    """
    t, s = np.asarray(ttt_transfer, dtype=np.float64), np.asarray(ttt_scratch, dtype=np.float64)
    t_censored, s_censored = bool(np.isinf(t).any()), bool(np.isinf(s).any())
    if t_censored and s_censored:
        return Reduction(float("nan"), "undefined")
    t_mean = float(np.where(np.isinf(t), horizon, t).mean())
    s_mean = float(np.where(np.isinf(s), horizon, s).mean())
    if s_mean <= 0:
        return Reduction(float("nan"), "undefined")
    kind = "lower bound" if s_censored else "upper bound" if t_censored else "exact"
    return Reduction(1.0 - t_mean / s_mean, kind)


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean over all runs and tasks (rliable's ``aggregate_iqm``); ``(n_runs, n_tasks)``."""
    from rliable import metrics

    return float(metrics.aggregate_iqm(np.asarray(scores, dtype=np.float64)))


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> float:
    """P(X > Y) (ties count half), averaged over tasks (rliable's definition, Mann-Whitney U).

    ``scores_x``: ``(n_runs_x, n_tasks)``, ``scores_y``: ``(n_runs_y, n_tasks)``.
    """
    from rliable import metrics

    x, y = np.asarray(scores_x, dtype=np.float64), np.asarray(scores_y, dtype=np.float64)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"scores have {x.shape[1]} and {y.shape[1]} tasks")
    return float(metrics.probability_of_improvement(x, y))


def _curves(curves: np.ndarray) -> np.ndarray:
    array = np.asarray(curves, dtype=np.float64)
    if array.ndim != 2 or array.shape[0] == 0 or array.shape[1] == 0:
        raise ValueError(f"curves must have shape (n_runs, n_points), got {array.shape}")
    return array
