"""From a results folder to metric tables: the one place where runs become arrays.

``load_result_set`` reads a results folder written by the runner (``matrix.json`` says which runs
it should hold; each finished run is read by ``modbench.experiments.store.read_run``) into one
``ArmCurves`` per scenario and arm, with curves of shape ``(n_runs, n_points)``, and lists the runs
that are missing (never run, failed, corrupted). ``modbench.analysis.metric_table`` and the other
``*_table`` modules turn these arrays into metric tables.

Runs ended early by the budget's stop rule (``stop_at_success``) have fewer evaluations than the
others. The arrays keep one grid per arm, a stopped run's last evaluation carried forward to the
budget's last epoch, for drawing only (the plots mark such curves). Every statistic reads each
run's own evaluations: the asymptote is the mean of each run's own last evaluations
(``ArmCurves.own_last``), the area under the curve covers the epochs every compared run evaluated
(``ArmCurves.own_points``), and time to threshold uses ``ArmCurves.measured``, a run the stop rule
ended at a success level at or above the threshold counting as having reached it at its stopping
epoch. Runs shorter for any other reason are cut to the shortest.

A module is identified by its task, the content of its decomposition (``ArmCurves.modules_digest``:
modules and graph) and its name: two arms compare a module only when all three are equal.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from modbench.analysis import metrics
from modbench.core.budget import Budget
from modbench.core.errors import ModbenchError
from modbench.core.files import read_json
from modbench.core.records import STOP_RULE
from modbench.core.spec import TaskSpec
from modbench.core.validate import is_plain_name
from modbench.experiments.scenarios import THESIS_KEYS, ThesisRole
from modbench.experiments.store import (
    DONE_FILE,
    ERROR_FILE,
    MATRIX_FILE,
    CorruptRunError,
    RunRecord,
    arm_column_problems,
    failure_of,
    is_results_folder,
    read_run,
    stand_in,
)

REFERENCE_AGENT = "ddpg_her"  # each scenario's arms are compared with its DDPG+HER arm (the thesis' baseline)
TASK = "task"  # the quantity "test success of the whole task"; other quantities are module names
ASYMPTOTE_LAST = 3  # evaluations averaged for the asymptotic performance
JUMPSTART_FIRST = 1  # evaluations averaged for the jumpstart (epoch 0: before any training)
PUSH_SKILLS = ("push", "slide")  # manipulation skills whose approach side matters (``behind/<module>``)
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
    wall: np.ndarray  # (n_runs, n_points) wall seconds at each evaluation (carried forward as the curves)
    pretraining_steps: np.ndarray  # (n_runs,) env steps spent on source tasks before the target (0: none)
    evaluated: np.ndarray  # (n_runs,) evaluations each run has; its later columns are carried forward
    stopped: np.ndarray  # (n_runs,) bool: ended before the budget's last epoch by the stop rule
    budget: Budget = field(default_factory=Budget)  # the budget its runs ran at (the first run's)
    #: module name -> (n_runs, n_points) fraction of test episodes it handed over from behind the
    #: object (``behind/<module>`` columns; modules of tasks with an object, runs that record it)
    behind: dict[str, np.ndarray] = field(default_factory=dict)
    run_dirs: tuple[Path, ...] = ()  # the runs' folders, in seed order
    decomposition: str = ""  # the name of the decomposition its modules come from ("": unknown)
    modules_digest: str = ""  # ``TaskSpec.modules_digest`` of that decomposition ("": unknown)

    def quantity(self, name: str) -> np.ndarray:
        """``(n_runs, n_points)`` curves of ``name`` for curve-shape metrics (stopped runs carried on)."""
        return self.success if name == TASK else self.modules[name]

    def measured(self, name: str) -> np.ndarray:
        """``quantity(name)`` with the carried-forward evaluations as NaN: each run's own evaluations."""
        curves = self.quantity(name).copy()
        curves[np.arange(curves.shape[1])[None, :] >= self.evaluated[:, None]] = np.nan
        return curves

    def own_window(self) -> np.ndarray:
        """``(n_runs,)`` how many of each run's own last evaluations its asymptote averages: the
        last ``ASYMPTOTE_LAST``, fewer on a run that short (never epoch 0 alone unless it is the
        only evaluation)."""
        return np.minimum(ASYMPTOTE_LAST, np.maximum(1, self.evaluated - 1))

    def own_last(self, name: str) -> np.ndarray:
        """``(n_runs,)`` the mean of each run's own last ``own_window()`` evaluations of ``name``
        (never a carried-forward value)."""
        return self.own_last_of(self.quantity(name))

    def own_last_of(self, curves: np.ndarray) -> np.ndarray:
        """``own_last`` of ``(n_runs, n_points)`` curves of this arm's grid (``behind``, ...)."""
        ends, windows = self.evaluated, self.own_window()
        return np.array(
            [curves[i, n - k : n].mean() for i, (n, k) in enumerate(zip(ends, windows, strict=True))]
        )

    def own_points(self) -> int:
        """The evaluations every run of the arm has of its own (epoch 0 included)."""
        return int(self.evaluated.min())

    def module_id(self, name: str) -> tuple[str, str, str]:
        """What identifies module ``name`` of this arm: task, decomposition content and name."""
        return (self.task, self.modules_digest, name)

    @property
    def stop_at(self) -> float | None:
        """The stop rule's test success level (None: no stop rule)."""
        return self.budget.stop_at_success

    def reached_at_end(self, name: str, threshold: float, window: int) -> np.ndarray:
        """``(n_runs,)`` bool: runs the stop rule ended having reached ``threshold`` by the reading of
        time to threshold over ``window`` evaluations (``Budget.stop_counts_as_reaching``)."""
        counts = name == TASK and self.budget.stop_counts_as_reaching(threshold, window)
        return self.stopped & counts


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
    runs: list[RunRecord]  # the finished runs its figures read, in the order of the matrix
    notes: list[str] = field(default_factory=list)
    replays: tuple[Path, ...] = ()  # results folders whose runs these replay (``modbench.analysis.replay``)

    def arm(self, scenario: str, arm: str) -> ArmCurves | None:
        return self.arms.get((scenario, arm))


def load_result_set(root: Path) -> ResultSet:
    """Read a results folder; missing, failed and corrupted runs are listed, never averaged over."""
    if not root.is_dir():
        raise ModbenchError(f"{root}: no such results folder (run 'modbench run PROFILE --results {root}')")
    manifest = _read_manifest(root)
    notes: list[str] = []
    read: dict[Path, RunRecord] = {}  # runs already read to learn their identity
    if manifest is None:
        notes.append(
            f"{root} has no {MATRIX_FILE} (written by 'modbench run'): the runs it should hold are "
            "unknown, so missing runs cannot be named; every finished run found is used."
        )
        expected = [
            {"key": done.parent.name, **_run_identity(done.parent, read)}
            for done in sorted(root.glob(f"*/{DONE_FILE}"))
        ]
    else:
        expected = manifest["runs"]
    runs, records, missing = _finished_runs(root, manifest, expected, notes, read)
    arms = {}
    for (scenario, arm), found in sorted(runs.items()):
        if not found:
            continue
        arms[(scenario, arm)] = _arm_curves(scenario, arm, sorted(found, key=lambda r: r.seed), notes)
    if manifest is not None:
        scenarios = _scenario_infos(manifest)
        name, description = manifest.get("name", root.name), manifest.get("description", "")
        budget, seeds = manifest.get("budget", {}), tuple(manifest.get("seeds", ()))
        replays: tuple[Path, ...] = tuple(Path(folder) for folder in manifest.get("replays", []))
        for folder in replays:
            if not is_results_folder(folder):
                notes.append(f"{folder}, whose runs these replay, is not a results folder any more")
    else:
        scenarios = _scenarios_from(arms)
        name, description = root.name, ""
        budget = records[0].config["budget"] if records else {}
        seeds = tuple(sorted({s for a in arms.values() for s in a.seeds}))
        replays = ()
    return ResultSet(
        root, name, description, budget, seeds, scenarios, arms, missing, records, notes,
        tuple(f for f in replays if is_results_folder(f)),
    )  # fmt: skip


def _finished_runs(
    root: Path,
    manifest: dict[str, Any] | None,
    expected: list[dict[str, Any]],
    notes: list[str],
    read: dict[Path, RunRecord],
) -> tuple[dict[tuple[str, str], list[RunRecord]], list[RunRecord], list[MissingRun]]:
    """The finished runs of ``expected`` (a run without a folder of its own read from the one that
    stands for it, ``stand_in``; one in ``read`` not read again) by (scenario, arm) and in the
    order of ``expected``, and the runs missing: never run, failed, corrupted (``read_run``), or
    without module columns the other runs of their arm have (``arm_column_problems``)."""
    runs: dict[tuple[str, str], list[RunRecord]] = {}
    missing: list[MissingRun] = []
    expected_of: dict[Path, dict[str, Any]] = {}  # a finished run's folder -> its entry in expected
    for run in expected:
        run_dir = root / run["key"]
        reason = None
        cap = _arm_budget(manifest, run["arm"]).epochs if manifest is not None else None
        if not (run_dir / DONE_FILE).exists() and cap is not None:
            standing = stand_in(root, run["key"], cap)
            if standing is not None:
                notes.append(
                    f"{run['key']}: the finished run {standing.name} stands for it (the same configuration "
                    "with a lower epoch cap, which the stop rule ended before that cap)"
                )
                run_dir = standing
        if (run_dir / DONE_FILE).exists():
            try:
                record = read.get(run_dir) or read_run(run_dir)
            except CorruptRunError as error:
                reason = f"corrupted ({error}); rerun the matrix to redo it"
            else:
                runs.setdefault((run["scenario"], run["arm"]), []).append(record)
                expected_of[record.run_dir] = run
        elif (failure := failure_of(run_dir)) is not None:
            reason = f"failed: {failure} (see {run_dir / ERROR_FILE})"
        else:
            reason = "not run (or still running)"
        if reason is not None:
            missing.append(MissingRun(run["key"], run["scenario"], run["arm"], int(run["seed"]), reason))
    # runs without module columns the other runs of their arm have
    lacking = arm_column_problems([r for found in runs.values() for r in found])
    for path, run in expected_of.items():  # in the order of the expected runs
        if path in lacking:
            reason = f"corrupted ({path}: {lacking[path]}); rerun the matrix to redo it"
            missing.append(MissingRun(run["key"], run["scenario"], run["arm"], int(run["seed"]), reason))
    runs = {group: [r for r in found if r.run_dir not in lacking] for group, found in runs.items()}
    records = [r for found in runs.values() for r in found]
    order = {path: index for index, path in enumerate(expected_of)}
    records.sort(key=lambda r: order[r.run_dir])
    return runs, records, missing


def _scenario_infos(manifest: dict[str, Any]) -> list[ScenarioInfo]:
    """The scenarios a matrix manifest records (checked by ``_manifest_problem``)."""
    return [
        ScenarioInfo(s["name"], s.get("description", ""), s["target"],
                     tuple((a["name"], a["agent"]) for a in s["arms"]),
                     {a["name"]: a["twin"] for a in s["arms"] if a.get("twin")},
                     ThesisRole(**s["thesis"]) if "thesis" in s else None,
                     s.get("reference"), tuple(tuple(p) for p in s.get("compare", [])))
        for s in manifest["scenarios"]
    ]  # fmt: skip


def _arm_budget(manifest: dict[str, Any], arm: str) -> Budget:
    """The budget of ``arm``'s runs in a matrix manifest (checked by ``_manifest_problem``): its
    ``arm_budget`` over the matrix's ``budget``."""
    return Budget.from_record({**manifest.get("budget", {}), **manifest.get("arm_budget", {}).get(arm, {})})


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
    replays = manifest.get("replays", [])
    if not isinstance(replays, list) or not all(isinstance(f, str) and f for f in replays):
        return "replays must be a list of folder paths"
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
    if not isinstance(manifest.get("budget", {}), dict):
        return "budget must be an object"
    arm_budgets = manifest.get("arm_budget", {})
    if not isinstance(arm_budgets, dict) or not all(isinstance(b, dict) for b in arm_budgets.values()):
        return "arm_budget must be an object of budget tables"
    try:
        for arm in ("", *arm_budgets):
            _arm_budget(manifest, arm)
    except ModbenchError as error:
        return str(error)
    return None


def _run_identity(run_dir: Path, read: dict[Path, RunRecord]) -> dict[str, Any]:
    """Scenario, arm and seed of a finished run found without a manifest (a corrupted one is
    listed under placeholders, as missing); the run read is kept in ``read``."""
    try:
        record = read_run(run_dir)
    except CorruptRunError:
        return {"scenario": "-", "arm": "?", "seed": 0}
    read[run_dir] = record
    return {"scenario": record.scenario, "arm": record.arm, "seed": record.seed}


def _scenarios_from(arms: dict[tuple[str, str], ArmCurves]) -> list[ScenarioInfo]:
    names = sorted({s for s, _ in arms})
    return [
        ScenarioInfo(n, "", next(a.task for (s, _), a in arms.items() if s == n),
                     tuple((a.arm, a.agent) for (s, _), a in arms.items() if s == n))
        for n in names
    ]  # fmt: skip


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


def _arm_curves(scenario: str, arm: str, found: list[RunRecord], notes: list[str]) -> ArmCurves:
    stopped = np.array([run.stopped_early for run in found], dtype=bool)
    full = sorted({len(run.rows) for run, s in zip(found, stopped, strict=True) if not s})
    if full:
        n = full[0]
        if len(full) > 1:
            notes.append(
                f"{scenario} / {arm}: runs have {full} evaluations (not ended by the stop rule); "
                f"metrics use the first {n} of each"
            )
    else:  # every run stopped early: the budget's evaluations (epoch 0 to its last epoch)
        n = max(run.budget.epochs for run in found) + 1
    budget = found[0].budget
    stop_at = budget.stop_at_success
    if stop_at is not None and stopped.any():
        counted = budget.stop_counts_as_reaching(metrics.THRESHOLD, metrics.TTT_WINDOW)
        notes.append(
            f"{scenario} / {arm}: {int(stopped.sum())} of {len(found)} runs stopped early by the stop rule "
            f"({STOP_RULE} = {stop_at:g}). Every figure reads each run's own evaluations (the asymptote "
            "its own last ones, the area the epochs every compared run has); only the curves draw each "
            f"one's last evaluation on to epoch {n - 1}, dotted"
            + (f"; for time to threshold a stopped run counts as having reached {metrics.THRESHOLD:.0%} "
               "at its last epoch"
               if counted else "")
        )  # fmt: skip
    decomposition, spec = _decomposition_of(found[0], notes)
    longest = max(found, key=lambda run: len(run.rows))
    epochs, env_steps = _grid(longest.rows, n)
    module_names = [c.split("/", 1)[1] for c in found[0].rows[0] if c.startswith("success/")]

    def column(name: str) -> np.ndarray:
        values = [[row.get(name, np.nan) for row in run.rows[:n]] for run in found]
        return np.array([v + [v[-1]] * (n - len(v)) for v in values], dtype=np.float64)

    return ArmCurves(
        scenario=scenario, arm=arm,
        agent=found[0].agent, task=found[0].task,
        seeds=tuple(run.seed for run in found),
        epochs=epochs, env_steps=env_steps,
        success=column("success_rate"), returns=column("mean_return"),
        modules={m: column(f"success/{m}") for m in module_names},
        wall_s=np.array([run.rows[-1]["wall_s"] for run in found]),
        wall=column("wall_s"),
        pretraining_steps=np.array([run.pretraining_steps for run in found]),
        evaluated=np.array([min(len(run.rows), n) for run in found]),
        stopped=stopped, budget=budget,
        behind={m: column(f"behind/{m}") for m in module_names
                if f"behind/{m}" in found[0].rows[0] and (spec is None or _hands_to_a_push(spec, m))},
        run_dirs=tuple(run.run_dir for run in found),
        decomposition=decomposition, modules_digest=spec.modules_digest if spec is not None else "",
    )  # fmt: skip


def _hands_to_a_push(spec: TaskSpec, module: str) -> bool:
    """Whether ``module`` hands over to a module that pushes or slides the object: the modules whose
    hand-over side (``behind/<module>``) the report shows."""
    successor = spec.successor(module) if module in spec.module_names else None
    return successor is not None and spec.module(successor).skill in PUSH_SKILLS


def _decomposition_of(run: RunRecord, notes: list[str]) -> tuple[str, TaskSpec | None]:
    """The decomposition of a run (run_info, else its settings, else its task's default) and its
    task spec so decomposed, as its task is registered in this process (None: it is not)."""
    choice = run.decomposition or None
    try:
        spec = run.task_spec()
    except ModbenchError as error:
        notes.append(
            f"{run.run_dir.name}: its modules cannot be identified ({error}); they are compared by name only"
        )
        return str(choice or ""), None
    return spec.decomposition, spec
