"""From a results folder to metric tables: the one place where runs become arrays.

``load_result_set`` reads a results folder written by the runner (``matrix.json`` says which runs
it should hold; every finished run has a ``curve.csv``) into one ``ArmCurves`` per scenario and
arm, with curves of shape ``(n_runs, n_points)``, and lists the runs that are missing (never run,
failed, corrupted). ``metric_rows`` computes the metrics of ``modbench.analysis.metrics`` for every arm,
and the comparison metrics of every arm against its scenario's reference arm (DDPG+HER from
scratch) and against its own untransferred twin (the arm key ``twin`` of the scenario), each with
the interval ``modbench.analysis.stats`` gives for its number of seeds (range below 5, 95% bootstrap CI
from 5, none from 1); ``aggregates`` gives the IQM and probability of improvement across
scenarios. The report and the regression gate both read these.

Runs ended early by the budget's stop rule (``stop_at_success``) have fewer evaluations than the
others. Curve-shape metrics (asymptotic, AUC, the curves) need one grid per arm: a stopped run's
last evaluation is carried forward to the budget's last epoch (what the stop rule assumes: the
run had got there). Time to threshold uses each run's own evaluations only (``ArmCurves.measured``),
and a run the stop rule ended at a success level at or above the threshold counts as having
reached it at its stopping epoch. Runs shorter for any other reason are cut to the shortest.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from modbench.analysis import metrics
from modbench.analysis.stats import (
    MIN_SEEDS_FOR_CI,
    NAN,
    Interval,
    interval_label,
    seed_interval,
    two_sample_interval,
)
from modbench.core.errors import ModbenchError
from modbench.core.files import read_json
from modbench.core.validate import is_plain_name
from modbench.experiments.scenarios import THESIS_KEYS, ThesisRole
from modbench.experiments.store import (
    CONFIG_FILE,
    DONE_FILE,
    ERROR_FILE,
    MATRIX_FILE,
    PROVENANCE_FILE,
    RUN_INFO_FILE,
    CorruptRunError,
    finished_curve,
)

REFERENCE_AGENT = "ddpg_her"  # each scenario's arms are compared with its DDPG+HER arm (the thesis' baseline)
TASK = "task"  # the quantity "test success of the whole task"; other quantities are module names
ASYMPTOTE_LAST = 3  # evaluations averaged for the asymptotic performance
JUMPSTART_FIRST = 1  # evaluations averaged for the jumpstart (epoch 0: before any training)
STOP_RULE = "stop_at_success"  # the budget key of the stop rule (modbench.learn.agents.Budget)
COMPARISONS = ("jumpstart", "transfer_ratio", "forward_transfer", "ttt_reduction")  # arm against arm
TWIN_SUFFIX = "_vs_twin"  # comparisons with the arm's untransferred twin: jumpstart_vs_twin, ...
PAIR_SUFFIX = "_vs:"  # comparisons of a declared pair: jumpstart_vs:scratch, ...
HIGHER_IS_BETTER = (
    "asymptotic", "auc", "asymptotic_above_floor", "auc_above_floor",
    *COMPARISONS, *(f"{m}{TWIN_SUFFIX}" for m in COMPARISONS),
)  # fmt: skip
SINGLE_CURVE = "no interval: one value from all seeds"  # the KM median and the seed-mean crossing


@dataclass(frozen=True)
class ArmCurves:
    """The finished runs of one arm of one scenario, as arrays (one row per seed)."""

    scenario: str
    arm: str
    agent: str
    task: str
    seeds: tuple[int, ...]
    epochs: np.ndarray  # (n_points,)
    env_steps: np.ndarray  # (n_points,)
    success: np.ndarray  # (n_runs, n_points) test success of the task
    returns: np.ndarray  # (n_runs, n_points) mean test return
    modules: dict[str, np.ndarray]  # module name -> (n_runs, n_points) module success
    wall_s: np.ndarray  # (n_runs,) wall seconds of each run's target phase
    pretraining_steps: np.ndarray  # (n_runs,) env steps spent on source tasks before the target (0: none)
    evaluated: np.ndarray  # (n_runs,) evaluations each run has; its later columns are carried forward
    stopped: np.ndarray  # (n_runs,) bool: ended before the budget's last epoch by the stop rule
    stop_at: float | None = None  # the stop rule's test success level (None: no stop rule)
    #: module name -> (n_runs, n_points) fraction of test episodes it handed over from behind the
    #: object (``behind/<module>`` columns; modules of tasks with an object, runs that record it)
    behind: dict[str, np.ndarray] = field(default_factory=dict)
    run_dirs: tuple[Path, ...] = ()  # the runs' folders, in seed order

    def quantity(self, name: str) -> np.ndarray:
        """``(n_runs, n_points)`` curves of ``name`` for curve-shape metrics (stopped runs carried on)."""
        return self.success if name == TASK else self.modules[name]

    def measured(self, name: str) -> np.ndarray:
        """``quantity(name)`` with the carried-forward evaluations as NaN: each run's own evaluations."""
        curves = self.quantity(name).copy()
        curves[np.arange(curves.shape[1])[None, :] >= self.evaluated[:, None]] = np.nan
        return curves

    def reached_at_end(self, name: str, threshold: float) -> np.ndarray:
        """``(n_runs,)`` bool: runs the stop rule ended at a test success level ``>= threshold``."""
        at_or_above = name == TASK and self.stop_at is not None and self.stop_at >= threshold
        return self.stopped & at_or_above


@dataclass(frozen=True)
class MissingRun:
    key: str
    scenario: str
    arm: str
    seed: int
    reason: str


@dataclass(frozen=True)
class ScenarioInfo:
    name: str
    description: str
    target: str
    arms: tuple[tuple[str, str], ...]  # (arm name, agent)
    twins: dict[str, str] = field(default_factory=dict, hash=False)  # arm -> its untransferred twin arm
    thesis: ThesisRole | None = None  # the thesis scenario it stands for (``modbench.analysis.claims``)
    declared_reference: str | None = None  # the scenario's own ``reference`` arm, if it names one
    compare: tuple[tuple[str, str], ...] = ()  # the scenario's declared (arm, against) pairs

    @property
    def reference(self) -> str | None:
        """The arm the others are compared with: the one the scenario names, else its DDPG+HER arm."""
        if self.declared_reference is not None:
            return self.declared_reference
        return next((arm for arm, agent in self.arms if agent == REFERENCE_AGENT), None)


@dataclass
class ResultSet:
    root: Path
    name: str
    description: str
    budget: dict[str, Any]
    expected_seeds: tuple[int, ...]
    scenarios: list[ScenarioInfo]
    arms: dict[tuple[str, str], ArmCurves]
    missing: list[MissingRun]
    configs: list[dict[str, Any]]
    provenance: list[dict[str, Any]]
    notes: list[str] = field(default_factory=list)

    def arm(self, scenario: str, arm: str) -> ArmCurves | None:
        return self.arms.get((scenario, arm))


def load_result_set(root: Path) -> ResultSet:
    """Read a results folder; missing, failed and corrupted runs are listed, never averaged over."""
    if not root.is_dir():
        raise ModbenchError(f"{root}: no such results folder (run 'modbench run PROFILE --results {root}')")
    manifest = _read_manifest(root)
    notes: list[str] = []
    if manifest is None:
        notes.append(
            f"{root} has no {MATRIX_FILE} (written by 'modbench run'): the runs it should hold are "
            "unknown, so missing runs cannot be named; every finished run found is used."
        )
        expected = [
            {"key": done.parent.name, **_run_identity(done.parent)}
            for done in sorted(root.glob(f"*/{DONE_FILE}"))
        ]
    else:
        expected = manifest["runs"]
    runs: dict[tuple[str, str], list[_FinishedRun]] = {}
    missing, configs, provenance = [], [], []
    for run in expected:
        run_dir = root / run["key"]
        reason = None
        if (run_dir / DONE_FILE).exists():
            try:
                rows = finished_curve(run_dir)
                config = json.loads((run_dir / CONFIG_FILE).read_text(encoding="utf-8"))
            except CorruptRunError as error:
                reason = f"corrupted ({error}); rerun the matrix to redo it"
            else:
                info = read_json(run_dir / RUN_INFO_FILE) or {}
                pretraining = int((info.get("pretraining") or {}).get("env_steps_total", 0))
                finished = _FinishedRun(int(run["seed"]), config, rows, pretraining, run_dir)
                runs.setdefault((run["scenario"], run["arm"]), []).append(finished)
                configs.append(config)
                provenance.append(read_json(run_dir / PROVENANCE_FILE) or {})
        elif (run_dir / ERROR_FILE).exists():
            first = (run_dir / ERROR_FILE).read_text(encoding="utf-8", errors="replace").strip().splitlines()
            reason = f"failed: {first[0] if first else 'no message'} (see {run_dir / ERROR_FILE})"
        else:
            reason = "not run (or still running)"
        if reason is not None:
            missing.append(MissingRun(run["key"], run["scenario"], run["arm"], int(run["seed"]), reason))
    arms = {}
    for (scenario, arm), found in sorted(runs.items()):
        arms[(scenario, arm)] = _arm_curves(scenario, arm, sorted(found, key=lambda r: r.seed), notes)
    if manifest is not None:
        scenarios = [
            ScenarioInfo(s["name"], s.get("description", ""), s["target"],
                         tuple((a["name"], a["agent"]) for a in s["arms"]),
                         {a["name"]: a["twin"] for a in s["arms"] if a.get("twin")},
                         ThesisRole(**s["thesis"]) if "thesis" in s else _shipped_role(s["name"]),
                         s.get("reference"), tuple(tuple(p) for p in s.get("compare", [])))
            for s in manifest["scenarios"]
        ]  # fmt: skip
        name, description = manifest.get("name", root.name), manifest.get("description", "")
        budget, seeds = manifest.get("budget", {}), tuple(manifest.get("seeds", ()))
    else:
        scenarios = _scenarios_from(arms)
        name, description = root.name, ""
        budget = configs[0]["budget"] if configs else {}
        seeds = tuple(sorted({s for a in arms.values() for s in a.seeds}))
    return ResultSet(
        root, name, description, budget, seeds, scenarios, arms, missing, configs, provenance, notes
    )


def _shipped_role(scenario: str) -> ThesisRole | None:
    """The thesis role of a shipped scenario of this name: for results whose ``matrix.json`` was
    written before scenarios recorded it."""
    from modbench.experiments.scenarios import load_scenarios

    try:
        shipped = load_scenarios().get(scenario)
    except ModbenchError:  # the shipped scenarios' tasks are not registered in this process
        return None
    return shipped.thesis if shipped is not None else None


def _read_manifest(root: Path) -> dict[str, Any] | None:
    path = root / MATRIX_FILE
    if not path.exists():
        return None
    manifest = read_json(path)
    problem = _manifest_problem(manifest)
    if problem is not None:
        raise ModbenchError(
            f"{path}: unreadable or not a matrix manifest ({problem}); rerun 'modbench run' to rewrite it"
        )
    return manifest


def _manifest_problem(manifest: Any) -> str | None:
    """What makes ``manifest`` unusable (None: usable): the types ``Matrix.manifest`` writes, and
    run keys that name a folder directly inside the results folder."""
    if not isinstance(manifest, dict) or not isinstance(manifest.get("runs"), list):
        return "not an object with a list of runs"
    for i, run in enumerate(manifest["runs"]):
        if not isinstance(run, dict) or not all(
            isinstance(run.get(k), str) for k in ("key", "scenario", "arm")
        ):
            return f"runs[{i}] needs the strings key, scenario and arm"
        if type(run.get("seed")) is not int:
            return f"runs[{i}].seed must be an integer"
        if not is_plain_name(run["key"]):  # a run key names a folder of the results, never a path
            return f"runs[{i}].key {run['key']!r} is not a run key"
    scenarios = manifest.get("scenarios", [])
    if not isinstance(scenarios, list):
        return "scenarios must be a list"
    for i, scenario in enumerate(scenarios):
        if not isinstance(scenario, dict) or not all(
            isinstance(scenario.get(k), str) for k in ("name", "target")
        ):
            return f"scenarios[{i}] needs the strings name and target"
        arms = scenario.get("arms")
        if not isinstance(arms, list) or not all(
            isinstance(a, dict) and isinstance(a.get("name"), str) and isinstance(a.get("agent"), str)
            for a in arms
        ):
            return f"scenarios[{i}].arms must be a list of objects with the strings name and agent"
        names = [a["name"] for a in arms]
        if scenario.get("reference", names[0] if names else None) not in names:
            return f"scenarios[{i}].reference must be one of its arms"
        pairs = scenario.get("compare", [])
        if not isinstance(pairs, list) or not all(isinstance(p, list) and len(p) == 2 and set(p) <= set(names)
                                                  for p in pairs):  # fmt: skip
            return f"scenarios[{i}].compare must be a list of pairs of its arms"
        thesis = scenario.get("thesis", {"scenario": 1, "from_reach": "", "from_other": ""})
        if (
            not isinstance(thesis, dict)
            or sorted(thesis) != sorted(THESIS_KEYS)
            or type(thesis["scenario"]) is not int
        ):
            return (
                f"scenarios[{i}].thesis must be an object with scenario (1 or 2), from_reach and from_other"
            )
    for key in ("budget",):
        if not isinstance(manifest.get(key, {}), dict):
            return f"{key} must be an object"
    return None


def _run_identity(run_dir: Path) -> dict[str, Any]:
    config = read_json(run_dir / CONFIG_FILE) or {}
    return {
        "scenario": config.get("scenario") or "-", "arm": config.get("arm") or config.get("agent", "?"),
        "seed": config.get("seed", 0), "agent": config.get("agent", "?"), "task": config.get("task", "?"),
    }  # fmt: skip


def _scenarios_from(arms: dict[tuple[str, str], ArmCurves]) -> list[ScenarioInfo]:
    names = sorted({s for s, _ in arms})
    return [
        ScenarioInfo(n, "", next(a.task for (s, _), a in arms.items() if s == n),
                     tuple((a.arm, a.agent) for (s, _), a in arms.items() if s == n))
        for n in names
    ]  # fmt: skip


@dataclass(frozen=True)
class _FinishedRun:
    seed: int
    config: dict[str, Any]
    rows: list[dict[str, float]]
    pretraining_steps: int
    run_dir: Path


def _stopped_early(run: _FinishedRun) -> bool:
    """Whether the budget's stop rule ended the run before the budget's last epoch."""
    budget = run.config.get("budget") or {}
    epochs = budget.get("epochs")
    return budget.get(STOP_RULE) is not None and isinstance(epochs, int) and run.rows[-1]["epoch"] < epochs


def _grid(rows: list[dict[str, float]], n: int) -> tuple[np.ndarray, np.ndarray]:
    """Epochs and env steps of ``n`` evaluations: those of ``rows``, continued one epoch at a time at
    the last epoch's env steps when ``rows`` is shorter (every epoch has the same episodes)."""
    epochs = [float(row["epoch"]) for row in rows[:n]]
    steps = [float(row["env_steps"]) for row in rows[:n]]
    per_epoch = steps[-1] - steps[-2] if len(steps) > 1 else 0.0
    while len(epochs) < n:
        epochs.append(epochs[-1] + 1)
        steps.append(steps[-1] + per_epoch)
    return np.array(epochs), np.array(steps)


def _arm_curves(scenario: str, arm: str, found: list[_FinishedRun], notes: list[str]) -> ArmCurves:
    stopped = np.array([_stopped_early(run) for run in found], dtype=bool)
    full = sorted({len(run.rows) for run, s in zip(found, stopped, strict=True) if not s})
    if full:
        n = full[0]
        if len(full) > 1:
            notes.append(
                f"{scenario} / {arm}: runs have {full} evaluations (not ended by the stop rule); "
                f"metrics use the first {n} of each"
            )
    else:  # every run stopped early: the budget's evaluations (epoch 0 to its last epoch)
        n = int(found[0].config["budget"]["epochs"]) + 1
    level = (found[0].config.get("budget") or {}).get(STOP_RULE)
    stop_at = None if level is None else float(level)
    if stop_at is not None and stopped.any():
        counted = stop_at >= metrics.THRESHOLD
        notes.append(
            f"{scenario} / {arm}: {int(stopped.sum())} of {len(found)} runs stopped early by the stop rule "
            f"({STOP_RULE} = {stop_at:g}). For the curve-shape metrics (asymptotic, AUC, curves) "
            f"each one's last evaluation is carried forward to epoch {n - 1}; time to threshold uses each "
            "run's own evaluations"
            + (f", and a stopped run counts as having reached {metrics.THRESHOLD:.0%} at its last epoch"
               if counted else "")
        )  # fmt: skip
    longest = max(found, key=lambda run: len(run.rows))
    epochs, env_steps = _grid(longest.rows, n)
    module_names = [c.split("/", 1)[1] for c in found[0].rows[0] if c.startswith("success/")]

    def column(name: str) -> np.ndarray:
        values = [[row.get(name, np.nan) for row in run.rows[:n]] for run in found]
        return np.array([v + [v[-1]] * (n - len(v)) for v in values], dtype=np.float64)

    return ArmCurves(
        scenario=scenario, arm=arm,
        agent=str(found[0].config.get("agent")), task=str(found[0].config.get("task")),
        seeds=tuple(run.seed for run in found),
        epochs=epochs, env_steps=env_steps,
        success=column("success_rate"), returns=column("mean_return"),
        modules={m: column(f"success/{m}") for m in module_names},
        wall_s=np.array([run.rows[-1]["wall_s"] for run in found]),
        pretraining_steps=np.array([run.pretraining_steps for run in found]),
        evaluated=np.array([min(len(run.rows), n) for run in found]),
        stopped=stopped, stop_at=stop_at,
        behind={m: column(f"behind/{m}") for m in module_names if f"behind/{m}" in found[0].rows[0]},
        run_dirs=tuple(run.run_dir for run in found),
    )  # fmt: skip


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
    trivial floor (``modbench.analysis.floor``): adds the target's task success above the floor."""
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
                comparable = base is not None and _has(base, quantity)
                n_ref = len(base.seeds) if base is not None and comparable else 0
                out += _arm_rows(arm, quantity, threshold, floor if quantity == TASK else None, n_ref)
                if base is not None and comparable:
                    out += _comparison_rows(arm, base, quantity, threshold, "")
                if twin is not None and _has(twin, quantity):
                    out += _comparison_rows(arm, twin, quantity, threshold, TWIN_SUFFIX)
                for against in (b for a, b in scenario.compare if a == arm_name):
                    other = results.arm(scenario.name, against)
                    if other is not None and _has(other, quantity):
                        out += _comparison_rows(arm, other, quantity, threshold, pair_suffix(against))
    return out


def pair_suffix(against: str) -> str:
    """The suffix of the comparisons of a declared pair (scenario key ``compare``): ``_vs:ARM``."""
    return f"{PAIR_SUFFIX}{against}"


def _has(arm: ArmCurves, quantity: str) -> bool:
    return quantity == TASK or quantity in arm.modules


def _ttt(arm: ArmCurves, quantity: str, x: np.ndarray, threshold: float, window: int) -> np.ndarray:
    """``(n_runs,)`` time to threshold of each run on its own evaluations (``ArmCurves.measured``)."""
    reached = arm.reached_at_end(quantity, threshold)
    return metrics.time_to_threshold(arm.measured(quantity), x, threshold, window, reached)


def _arm_rows(
    arm: ArmCurves, quantity: str, threshold: float, floor: float | None, n_ref: int
) -> list[MetricRow]:
    curves, n = arm.quantity(quantity), len(arm.seeds)
    auc = metrics.area_under_curve(curves, arm.env_steps)
    asymptote = metrics.asymptotic_performance(curves, min(ASYMPTOTE_LAST, max(1, curves.shape[1] - 1)))

    def row(metric: str, stats: Interval, note: str = "", label: str = "", censored: int = 0) -> MetricRow:
        label = label or interval_label(n)
        return MetricRow(arm.scenario, arm.arm, quantity, metric, *stats, n, n_ref, note, label, "", censored)

    rows = [row("asymptotic", seed_interval(asymptote)), row("auc", seed_interval(auc))]
    if floor is not None:
        note = f"above the floor {floor:.3f}: (success - floor) / (1 - floor)"
        for metric, values in (("asymptotic_above_floor", asymptote), ("auc_above_floor", auc)):
            rows.append(row(metric, seed_interval(metrics.floor_adjusted(values, floor)), note))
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
    crossing = metrics.seed_mean_crossing(curves, arm.epochs, threshold)
    rows.append(
        row(
            "ttt_seed_mean_epochs", (crossing, NAN, NAN) if np.isfinite(crossing) else (NAN, NAN, NAN),
            "" if np.isfinite(crossing) else
            f"the mean curve over seeds never reached {threshold:.0%} within {horizon_epochs:g} epochs",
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

    auc = metrics.area_under_curve(curves, arm.env_steps)
    base_auc = metrics.area_under_curve(base_curves, base.env_steps)
    first = metrics.initial_performance(curves, JUMPSTART_FIRST)
    base_first = metrics.initial_performance(base_curves, JUMPSTART_FIRST)
    rows = [row("jumpstart", two_sample_interval(first, base_first, _mean_difference))]
    ratio_note = "" if base_auc.mean() > 0 else f"undefined: the area of {base.arm} is 0"
    rows.append(row("transfer_ratio", two_sample_interval(auc, base_auc, metrics.transfer_ratio), ratio_note))
    ft_note = "" if base_auc.mean() < 1 else f"undefined: the area of {base.arm} is 1"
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
        "lower bound": f"a lower bound: {base.arm} never reached {threshold:.0%} in some runs",
        "upper bound": f"an upper bound: this arm never reached {threshold:.0%} in some runs",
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
        last = min(ASYMPTOTE_LAST, max(1, arm.success.shape[1] - 1))
        for module, behind in arm.behind.items():
            handover = arm.modules[module]
            out.append(
                HandoverRow(
                    scenario,
                    arm_name,
                    module,
                    seed_interval(metrics.initial_performance(handover)),
                    seed_interval(metrics.asymptotic_performance(handover, last)),
                    seed_interval(metrics.initial_performance(behind)),
                    seed_interval(metrics.asymptotic_performance(behind, last)),
                    len(arm.seeds),
                    interval_label(len(arm.seeds)),
                )  # fmt: skip
            )
    return out


def find_row(rows: list[MetricRow], scenario: str, arm: str, quantity: str, metric: str) -> MetricRow | None:
    return next(
        (r for r in rows if (r.scenario, r.arm, r.quantity, r.metric) == (scenario, arm, quantity, metric)),
        None,
    )


# --- aggregates across scenarios (rliable) ---------------------------------------------------------

SCORES: dict[str, Callable[[ArmCurves], np.ndarray]] = {
    "task success AUC": lambda a: metrics.area_under_curve(a.success, a.env_steps),
    "module success AUC (mean over modules)": lambda a: (
        np.mean([metrics.area_under_curve(c, a.env_steps) for c in a.modules.values()], axis=0)
        if a.modules
        else metrics.area_under_curve(a.success, a.env_steps)
    ),
}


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
    The probability of improvement is given when every one of those scenarios has a reference arm
    with runs."""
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
                arm_scores.append(score(arm))
                reference = results.arm(s.name, s.reference) if s.reference else None
                if reference is not None and reference is not arm:
                    reference_scores.append(score(reference))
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

    point, interval = library.get_interval_estimates(
        {"x": scores if len(scores) > 1 else scores[0]},
        lambda *a: np.array([statistic(*a)]),
        reps=reps,
        random_state=np.random.RandomState(seed),
    )
    return float(point["x"][0]), float(interval["x"][0][0]), float(interval["x"][1][0])


def curve_band(curves: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and band at each evaluation, of the kind ``interval_label(n_runs)`` names (range from
    2-4 seeds, 95% bootstrap CI from 5, NaN from 1); ``(n_runs, n_points)`` -> three ``(n_points,)``."""
    stats = np.array([seed_interval(curves[:, j], seed=seed) for j in range(curves.shape[1])])
    return stats[:, 0], stats[:, 1], stats[:, 2]
