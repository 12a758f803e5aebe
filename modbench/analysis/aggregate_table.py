"""Aggregates across scenarios: per arm, the IQM of its runs' areas and its probability of
improvement over the reference arm, with rliable's definitions and the intervals the seed count
allows (README: "Metrics, the report and the regression gate").
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from modbench.analysis import metrics
from modbench.analysis.measures import own_auc
from modbench.analysis.results import TASK, ArmCurves, ResultSet
from modbench.analysis.stats import MIN_SEEDS_FOR_CI, NAN, Interval, interval_label

#: score name -> (arm, evaluations) -> ``(n_runs,)``: each run's area over its first evaluations
SCORES: dict[str, Callable[[ArmCurves, int], np.ndarray]] = {
    "task success AUC": lambda a, points: own_auc(a, TASK, points),
    "module success AUC (mean over modules)": lambda a, points: (
        np.mean([own_auc(a, m, points) for m in a.modules], axis=0) if a.modules else own_auc(a, TASK, points)
    ),
}
MODULE_SCORE = "module success AUC (mean over modules)"  # compared only between identical module sets


def _module_ids(arm: ArmCurves) -> set[tuple[str, str, str]]:
    return {arm.module_id(m) for m in arm.modules}


@dataclass(frozen=True)
class Aggregate:
    """IQM and probability of improvement of one arm across scenarios; intervals of the kind
    their labels say (``modbench.analysis.stats``; NaN bounds from 1 seed)."""

    arm: str
    score: str
    scenarios: tuple[str, ...]
    iqm: tuple[float, float, float]  # point, low, high
    improvement: tuple[float, float, float] | None  # P(arm > reference), None for a reference arm
    iqm_label: str = ""
    improvement_label: str = ""


def aggregates(results: ResultSet, reps: int = 2000, seed: int = 0) -> list[Aggregate]:
    """IQM and probability of improvement over the reference, per arm name, across the scenarios
    where the arm has runs, with intervals by the seed count (``_interval``: rliable's
    stratified-bootstrap 95% interval from 5 runs per scenario, its range from 2-4, none from 1).
    Each area covers the evaluations every run of the arm (and of the reference, where compared)
    has of its own. The probability of improvement is given when every one of those scenarios has
    a reference arm with runs, and for the module score only where the arm and the reference have
    the same modules (``ArmCurves.module_id``)."""
    out = []
    arm_names = list(dict.fromkeys(arm for s in results.scenarios for arm, _ in s.arms))
    for score_name, score in SCORES.items():
        for arm_name in arm_names:
            scenarios, arm_scores, reference_scores = [], [], []
            for s in results.scenarios:
                arm = results.arm(s.name, arm_name)
                if arm is None:
                    continue
                scenarios.append(s.name)
                reference = results.arm(s.name, s.reference) if s.reference else None
                compared = (
                    reference is not None and reference is not arm
                    and (score_name != MODULE_SCORE or _module_ids(reference) == _module_ids(arm))
                )  # fmt: skip
                if reference is not None and compared:
                    points = min(arm.own_points(), reference.own_points())
                    reference_scores.append(score(reference, points))
                    arm_scores.append(score(arm, points))
                else:
                    arm_scores.append(score(arm, arm.own_points()))
            if not scenarios:
                continue
            x = _score_matrix(arm_scores)
            iqm = _interval([x], lambda a: metrics.iqm(a), reps, seed)
            improvement, improvement_label = None, ""
            if len(reference_scores) == len(scenarios):
                y = _score_matrix(reference_scores)
                improvement = _interval([x, y], metrics.probability_of_improvement, reps, seed)
                improvement_label = interval_label(x.shape[0], y.shape[0])
            out.append(
                Aggregate(
                    arm_name, score_name, tuple(scenarios), iqm, improvement,
                    interval_label(x.shape[0]), improvement_label,
                )
            )  # fmt: skip
    return out


def _score_matrix(per_scenario: list[np.ndarray]) -> np.ndarray:
    """``(n_runs, n_scenarios)`` from one ``(n_runs_i,)`` array per scenario (cut to the fewest runs)."""
    n = min(len(a) for a in per_scenario)
    return np.stack([a[:n] for a in per_scenario], axis=1)


def _interval(scores: list[np.ndarray], statistic: Callable[..., float], reps: int, seed: int) -> Interval:
    """``statistic(*scores)`` (each ``(n_runs, n_scenarios)``; increasing in the first, decreasing in
    the others) and its interval by the seed count of ``modbench.analysis.stats``: none from 1 run per
    scenario; from 2-4 the range of the stratified bootstrap, i.e. the statistic at its extreme
    resamples (every scenario's worst run of the arm against the best of the reference, and the
    reverse); from 5 rliable's stratified-bootstrap 95% interval."""
    from rliable import library

    fewest = min(s.shape[0] for s in scores)
    if fewest < MIN_SEEDS_FOR_CI:
        point = float(statistic(*scores))
        if fewest == 1:
            return point, NAN, NAN

        def extreme(first: Callable[..., np.ndarray], rest: Callable[..., np.ndarray]) -> float:
            picks = [first, *[rest] * (len(scores) - 1)]
            at = [np.broadcast_to(pick(s, axis=0), s.shape) for pick, s in zip(picks, scores, strict=True)]
            return float(statistic(*at))

        return point, extreme(np.min, np.max), extreme(np.max, np.min)

    # rliable's stratified bootstrap draws its resamples from numpy's global generator (it ignores
    # random_state there): seeded here, and put back, so that the interval follows ``seed`` alone
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        point, interval = library.get_interval_estimates(
            {"x": scores if len(scores) > 1 else scores[0]},
            lambda *a: np.array([statistic(*a)]),
            reps=reps,
            random_state=np.random.RandomState(seed),
        )
    finally:
        np.random.set_state(saved)
    return float(point["x"][0]), float(interval["x"][0][0]), float(interval["x"][1][0])
