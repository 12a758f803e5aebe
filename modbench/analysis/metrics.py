"""Transfer metrics: pure functions on arrays.

Shapes, as every docstring states them:

- ``curves``: ``(n_runs, n_points)``, one learning curve per run (seed), the value (test success
  rate, a module's success rate, or the mean return) at each evaluation; column 0 is the
  evaluation before any training (epoch 0). A NaN is an evaluation the run does not have (it
  ended earlier, e.g. by a stop rule): it never counts as reaching a threshold.
- ``x``: ``(n_points,)``, where each evaluation was taken (epochs or env steps), increasing.
- ``ttt``: ``(n_runs,)``, a time to threshold per run from ``time_to_threshold``; ``inf`` is a
  censored run (it did not reach the threshold within its budget).
- ``scores``: ``(n_runs, n_tasks)``, one scalar per run and scenario, for the aggregates.

"transfer" arrays come from an arm that transfers, "scratch" arrays from the arm it is compared
with: the thesis' DDPG+HER from scratch, or the arm's own untransferred twin. Conversion from a
results folder into these arrays happens in one place, ``modbench.analysis.results``.

Time to threshold: the thesis reads "epochs to 60% success" off curves of 10 test episodes per
evaluation, where one lucky evaluation can touch 60% and fall back. Here a run reaches the
threshold at the first evaluation where the mean of ``TTT_WINDOW`` (3) consecutive evaluations is
at least the threshold, and the time reported is the *last* evaluation of that window (the first
moment one could know it); ``window=1`` gives the plain first single-evaluation crossing, kept as
a labelled alternative.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from modbench.analysis.stats import first_crossing

THRESHOLD = 0.6  # the thesis' "epochs to reach 60% success"
TTT_WINDOW = 3  # evaluations averaged before a run counts as having reached the threshold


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


def floor_adjusted(success: np.ndarray | float, floor: float) -> np.ndarray:
    """Success above the task's trivial floor, on the scale of what was left to learn.

    ``(success - floor) / (1 - floor)``, elementwise on ``success`` (any shape, e.g. ``(n_runs,)``);
    ``floor``: the fraction of resets already solved before acting (``modbench.experiments.floors``). 0 is
    "no better than not acting at all", 1 is "every episode solved"; nothing is clipped, so a
    negative value means the policy solves fewer episodes than the reset state alone does (it
    moves objects that were already at their goal away from it). NaN when the floor is 1.
    """
    success = np.asarray(success, dtype=np.float64)
    if floor >= 1.0:
        return np.full(success.shape, np.nan)
    return (success - floor) / (1.0 - floor)


def running_mean(curves: np.ndarray, window: int = TTT_WINDOW) -> np.ndarray:
    """Mean of each ``window`` consecutive evaluations, placed at the window's last evaluation.

    ``(n_runs, n_points)`` -> ``(n_runs, n_points)``; the first ``window - 1`` columns are NaN (not
    enough evaluations yet), and so is every window holding a NaN (an evaluation the run lacks).
    """
    curves = _curves(curves)
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    out = np.full(curves.shape, np.nan)
    if curves.shape[1] >= window:
        windows = np.lib.stride_tricks.sliding_window_view(curves, window, axis=1)
        out[:, window - 1 :] = windows.mean(axis=2)
    return out


def time_to_threshold(
    curves: np.ndarray,
    x: np.ndarray,
    threshold: float = THRESHOLD,
    window: int = TTT_WINDOW,
    reached_at_end: np.ndarray | None = None,
) -> np.ndarray:
    """The ``x`` at which each run reaches ``threshold``; ``inf`` if it never does.

    ``(n_runs, n_points)``, ``x`` ``(n_points,)`` -> ``(n_runs,)``. A run reaches the threshold at
    the first evaluation where the mean of ``window`` consecutive evaluations is ``>= threshold``;
    the ``x`` returned is the last evaluation of that window (``window=1``: the first single
    evaluation at the threshold). ``reached_at_end`` (``(n_runs,)`` bool, optional) flags runs
    known to have reached the threshold when they ended (a stop rule ended them for it): if their
    evaluations show no crossing, they count as reached at their last evaluation (last non-NaN).
    An ``inf`` is a censored observation: the run did not reach the threshold within its budget.
    """
    curves = _curves(curves)
    x = np.asarray(x, dtype=np.float64)
    means = running_mean(curves, window)
    out = np.empty(curves.shape[0])
    for i, mean in enumerate(means):
        hit = first_crossing(x, mean, threshold)
        if hit is None and reached_at_end is not None and reached_at_end[i]:
            hit = float(x[np.flatnonzero(np.isfinite(curves[i]))[-1]])
        out[i] = np.inf if hit is None else hit
    return out


def seed_mean_crossing(
    curves: np.ndarray, x: np.ndarray, threshold: float = THRESHOLD, window: int = 1
) -> float:
    """Where the mean curve over seeds reaches ``threshold`` (what one reads off a plot of it).

    ``(n_runs, n_points)``, ``x`` ``(n_points,)`` -> float: the runs are averaged at each
    evaluation, then ``time_to_threshold`` of that one curve (by default its plain first
    crossing, ``window=1``); ``inf`` if the mean curve never reaches it.
    """
    mean = _curves(curves).mean(axis=0, keepdims=True)
    return float(time_to_threshold(mean, x, threshold, window)[0])


def restricted_mean_ttt(ttt: np.ndarray, horizon: float) -> float:
    """Restricted mean time to threshold (RMST): the mean of ``min(ttt, horizon)``.

    ``ttt``: ``(n_runs,)`` (``inf`` = censored), ``horizon``: the budget's last ``x``. A censored
    run counts as the horizon, so with censored runs the value is a lower bound on the mean time
    (the number censored must be shown with it: ``censored_count``).
    """
    ttt = np.asarray(ttt, dtype=np.float64)
    return float(np.minimum(ttt, horizon).mean())


def censored_count(ttt: np.ndarray) -> int:
    """How many runs of ``ttt`` (``(n_runs,)``) never reached the threshold (``inf``)."""
    return int(np.isinf(np.asarray(ttt, dtype=np.float64)).sum())


def kaplan_meier_median(ttt: np.ndarray, horizon: float) -> float:
    """The Kaplan-Meier median time to threshold; NaN when fewer than half of the runs reached it.

    ``ttt``: ``(n_runs,)`` (``inf`` = censored at ``horizon``). The product-limit estimate of the
    fraction still below the threshold, ``S(t) = prod over reach times t_j <= t of (1 - d_j / n_j)``
    (``d_j`` runs reach it at ``t_j``, ``n_j`` runs have not reached it before ``t_j``), and the
    median is the first ``t_j`` where ``S <= 0.5``. Every run here is censored at the same
    horizon, after every reach time, so this is the ``ceil(n/2)``-th smallest reach time.
    """
    ttt = np.asarray(ttt, dtype=np.float64)
    times = np.minimum(ttt, horizon)
    reached = np.isfinite(ttt)
    survival = 1.0
    for t in np.unique(times[reached]):
        at_risk = int((times >= t).sum())
        survival *= 1.0 - int((reached & (times == t)).sum()) / at_risk
        if survival <= 0.5:
            return float(t)
    return float("nan")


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


def ttt_reduction(
    ttt_transfer: np.ndarray, ttt_scratch: np.ndarray, horizon: float, scratch_horizon: float | None = None
) -> Reduction:
    """The thesis' headline: reduction in time to threshold, from restricted mean times over runs.

    ``ttt_transfer``: ``(n_t,)``, ``ttt_scratch``: ``(n_s,)`` from ``time_to_threshold`` (``inf``
    = censored); ``horizon``: the budget (last ``x``), used as the time of censored runs;
    ``scratch_horizon``: the scratch arm's, when its budget differs (default ``horizon``).
    """
    t, s = np.asarray(ttt_transfer, dtype=np.float64), np.asarray(ttt_scratch, dtype=np.float64)
    t_censored, s_censored = censored_count(t) > 0, censored_count(s) > 0
    if t_censored and s_censored:
        return Reduction(float("nan"), "undefined")
    s_mean = restricted_mean_ttt(s, horizon if scratch_horizon is None else scratch_horizon)
    if s_mean <= 0:
        return Reduction(float("nan"), "undefined")
    kind = "lower bound" if s_censored else "upper bound" if t_censored else "exact"
    return Reduction(1.0 - restricted_mean_ttt(t, horizon) / s_mean, kind)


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
