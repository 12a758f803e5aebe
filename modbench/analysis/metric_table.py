"""The metric table of a result set: every metric of every arm, for the task and each module, and
every arm against its scenario's reference arm (DDPG+HER from scratch), against its untransferred
twin and in the pairs a scenario declares, each with the interval ``modbench.analysis.stats``
gives for its seeds (README: "Metrics, the report and the regression gate"). The report, the
claims and the regression gate read these rows.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from modbench.analysis import metrics
from modbench.analysis.measures import area_note, arm_ttt, last_label, own_auc, same_quantity
from modbench.analysis.results import (
    ASYMPTOTE_LAST,
    JUMPSTART_FIRST,
    PAIR_SUFFIX,
    SINGLE_CURVE,
    TASK,
    TWIN_SUFFIX,
    ArmCurves,
    ResultSet,
)
from modbench.analysis.stats import NAN, Interval, interval_label, seed_interval, two_sample_interval


@dataclass(frozen=True)
class MetricRow:
    """One metric of one quantity of one arm, with its interval over seeds (``interval_label`` says
    which kind: ``modbench.analysis.stats``).

    ``n_reference``: the runs of the arm compared with (comparison rows) or of the scenario's
    DDPG+HER reference (the arm's own rows; 0 for the reference arm itself and where there is none).
    ``against``: the arm a comparison row compares with: the scenario's DDPG+HER arm (metrics
    ``jumpstart``, ...) or the arm's untransferred twin (``jumpstart_vs_twin``, ...); "" otherwise.
    ``n_censored``: time-to-threshold rows: the runs that never reached the threshold.
    """

    scenario: str
    arm: str
    quantity: str  # "task" or a module name
    metric: str
    value: float
    low: float
    high: float
    n_runs: int
    n_reference: int
    note: str = ""
    interval_label: str = ""
    against: str = ""
    n_censored: int = 0

    def record(self) -> dict[str, Any]:
        return {
            k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in asdict(self).items()
        }


def metric_rows(
    results: ResultSet, threshold: float = metrics.THRESHOLD, floors: dict[str, float] | None = None
) -> list[MetricRow]:
    """Every metric for every arm and quantity (task and modules) of every scenario, and every
    comparison of an arm with its scenario's DDPG+HER arm and with its twin. ``floors``: task id ->
    trivial floor (``modbench.experiments.floors``): adds the target's task success above the floor."""
    out = []
    for scenario in results.scenarios:
        reference = results.arm(scenario.name, scenario.reference) if scenario.reference else None
        floor = (floors or {}).get(scenario.target)
        for arm_name, _ in scenario.arms:
            arm = results.arm(scenario.name, arm_name)
            if arm is None:
                continue
            base = reference if reference is not None and reference.arm != arm.arm else None
            twin_name = scenario.twins.get(arm_name)
            twin = results.arm(scenario.name, twin_name) if twin_name and twin_name != arm_name else None
            for quantity in (TASK, *arm.modules):
                comparable = base is not None and same_quantity(arm, base, quantity)
                n_ref = len(base.seeds) if base is not None and comparable else 0
                out += _arm_rows(arm, quantity, threshold, floor if quantity == TASK else None, n_ref)
                if base is not None and comparable:
                    out += _comparison_rows(arm, base, quantity, threshold, "")
                if twin is not None and same_quantity(arm, twin, quantity):
                    out += _comparison_rows(arm, twin, quantity, threshold, TWIN_SUFFIX)
                for against in (b for a, b in scenario.compare if a == arm_name):
                    other = results.arm(scenario.name, against)
                    if other is not None and same_quantity(arm, other, quantity):
                        out += _comparison_rows(arm, other, quantity, threshold, pair_suffix(against))
    return out


def pair_suffix(against: str) -> str:
    """The suffix of the comparisons of a declared pair (scenario key ``compare``): ``_vs:ARM``."""
    return f"{PAIR_SUFFIX}{against}"


def _arm_rows(
    arm: ArmCurves, quantity: str, threshold: float, floor: float | None, n_ref: int
) -> list[MetricRow]:
    curves, n = arm.quantity(quantity), len(arm.seeds)
    points = arm.own_points()
    auc, auc_note = own_auc(arm, quantity, points), area_note(arm, points)
    asymptote = arm.own_last(quantity)
    own_fewer = arm.stopped.any() or bool((arm.own_window() < ASYMPTOTE_LAST).any())
    asymptote_note = f"each run's own {last_label(arm)}" if own_fewer else ""

    def row(metric: str, stats: Interval, note: str = "", label: str = "", censored: int = 0) -> MetricRow:
        label = label or interval_label(n)
        return MetricRow(arm.scenario, arm.arm, quantity, metric, *stats, n, n_ref, note, label, "", censored)

    rows = [
        row("asymptotic", seed_interval(asymptote), asymptote_note),
        row("auc", seed_interval(auc), auc_note),
    ]
    if floor is not None:
        note = f"above the floor {floor:.3f}: (success - floor) / (1 - floor)"
        for metric, values, extra in (("asymptotic_above_floor", asymptote, asymptote_note),
                                      ("auc_above_floor", auc, auc_note)):  # fmt: skip
            full = f"{note}; {extra}" if extra else note
            rows.append(row(metric, seed_interval(metrics.floor_adjusted(values, floor)), full))
    horizon_epochs, horizon_steps = float(arm.epochs[-1]), float(arm.env_steps[-1])
    ttt_epochs = arm_ttt(arm, quantity, arm.epochs, threshold, metrics.TTT_WINDOW)
    ttt_steps = arm_ttt(arm, quantity, arm.env_steps, threshold, metrics.TTT_WINDOW)
    first_crossing = arm_ttt(arm, quantity, arm.epochs, threshold, 1)
    for metric, ttt, horizon, unit in (
        ("ttt_epochs", ttt_epochs, horizon_epochs, "epochs"),
        ("ttt_env_steps", ttt_steps, horizon_steps, "env steps"),
        ("ttt_epochs_first_crossing", first_crossing, horizon_epochs, "epochs"),
    ):
        censored = metrics.censored_count(ttt)
        note = f"{censored} of {ttt.size} censored (counted as {horizon:,g} {unit})" if censored else ""
        stats = seed_interval(np.minimum(ttt, horizon))
        rows.append(row(metric, (metrics.restricted_mean_ttt(ttt, horizon), *stats[1:]), note, "", censored))
    median = metrics.kaplan_meier_median(ttt_epochs, horizon_epochs)
    censored = metrics.censored_count(ttt_epochs)
    rows.append(
        row(
            "ttt_km_median_epochs", (median, NAN, NAN),
            f"fewer than half of the runs reached {threshold:.0%} ({censored} of {n} censored)"
            if not np.isfinite(median) else f"{censored} of {n} censored" if censored else "",
            SINGLE_CURVE, censored,
        )
    )  # fmt: skip
    # the mean curve over seeds where every run has its own evaluation (no carried-forward point)
    crossing = metrics.seed_mean_crossing(curves[:, :points], arm.epochs[:points], threshold)
    measured_to = float(arm.epochs[points - 1])
    rows.append(
        row(
            "ttt_seed_mean_epochs", (crossing, NAN, NAN) if np.isfinite(crossing) else (NAN, NAN, NAN),
            "" if np.isfinite(crossing) else
            f"the mean curve over seeds never reached {threshold:.0%} within {measured_to:g} epochs"
            + (" (the epochs every run evaluated)" if measured_to < horizon_epochs else ""),
            SINGLE_CURVE,
        )
    )  # fmt: skip
    return rows


def _comparison_rows(
    arm: ArmCurves, base: ArmCurves, quantity: str, threshold: float, suffix: str
) -> list[MetricRow]:
    """``COMPARISONS`` of ``arm`` against ``base`` (the DDPG+HER reference, or with ``suffix`` the twin)."""
    curves, base_curves = arm.quantity(quantity), base.quantity(quantity)
    n, n_ref = len(arm.seeds), len(base.seeds)
    label = interval_label(n, n_ref)

    def row(metric: str, stats: Interval, note: str = "") -> MetricRow:
        return MetricRow(
            arm.scenario, arm.arm, quantity, f"{metric}{suffix}", *stats, n, n_ref, note, label, base.arm
        )

    points = min(arm.own_points(), base.own_points())
    auc, base_auc = own_auc(arm, quantity, points), own_auc(base, quantity, points)
    auc_note = area_note(arm, points) or area_note(base, points)
    first = metrics.initial_performance(curves, JUMPSTART_FIRST)
    base_first = metrics.initial_performance(base_curves, JUMPSTART_FIRST)
    rows = [row("jumpstart", two_sample_interval(first, base_first, _mean_difference))]
    ratio_note = auc_note if base_auc.mean() > 0 else f"undefined: the area of {base.arm} is 0"
    rows.append(row("transfer_ratio", two_sample_interval(auc, base_auc, metrics.transfer_ratio), ratio_note))
    ft_note = auc_note if base_auc.mean() < 1 else f"undefined: the area of {base.arm} is 1"
    rows.append(
        row(
            "forward_transfer",
            two_sample_interval(auc, base_auc, lambda a, b: metrics.forward_transfer(a, b).mean()),
            ft_note,
        )
    )
    horizon_epochs, base_horizon = float(arm.epochs[-1]), float(base.epochs[-1])  # arms may have own caps
    ttt = arm_ttt(arm, quantity, arm.epochs, threshold, metrics.TTT_WINDOW)
    base_ttt = arm_ttt(base, quantity, base.epochs, threshold, metrics.TTT_WINDOW)
    reduction = metrics.ttt_reduction(ttt, base_ttt, horizon_epochs, base_horizon)

    def reduction_value(a: np.ndarray, b: np.ndarray) -> float:
        return metrics.ttt_reduction(a, b, horizon_epochs, base_horizon).value

    stats = two_sample_interval(ttt, base_ttt, reduction_value)
    note = {
        "exact": "",
        "lower bound": f"a censoring bound (at least this): {base.arm} never reached {threshold:.0%} "
        "in some runs, counted at its cap",
        "upper bound": f"a censoring bound (at most this): this arm never reached {threshold:.0%} "
        "in some runs, counted at its cap",
        "undefined": f"undefined: some runs of both arms never reached {threshold:.0%} "
        f"within {horizon_epochs:.0f} epochs",
    }[reduction.kind]
    rows.append(row("ttt_reduction", (reduction.value, stats[1], stats[2]), note))
    return rows


def _mean_difference(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(a) - np.mean(b))


def find_row(rows: list[MetricRow], scenario: str, arm: str, quantity: str, metric: str) -> MetricRow | None:
    return next(
        (r for r in rows if (r.scenario, r.arm, r.quantity, r.metric) == (scenario, arm, quantity, metric)),
        None,
    )
