"""Metric tables of a result set (``modbench.analysis.results``): every arm's metrics, every arm against
its scenario's reference arm (DDPG+HER from scratch), against its untransferred twin and in the
pairs a scenario declares, each with the interval ``modbench.analysis.stats`` gives for its number
of seeds (range below 5, 95% bootstrap CI from 5, none from 1); the hand-over rows; and
``aggregates``, the IQM and probability of improvement across scenarios. The report and the
regression gate both read these.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from modbench.analysis import metrics
from modbench.analysis.results import (
    ASYMPTOTE_LAST,
    JUMPSTART_FIRST,
    PAIR_SUFFIX,
    SINGLE_CURVE,
    TASK,
    TWIN_SUFFIX,
    ArmCurves,
    ResultSet,
    ScenarioInfo,
)
from modbench.analysis.sequential import sequential_decision
from modbench.analysis.stats import (
    MIN_SEEDS_FOR_CI,
    NAN,
    Interval,
    interval_label,
    seed_interval,
    two_sample_interval,
)

# --- metric tables ---------------------------------------------------------------------------------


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


@dataclass(frozen=True)
class RunRow:
    """One finished run's own task-level numbers: the arm's rows (``metric_rows``) pool these over
    its seeds."""

    scenario: str
    arm: str
    seed: int
    run: str  # the run's folder name
    evaluations: int  # its own evaluations, epoch 0 included
    last_epoch: int  # of its last evaluation
    env_steps: int  # target-task env steps at its last evaluation
    wall_s: float  # wall seconds of its target phase
    stopped: bool  # ended by the stop rule before the budget's last epoch
    stop_at: float | None  # the stop rule's test success level (None: no stop rule)
    asymptotic: float  # what the arm's "asymptotic" averages: the mean of its own last evaluations
    last_evaluations: tuple[float, ...]  # those evaluations (``ArmCurves.own_window``: up to 3)
    ttt_epochs: float  # epochs to the threshold by the running mean; inf: not reached (censored)
    horizon_epochs: float  # the arm's budget in epochs: where a censored run is counted
    wall_to_threshold_s: float  # wall seconds to the epoch it reached the threshold (not reached: to its end)
    decomposition: str = ""  # its arm's decomposition and its content digest: "centre 0672a59e"

    def record(self) -> dict[str, Any]:
        return {
            k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in asdict(self).items()
        }


def run_rows(results: ResultSet, threshold: float = metrics.THRESHOLD) -> list[RunRow]:
    """One ``RunRow`` per finished run, by scenario, arm (in the scenario's order) and seed."""
    out = []
    for scenario in results.scenarios:
        for arm_name, _ in scenario.arms:
            arm = results.arm(scenario.name, arm_name)
            if arm is None:
                continue
            asymptote, window = arm.own_last(TASK), arm.own_window()
            ttt = _ttt(arm, TASK, arm.epochs, threshold, metrics.TTT_WINDOW)
            for i, seed in enumerate(arm.seeds):
                n = int(arm.evaluated[i])
                own = arm.success[i, n - int(window[i]) : n]
                at = int(np.searchsorted(arm.epochs, ttt[i])) if np.isfinite(ttt[i]) else n - 1
                out.append(
                    RunRow(
                        scenario.name,
                        arm_name,
                        seed,
                        arm.run_dirs[i].name if arm.run_dirs else "",
                        n,
                        int(arm.epochs[n - 1]),
                        int(arm.env_steps[n - 1]),
                        float(arm.wall_s[i]),
                        bool(arm.stopped[i]),
                        arm.stop_at,
                        float(asymptote[i]),
                        tuple(float(v) for v in own),
                        float(ttt[i]),
                        float(arm.epochs[-1]),
                        float(arm.wall[i, min(at, n - 1)]),
                        decomposition_label(arm),
                    )
                )
    return out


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


def _auc_note(arm: ArmCurves, points: int) -> str:
    """The note of an area over fewer evaluations than the arm's grid: the epochs it covers."""
    if points >= arm.epochs.size:
        return ""
    last = arm.epochs[points - 1]
    return f"over epochs 0-{last:g}, the evaluations every compared run has (runs stopped early)"


def pair_suffix(against: str) -> str:
    """The suffix of the comparisons of a declared pair (scenario key ``compare``): ``_vs:ARM``."""
    return f"{PAIR_SUFFIX}{against}"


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


def _ttt(arm: ArmCurves, quantity: str, x: np.ndarray, threshold: float, window: int) -> np.ndarray:
    """``(n_runs,)`` time to threshold of each run on its own evaluations (``ArmCurves.measured``)."""
    reached = arm.reached_at_end(quantity, threshold)
    return metrics.time_to_threshold(arm.measured(quantity), x, threshold, window, reached)


def _arm_rows(
    arm: ArmCurves, quantity: str, threshold: float, floor: float | None, n_ref: int
) -> list[MetricRow]:
    curves, n = arm.quantity(quantity), len(arm.seeds)
    points = arm.own_points()
    auc, auc_note = own_auc(arm, quantity, points), _auc_note(arm, points)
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
    ttt_epochs = _ttt(arm, quantity, arm.epochs, threshold, metrics.TTT_WINDOW)
    ttt_steps = _ttt(arm, quantity, arm.env_steps, threshold, metrics.TTT_WINDOW)
    first_crossing = _ttt(arm, quantity, arm.epochs, threshold, 1)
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
    auc_note = _auc_note(arm, points) or _auc_note(base, points)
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
    ttt = _ttt(arm, quantity, arm.epochs, threshold, metrics.TTT_WINDOW)
    base_ttt = _ttt(base, quantity, base.epochs, threshold, metrics.TTT_WINDOW)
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


@dataclass(frozen=True)
class HandoverRow:
    """How one module of one arm handed control on: at epoch 0 and over the last evaluations, the
    fraction of test episodes it handed over in, and in which it did so from behind the object;
    each ``(mean, low, high)`` over seeds with the interval ``interval_label``."""

    scenario: str
    arm: str
    module: str
    handover_first: Interval
    handover_last: Interval
    behind_first: Interval
    behind_last: Interval
    n_runs: int
    interval_label: str


def handover_rows(results: ResultSet) -> list[HandoverRow]:
    """One ``HandoverRow`` per arm and module that records its hand-over side (``behind/<module>``)."""
    out = []
    for (scenario, arm_name), arm in sorted(results.arms.items()):
        for module, behind in arm.behind.items():
            handover = arm.modules[module]
            out.append(
                HandoverRow(
                    scenario,
                    arm_name,
                    module,
                    seed_interval(metrics.initial_performance(handover)),
                    seed_interval(arm.own_last(module)),
                    seed_interval(metrics.initial_performance(behind)),
                    seed_interval(arm.own_last_of(behind)),
                    len(arm.seeds),
                    interval_label(len(arm.seeds)),
                )  # fmt: skip
            )
    return out


# --- the sequential decision over seeds (AdaStop) -------------------------------------------------

SEEDS_PER_INTERIM = 5  # the thesis' seed count: one interim
MAX_INTERIMS = 2  # so at most 10 seeds per arm before a pair is called equal


@dataclass(frozen=True)
class DecisionRow:
    """The sequential decision (``modbench.analysis.sequential``) of one pair of a scenario on
    epochs to the threshold, each run entered at its own horizon (cap) when it never got there."""

    scenario: str
    first: str
    second: str
    why: str  # "reference", "twin" or "declared": what puts the pair in the scenario's family
    status: str  # "decided" or "continue"
    verdict: str  # "faster" / "slower" (first against second) / "equal"; "" while it continues
    reason: str
    n_first: int
    n_second: int
    censored_first: int
    censored_second: int
    more_first: int  # seeds of first the next interim needs (0: decided, or waits for other arms)
    more_second: int


def decision_family(results: ResultSet, scenario: ScenarioInfo) -> list[tuple[str, str, str]]:
    """The pairs a scenario's sequential decision covers, as ``(first, second, why)``: each arm it
    judges against the reference and against its twin, and the declared pairs, among the arms with
    runs. The arms it judges: a thesis scenario's two transfer arms (its claims'), else every arm."""
    present = [a for a, _ in scenario.arms if results.arm(scenario.name, a) is not None]
    judged = present
    if scenario.thesis is not None:
        judged = [a for a in (scenario.thesis.from_reach, scenario.thesis.from_other) if a in present]
    family: list[tuple[str, str, str]] = []

    def add(first: str, second: str | None, why: str) -> None:
        if (
            second
            and second in present
            and first != second
            and not any({first, second} == {a, b} for a, b, _ in family)
        ):
            family.append((first, second, why))

    for arm in judged:
        add(arm, scenario.reference, "reference")
    for arm in judged:
        add(arm, scenario.twins.get(arm), "twin")
    for first, second in scenario.compare:
        if first in present:
            add(first, second, "declared")
    return family


def decision_rows(results: ResultSet, threshold: float = metrics.THRESHOLD) -> list[DecisionRow]:
    """Each scenario's family of pairs (``decision_family``) decided together by AdaStop over
    seeds, family-wise error 0.05, in interims of ``SEEDS_PER_INTERIM`` seeds (at most
    ``MAX_INTERIMS``), on each run's epochs to ``threshold`` (a censored run at its arm's cap)."""
    out = []
    for scenario in results.scenarios:
        family = decision_family(results, scenario)
        if not family:
            continue
        scores, censored = {}, {}
        for arm_name in dict.fromkeys(a for first, second, _ in family for a in (first, second)):
            arm = results.arm(scenario.name, arm_name)
            assert arm is not None
            ttt = _ttt(arm, TASK, arm.epochs, threshold, metrics.TTT_WINDOW)
            scores[arm_name] = np.minimum(ttt, float(arm.epochs[-1]))
            censored[arm_name] = int(metrics.censored_count(ttt))
        decided = sequential_decision(
            scores, [(a, b) for a, b, _ in family], SEEDS_PER_INTERIM, MAX_INTERIMS
        )  # fmt: skip
        for (first, second, why), c in zip(family, decided, strict=True):
            out.append(
                DecisionRow(
                    scenario.name, first, second, why, c.status, c.verdict, c.reason, len(scores[first]),
                    len(scores[second]), censored[first], censored[second], c.more_first, c.more_second,
                )
            )  # fmt: skip
    return out


def find_row(rows: list[MetricRow], scenario: str, arm: str, quantity: str, metric: str) -> MetricRow | None:
    return next(
        (r for r in rows if (r.scenario, r.arm, r.quantity, r.metric) == (scenario, arm, quantity, metric)),
        None,
    )


# --- aggregates across scenarios (rliable) ---------------------------------------------------------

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


def curve_band(curves: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and band at each evaluation, of the kind ``interval_label(n_runs)`` names (range from
    2-4 seeds, 95% bootstrap CI from 5, NaN from 1); ``(n_runs, n_points)`` -> three ``(n_points,)``."""
    stats = np.array([seed_interval(curves[:, j], seed=seed) for j in range(curves.shape[1])])
    return stats[:, 0], stats[:, 1], stats[:, 2]
