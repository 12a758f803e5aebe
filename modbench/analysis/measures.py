"""What the tables read off one arm's curves: each run's own area and time to threshold, the
labels of its asymptote's window and its decomposition, whether two arms measure the same module,
and the band of the curves. The metric definitions are README's "Metrics, the report and the
regression gate"; the arithmetic is ``modbench.analysis.metrics``'.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from modbench.analysis import metrics
from modbench.analysis.results import ASYMPTOTE_LAST, TASK, ArmCurves
from modbench.analysis.stats import seed_interval


def decomposition_label(arm: ArmCurves) -> str:
    """The arm's decomposition by name and content digest (``centre 0672a59e``), for tables."""
    return " ".join(part for part in (arm.decomposition, arm.modules_digest) if part) or "unknown"


def window_span(windows: Iterable[int]) -> str:
    """How many own evaluations some asymptotes average: "3", or "1-3" where they differ
    (``ASYMPTOTE_LAST`` when there are none)."""
    counts = sorted({int(k) for k in windows}) or [ASYMPTOTE_LAST]
    return f"{counts[0]}" if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"


def last_label(*arms: ArmCurves) -> str:
    """How many own evaluations the arms' asymptotes average, for a label: "last 3 evaluations",
    or, where a run has fewer, "last 2 evaluations" / "last 1-3 evaluations"."""
    span = window_span(k for arm in arms for k in arm.own_window())
    return f"last {span} evaluation{'' if span == '1' else 's'}"


def own_auc(arm: ArmCurves, quantity: str, points: int) -> np.ndarray:
    """``(n_runs,)`` the area under each run's curve of ``quantity`` over its first ``points``
    evaluations (at most ``ArmCurves.own_points``: its own, never a carried-forward one)."""
    return metrics.area_under_curve(arm.quantity(quantity)[:, :points], arm.env_steps[:points])


def area_note(arm: ArmCurves, points: int) -> str:
    """The note of an area over fewer evaluations than the arm's grid: the epochs it covers."""
    if points >= arm.epochs.size:
        return ""
    last = arm.epochs[points - 1]
    return f"over epochs 0-{last:g}, the evaluations every compared run has (runs stopped early)"


def same_quantity(arm: ArmCurves, other: ArmCurves, quantity: str) -> bool:
    """Whether ``other`` measures ``quantity`` as ``arm`` does: the task, or the same module (task,
    decomposition content and name: ``ArmCurves.module_id``)."""
    if quantity == TASK:
        return True
    return (
        quantity in arm.modules
        and quantity in other.modules
        and (arm.module_id(quantity) == other.module_id(quantity))
    )


def unmatched_modules(arm: ArmCurves, other: ArmCurves) -> list[str]:
    """The modules of ``arm`` that ``other`` does not have (by ``ArmCurves.module_id``)."""
    return [m for m in arm.modules if not same_quantity(arm, other, m)]


def arm_ttt(arm: ArmCurves, quantity: str, x: np.ndarray, threshold: float, window: int) -> np.ndarray:
    """``(n_runs,)`` time to threshold of each run on its own evaluations (``ArmCurves.measured``)."""
    reached = arm.reached_at_end(quantity, threshold, window)
    return metrics.time_to_threshold(arm.measured(quantity), x, threshold, window, reached)


def curve_band(curves: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and band at each evaluation, of the kind ``interval_label(n_runs)`` names (range from
    2-4 seeds, 95% bootstrap CI from 5, NaN from 1); ``(n_runs, n_points)`` -> three ``(n_points,)``."""
    stats = np.array([seed_interval(curves[:, j], seed=seed) for j in range(curves.shape[1])])
    return stats[:, 0], stats[:, 1], stats[:, 2]
