"""From a results folder to metric tables: the one place where runs become arrays.

``load_result_set`` reads a results folder written by the runner (``matrix.json`` says which runs
it should hold; every finished run has a ``curve.csv``) into one ``ArmCurves`` per scenario and
arm, with curves of shape ``(n_runs, n_points)``, and lists the runs that are missing (never run,
failed, corrupted). ``metric_rows`` computes the transfer metrics of ``modbench.metrics`` for
every arm against its scenario's reference arm (DDPG+HER from scratch), with 95% bootstrap
confidence intervals over seeds; ``aggregate_scores`` gives the per-run scores for IQM and
probability of improvement. The report and the regression gate both read these.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from modbench import metrics
from modbench.errors import ModbenchError
from modbench.stats import bootstrap_ci, bootstrap_two_sample_ci
from modbench.store import (
    CONFIG_FILE,
    DONE_FILE,
    ERROR_FILE,
    MATRIX_FILE,
    PROVENANCE_FILE,
    RUN_INFO_FILE,
    CorruptRunError,
    finished_curve,
    read_json,
)

REFERENCE_AGENT = "ddpg_her"  # each scenario's arms are compared with its DDPG+HER arm (the thesis' baseline)
TASK = "task"  # the quantity "test success of the whole task"; other quantities are module names
ASYMPTOTE_LAST = 3  # evaluations averaged for the asymptotic performance
JUMPSTART_FIRST = 1  # evaluations averaged for the jumpstart (epoch 0: before any training)
HIGHER_IS_BETTER = ("jumpstart", "asymptotic", "auc", "transfer_ratio", "forward_transfer", "ttt_reduction")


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

    def quantity(self, name: str) -> np.ndarray:
        return self.success if name == TASK else self.modules[name]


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

    @property
    def reference(self) -> str | None:
        """The arm the others are compared with: the scenario's DDPG+HER arm, if it has one."""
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
                finished = _FinishedRun(int(run["seed"]), config, rows, pretraining)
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
                         tuple((a["name"], a["agent"]) for a in s["arms"]))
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


def _read_manifest(root: Path) -> dict[str, Any] | None:
    path = root / MATRIX_FILE
    if not path.exists():
        return None
    manifest = read_json(path)
    if not isinstance(manifest, dict) or not isinstance(manifest.get("runs"), list):
        raise ModbenchError(
            f"{path}: unreadable or not a matrix manifest; rerun 'modbench run' to rewrite it"
        )
    return manifest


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


def _arm_curves(scenario: str, arm: str, found: list[_FinishedRun], notes: list[str]) -> ArmCurves:
    lengths = [len(run.rows) for run in found]
    n = min(lengths)
    if len(set(lengths)) > 1:
        notes.append(
            f"{scenario} / {arm}: runs have {sorted(set(lengths))} evaluations (a stop rule ended some "
            f"early); metrics use the first {n} of each"
        )
    first_rows = found[0].rows[:n]
    module_names = [c.split("/", 1)[1] for c in first_rows[0] if c.startswith("success/")]

    def column(name: str) -> np.ndarray:
        return np.array([[row.get(name, np.nan) for row in run.rows[:n]] for run in found], dtype=np.float64)

    return ArmCurves(
        scenario=scenario, arm=arm,
        agent=str(found[0].config.get("agent")), task=str(found[0].config.get("task")),
        seeds=tuple(run.seed for run in found),
        epochs=np.array([row["epoch"] for row in first_rows]),
        env_steps=np.array([row["env_steps"] for row in first_rows]),
        success=column("success_rate"), returns=column("mean_return"),
        modules={m: column(f"success/{m}") for m in module_names},
        wall_s=np.array([run.rows[-1]["wall_s"] for run in found]),
        pretraining_steps=np.array([run.pretraining_steps for run in found]),
    )  # fmt: skip


# --- metric tables ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class MetricRow:
    """One metric of one quantity of one arm, with its 95% bootstrap interval over seeds."""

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

    def record(self) -> dict[str, Any]:
        return {
            k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in asdict(self).items()
        }


def metric_rows(results: ResultSet, threshold: float = metrics.THRESHOLD) -> list[MetricRow]:
    """Every metric for every arm and quantity (task and modules) of every scenario."""
    out = []
    for scenario in results.scenarios:
        reference = results.arm(scenario.name, scenario.reference) if scenario.reference else None
        for arm_name, _ in scenario.arms:
            arm = results.arm(scenario.name, arm_name)
            if arm is None:
                continue
            base = reference if reference is not None and reference.arm != arm.arm else None
            for quantity in (TASK, *arm.modules):
                comparable = base is not None and (quantity == TASK or quantity in base.modules)
                out += _arm_rows(arm, base if comparable else None, quantity, threshold)
    return out


def _arm_rows(arm: ArmCurves, base: ArmCurves | None, quantity: str, threshold: float) -> list[MetricRow]:
    curves, n = arm.quantity(quantity), len(arm.seeds)
    n_ref = len(base.seeds) if base is not None else 0
    auc = metrics.area_under_curve(curves, arm.env_steps)
    asymptote = metrics.asymptotic_performance(curves, min(ASYMPTOTE_LAST, max(1, curves.shape[1] - 1)))

    def row(metric: str, stats: tuple[float, float, float], note: str = "") -> MetricRow:
        return MetricRow(arm.scenario, arm.arm, quantity, metric, *stats, n, n_ref, note)

    rows = [row("asymptotic", bootstrap_ci(asymptote)), row("auc", bootstrap_ci(auc))]
    horizon_epochs, horizon_steps = float(arm.epochs[-1]), float(arm.env_steps[-1])
    ttt_epochs = metrics.time_to_threshold(curves, arm.epochs, threshold)
    ttt_steps = metrics.time_to_threshold(curves, arm.env_steps, threshold)
    for metric, ttt, horizon in (
        ("ttt_epochs", ttt_epochs, horizon_epochs),
        ("ttt_env_steps", ttt_steps, horizon_steps),
    ):
        rows.append(row(metric, *_censored_stats(ttt, horizon, threshold)))
    if base is None:
        return rows
    base_curves = base.quantity(quantity)
    base_auc = metrics.area_under_curve(base_curves, base.env_steps)
    first = metrics.initial_performance(curves, JUMPSTART_FIRST)
    base_first = metrics.initial_performance(base_curves, JUMPSTART_FIRST)
    rows.append(row("jumpstart", bootstrap_two_sample_ci(first, base_first, _mean_difference)))
    ratio_note = "" if base_auc.mean() > 0 else "undefined: the reference's area is 0"
    rows.append(
        row("transfer_ratio", bootstrap_two_sample_ci(auc, base_auc, metrics.transfer_ratio), ratio_note)
    )
    ft_note = "" if base_auc.mean() < 1 else "undefined: the reference's area is 1"
    rows.append(
        row(
            "forward_transfer",
            bootstrap_two_sample_ci(auc, base_auc, lambda a, b: metrics.forward_transfer(a, b).mean()),
            ft_note,
        )
    )
    base_ttt = metrics.time_to_threshold(base_curves, base.epochs, threshold)
    reduction = metrics.ttt_reduction(ttt_epochs, base_ttt, horizon_epochs)

    def reduction_value(a: np.ndarray, b: np.ndarray) -> float:
        return metrics.ttt_reduction(a, b, horizon_epochs).value

    stats = bootstrap_two_sample_ci(ttt_epochs, base_ttt, reduction_value)
    note = {
        "exact": "",
        "lower bound": f"a lower bound: the reference never reached {threshold:.0%} in some runs",
        "upper bound": f"an upper bound: this arm never reached {threshold:.0%} in some runs",
        "undefined": f"undefined: some runs of both arms never reached {threshold:.0%} "
        f"within {horizon_epochs:.0f} epochs",
    }[reduction.kind]
    rows.append(row("ttt_reduction", (reduction.value, stats[1], stats[2]), note))
    return rows


def _mean_difference(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(a) - np.mean(b))


def _censored_stats(
    ttt: np.ndarray, horizon: float, threshold: float
) -> tuple[tuple[float, float, float], str]:
    reached = np.isfinite(ttt)
    if not reached.any():
        return (
            float("nan"),
            float("nan"),
            float("nan"),
        ), f"never reached {threshold:.0%} (censored at {horizon:g})"
    if reached.all():
        return bootstrap_ci(ttt), ""
    filled = np.where(reached, ttt, horizon)
    return bootstrap_ci(filled), (
        f"{int((~reached).sum())} of {ttt.size} runs never reached {threshold:.0%}: counted as {horizon:g}, "
        "so a lower bound"
    )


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
    arm: str
    score: str
    scenarios: tuple[str, ...]
    iqm: tuple[float, float, float]  # point, low, high
    improvement: tuple[float, float, float] | None  # P(arm > reference), None for a reference arm


def aggregates(results: ResultSet, reps: int = 2000, seed: int = 0) -> list[Aggregate]:
    """IQM and probability of improvement over the reference, per arm name, across the scenarios
    where the arm has runs, with stratified-bootstrap 95% intervals (rliable). The probability of
    improvement is given when every one of those scenarios has a reference arm with runs."""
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
            improvement = None
            if len(reference_scores) == len(scenarios):
                y = _score_matrix(reference_scores)
                improvement = _interval([x, y], metrics.probability_of_improvement, reps, seed)
            out.append(Aggregate(arm_name, score_name, tuple(scenarios), iqm, improvement))
    return out


def _score_matrix(per_scenario: list[np.ndarray]) -> np.ndarray:
    """``(n_runs, n_scenarios)`` from one ``(n_runs_i,)`` array per scenario (cut to the fewest runs)."""
    n = min(len(a) for a in per_scenario)
    return np.stack([a[:n] for a in per_scenario], axis=1)


def _interval(
    scores: list[np.ndarray], statistic: Callable[..., float], reps: int, seed: int
) -> tuple[float, float, float]:
    from rliable import library

    point, interval = library.get_interval_estimates(
        {"x": scores if len(scores) > 1 else scores[0]},
        lambda *a: np.array([statistic(*a)]),
        reps=reps,
        random_state=np.random.RandomState(seed),
    )
    return float(point["x"][0]), float(interval["x"][0][0]), float(interval["x"][1][0])


def curve_band(curves: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and 95% bootstrap band at each evaluation; ``(n_runs, n_points)`` -> three ``(n_points,)``."""
    stats = np.array([bootstrap_ci(curves[:, j], n_boot=2000, seed=seed) for j in range(curves.shape[1])])
    return stats[:, 0], stats[:, 1], stats[:, 2]
