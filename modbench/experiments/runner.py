"""Runs a matrix on this machine: skips finished runs, runs the rest in a process pool.

The driver is the only writer of the results store: workers train and return their curve, the
driver writes each run's directory (config, provenance, curve, run info, DONE last). Workers
checkpoint their run after every epoch under ``.checkpoints/``; a run interrupted part-way resumes
from its checkpoint and ends with the same curve. A run that fails writes its error and the
matrix goes on. A finished run whose files are corrupted is
reported by name and redone; nothing else is touched.

One driver at a time: ``run_matrix`` holds the results folder's lock
(``modbench.experiments.lock.locked_results``) while it runs, so a second driver on the same folder is
refused instead of training the same runs and colliding on their checkpoints.

Interrupting (SIGINT, e.g. Ctrl-C, or SIGTERM) stops a matrix gracefully. Workers ignore SIGINT
(only the driver reacts, so a Ctrl-C sent to the whole process group prints no worker tracebacks).
On the first of these signals the driver cancels the queued runs, terminates the workers that are
training (their checkpoint of the last finished epoch stays under ``.checkpoints/KEY``: a rerun
resumes them; no half-done run directory is ever written), writes every run that had already
finished and raises ``MatrixInterrupted`` (a ``KeyboardInterrupt``), whose ``exit_code`` is 130
for SIGINT and 143 for SIGTERM. The Ray backend does the same by cancelling its remaining tasks
with ``ray.cancel(force=True)``, which kills the worker of a running task (the checkpoint stays);
Ray worker processes keep Ray's own signal handling. Signal handlers are installed only when
``run_matrix`` is called from the main thread; elsewhere the caller's handling applies.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import shutil
import traceback
from collections.abc import Callable
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from modbench.core.errors import ModbenchError
from modbench.core.files import read_json, write_json
from modbench.experiments.filmstrip import record_filmstrips
from modbench.experiments.floors import measure_floors
from modbench.experiments.lock import LOCK_FILE, locked_results
from modbench.experiments.matrix import Matrix, RunSpec
from modbench.experiments.similarities import measure_similarity
from modbench.experiments.store import (
    CONFIG_FILE,
    CORRUPT_DIR,
    DONE_FILE,
    ERROR_FILE,
    LOG_FILE,
    MATRIX_FILE,
    CorruptRunError,
    RunRecord,
    arm_column_problems,
    is_finished,
    move_aside,
    read_run,
    recorded_config,
    stand_in,
    write_failed_run,
    write_finished_run,
)
from modbench.experiments.tensorboard import TENSORBOARD_DIR, epoch_scalars
from modbench.experiments.workers import (
    BACKENDS,
    StopSignals,
    local_results,
    ray_results,
    run_identity,
    set_checkpoint_aside,
    train_run,
)

if TYPE_CHECKING:
    from modbench.learn.agents import OnEpoch

log = logging.getLogger(__name__)
#: Scratch folder of in-progress runs' checkpoints, inside the results folder.
CHECKPOINTS = ".checkpoints"


@dataclass
class MatrixReport:
    total: int
    skipped: list[str] = field(default_factory=list)
    finished: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    redone_corrupt: list[str] = field(default_factory=list)
    reset_checkpoints: list[str] = field(default_factory=list)  # unreadable checkpoints moved aside


class MatrixInterrupted(KeyboardInterrupt):
    """``run_matrix`` was stopped by SIGINT or SIGTERM after writing the runs that had finished.

    ``report`` says what was done (finished runs, failures), ``resumable`` how many unfinished
    runs have a checkpoint to resume from, ``exit_code`` is the shell's 128 + signal number (130
    for SIGINT, 143 for SIGTERM) and ``str()`` the one line to show, without a ``modbench:`` prefix.
    """

    def __init__(self, signum: int, report: MatrixReport, resumable: int) -> None:
        self.signum = signum
        self.report = report
        self.resumable = resumable
        done = len(report.skipped) + len(report.finished)
        if resumable == 1:
            resume = "1 run resumes from its checkpoint"
        else:
            resume = f"{resumable} runs resume from their checkpoints"
        super().__init__(
            f"interrupted: {done} of {report.total} runs finished; "
            f"run the same command again to resume ({resume})"
        )

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


#: Inside a single run's folder (``run_one``): its checkpoint while it trains.
RUN_CHECKPOINT = ".checkpoint"


def run_one(
    spec: RunSpec, run_dir: Path, on_epoch: OnEpoch | None = None, *, tensorboard: bool = False, **config: Any
) -> list[dict[str, Any]]:
    """Train one run into ``run_dir`` (``modbench train``) as the runner writes a matrix's runs:
    ``DONE`` last, ``log.txt``, the folder locked while it trains and a checkpoint after every epoch
    (``run_dir/.checkpoint``), so that the same command after a kill resumes with the same curve.
    ``config`` is recorded beside the run's own (the torch threads, say). Returns the curve rows.

    A finished run of the same configuration is not trained again; a folder holding anything else
    (another run, other files, the failed run or the checkpoint of another configuration) is
    refused with ``ModbenchError``, as is a setting the agent refuses (nothing is written then).
    A folder inside a results folder (its parent holds ``matrix.json`` or ``.lock``) is written
    only while that results folder's lock is held too: refused while ``modbench run`` (or another
    command) holds it. A run that crashes leaves ``error.txt`` and raises. With ``tensorboard``, each
    evaluation's scalars go to ``run_dir/tensorboard/`` as it trains (not part of the config)."""
    if run_dir.exists() and not run_dir.is_dir():
        raise ModbenchError(f"{run_dir}: exists and is not a folder; pass another --out")
    expected = json.loads(json.dumps({**spec.config(), **config}))
    created = not run_dir.exists()
    parent = run_dir.absolute().parent
    try:
        with contextlib.ExitStack() as stack:
            if (parent / MATRIX_FILE).exists() or os.path.lexists(parent / LOCK_FILE):
                stack.enter_context(locked_results(parent))  # a run of a results folder: one writer
            return _run_one_locked(spec, run_dir, on_epoch, expected, tensorboard)
    except ModbenchError:
        if created:  # refused before any epoch was trained: no folder left behind
            _remove_untrained(run_dir)
        raise


def _remove_untrained(run_dir: Path) -> None:
    """Remove ``run_dir``, made by this command, when it holds no trained epoch and no run record:
    only its lock and the claim of a checkpoint (``checkpoint_run``) written before a refusal."""
    from modbench.learn.checkpoint import checkpoint_epoch

    records = (DONE_FILE, ERROR_FILE, CONFIG_FILE)
    if checkpoint_epoch(run_dir / RUN_CHECKPOINT) is None and not any(
        (run_dir / r).exists() for r in records
    ):
        shutil.rmtree(run_dir, ignore_errors=True)


def _refuse_another_configuration(run_dir: Path, what: str, recorded: Any, expected: dict[str, Any]) -> None:
    """``ModbenchError`` (one line) unless ``recorded`` (a config) is ``expected`` in every field
    ``expected`` has."""
    from modbench.learn.checkpoint import differences

    recorded = recorded if isinstance(recorded, dict) else {}
    if {k: recorded.get(k) for k in expected} != expected:
        raise ModbenchError(
            f"{run_dir} holds {what} of another configuration ({differences(recorded, expected)}); "
            "pass another --out or remove it"
        )


def _run_one_locked(
    spec: RunSpec,
    run_dir: Path,
    on_epoch: OnEpoch | None,
    expected: dict[str, Any],
    tensorboard: bool = False,
) -> list[dict[str, Any]]:
    from modbench.learn.checkpoint import (  # torch-heavy: imported when a run trains
        POLICY,
        checkpoint_problem,
        checkpoint_run,
    )

    with locked_results(run_dir):
        if is_finished(run_dir):
            try:
                record = read_run(run_dir)
            except CorruptRunError as error:
                raise ModbenchError(
                    f"{error}; that finished run is corrupted: remove it yourself, or pass another --out"
                ) from None
            _refuse_another_configuration(run_dir, "a finished run", record.config, expected)
            return record.rows
        ours = {LOCK_FILE, RUN_CHECKPOINT, CORRUPT_DIR, ERROR_FILE, CONFIG_FILE, LOG_FILE, TENSORBOARD_DIR}
        others = sorted(p.name for p in run_dir.iterdir() if p.name not in ours)
        others = [name for name in others if not name.startswith(f"{RUN_CHECKPOINT}.")]  # .old, .tmp
        if others:
            raise ModbenchError(
                f"{run_dir}: already holds {others} (an earlier run's files?); pass another --out, "
                "or remove it yourself"
            )
        if os.path.lexists(run_dir / CONFIG_FILE) or os.path.lexists(run_dir / ERROR_FILE):
            what = "a failed run" if os.path.lexists(run_dir / ERROR_FILE) else "a run"
            _refuse_another_configuration(run_dir, what, recorded_config(run_dir), expected)
        checkpoint = run_dir / RUN_CHECKPOINT
        identity = run_identity(spec)
        owner = checkpoint_run(checkpoint)
        if owner is not None and owner.get("key") != identity["key"]:
            _refuse_another_configuration(run_dir, "a checkpoint", owner.get("config"), identity["config"])
        problem = checkpoint_problem(checkpoint, identity)
        if problem is not None:
            moved = set_checkpoint_aside(checkpoint, run_dir)
            log.warning(
                "%s; moved to %s: the run starts again from epoch 0", problem, ", ".join(map(str, moved))
            )
        log_text = io.StringIO()
        try:
            with epoch_scalars(run_dir / TENSORBOARD_DIR if tensorboard else None, on_epoch) as hook:
                result = train_run(spec, checkpoint, log_text, hook, aside=run_dir)
        except ModbenchError:
            raise
        except Exception as error:
            error_text = f"{type(error).__name__}: {error}\n\n{traceback.format_exc()}"
            write_failed_run(run_dir, expected, error_text, log_text.getvalue())
            raise
        recorded = {**expected, "resolved_settings": result["resolved_settings"],
                    "resumed_from_epoch": result["resumed_from_epoch"]}  # fmt: skip
        write_finished_run(
            run_dir, recorded, result["provenance"], result["rows"], result["run_info"], result["log"],
            checkpoint / POLICY,
        )  # fmt: skip
        shutil.rmtree(checkpoint, ignore_errors=True)
        return list(result["rows"])


def pending_runs(matrix: Matrix, results: Path, report: MatrixReport) -> list[RunSpec]:
    """The runs still to do, seed by seed (every arm's seed 0, then every arm's seed 1, ...): a
    matrix stopped part-way has its arms at the same seeds, ready to compare. A finished run whose
    files are corrupted (``read_run``; ``arm_column_problems`` among the finished runs of its
    arm) is moved aside and redone; a checkpoint that does not match its run
    (``checkpoint_problem``) is moved aside and its run starts again from epoch 0."""
    from modbench.learn.checkpoint import checkpoint_problem  # torch-heavy: imported when a matrix runs

    specs = matrix.runs()
    corrupt = corrupted_runs(specs, results)
    standing = {
        spec.key: found
        for spec in specs
        if not is_finished(results / spec.key)
        and (found := stand_in(results, spec.key, spec.budget.epochs)) is not None
    }
    todo = []
    for spec in specs:
        if spec.key in standing:
            log.info(
                "%s: the finished run %s stands for it (stopped before its lower cap)",
                spec.key,
                standing[spec.key].name,
            )
            report.skipped.append(spec.key)
            continue
        if is_finished(results / spec.key) and spec.key not in corrupt:
            report.skipped.append(spec.key)
            continue
        if spec.key in corrupt:
            aside = move_aside(results / spec.key, results)
            log.warning("%s; moved to %s and redoing the run", corrupt[spec.key], aside)
            report.redone_corrupt.append(spec.key)
        checkpoint = results / CHECKPOINTS / spec.key
        problem = checkpoint_problem(checkpoint, run_identity(spec))
        if problem is not None:
            moved = set_checkpoint_aside(checkpoint, results)
            log.warning(
                "%s; moved to %s: the run starts again from epoch 0", problem, ", ".join(map(str, moved))
            )
            report.reset_checkpoints.append(spec.key)
        todo.append(spec)
    return sorted(todo, key=lambda spec: spec.seed)


def corrupted_runs(specs: list[RunSpec], results: Path) -> dict[str, str]:
    """Run key -> why its finished run in ``results`` is corrupted, for the runs of ``specs`` with
    a finished folder of their own: files that ``read_run`` refuses, or a curve without module
    columns that the other finished runs of its arm have (``arm_column_problems``). Reads only."""
    corrupt: dict[str, str] = {}
    sound: list[RunRecord] = []
    for spec in specs:
        if not is_finished(results / spec.key):
            continue
        try:
            sound.append(read_run(results / spec.key))
        except CorruptRunError as error:
            corrupt[spec.key] = str(error)
    for path, problem in arm_column_problems(sound).items():
        corrupt[path.name] = f"{path}: {problem}"
    return corrupt


@dataclass(frozen=True)
class PlannedRun:
    """What ``modbench run`` would do with one run of a matrix (``plan``)."""

    spec: RunSpec
    status: str  # "finished", "finished: RUN stands for it", "resumes after epoch N" or "to run"
    resolved_settings: dict[str, Any]
    estimate_s: float | None  # CPU seconds still to spend (None: nothing measured to estimate from)
    #: where the estimate's seconds per env step come from: one of ``ESTIMATE_SOURCES``
    estimate_from: str = ""

    @property
    def finished(self) -> bool:
        """Nothing left to train: finished in the results folder, or a finished run the stop rule
        ended before a lower cap stands for it (``stand_in``)."""
        return self.status == "finished" or self.status.startswith("finished:")


#: The sources of a dry run's CPU estimate, the first that knows the run's agent and task.
ESTIMATE_SOURCES = {
    "results": "the finished runs of the same agent and task in the results folder",
    "campaign": "the thesis campaign's runs of the same agent and task (modbench/experiments/"
    "cpu_estimates.json, made by python tools/cpu_estimates.py; seconds of the campaign's machine)",
    "probe": "a probe timed here: one training cycle of the run's agent on its task (source pre-training "
    "cut to a cycle per source and not counted)",
}
#: The per-task, per-agent table of the committed campaign runs' seconds (``tools/cpu_estimates.py``).
CPU_ESTIMATES = Path(__file__).resolve().parent / "cpu_estimates.json"


def plan(matrix: Matrix, results: Path) -> list[PlannedRun]:
    """The runs of ``matrix`` in the order they would start, what is already done of each in
    ``results``, the settings each agent resolves, and an estimate of the CPU seconds each still
    costs: its remaining env steps at the seconds per env step of, first found, the finished runs of
    the same agent and task in ``results`` (evaluations included), the committed campaign's runs of
    that agent and task (``CPU_ESTIMATES``), or a probe of one training cycle here
    (``ESTIMATE_SOURCES``). Reads only: nothing is moved or written.

    First, every arm's transfer sources and module repository are checked (``Agent.check_sources``):
    one that training could not load is refused with one ``ModbenchError`` line naming the
    scenario, the arm and the bad id, with the stored ones."""
    from modbench.core.registry import task_spec
    from modbench.learn.agents import make_agent
    from modbench.learn.checkpoint import checkpoint_epoch, checkpoint_problem

    checked = set()
    for spec in matrix.runs():  # before anything else: a misspelt source is one line, not a failed run
        if (spec.scenario, spec.arm) not in checked:
            checked.add((spec.scenario, spec.arm))
            try:
                make_agent(spec.agent, **spec.run_settings).check_sources(spec.task)
            except ModbenchError as error:
                raise ModbenchError(f"scenario {spec.scenario}, arm {spec.arm}: {error}") from None
    rates = {(*key, "results"): rate for key, rate in _seconds_per_env_step(results).items()}
    campaign = _campaign_seconds_per_env_step()
    corrupt = corrupted_runs(matrix.runs(), results)
    planned = []
    for spec in sorted(matrix.runs(), key=lambda s: s.seed):
        done_epochs = 0
        checkpoint = results / CHECKPOINTS / spec.key
        corrupted = spec.key in corrupt
        if is_finished(results / spec.key) and not corrupted:
            status, done_epochs = "finished", spec.budget.epochs
        elif not corrupted and (standing := stand_in(results, spec.key, spec.budget.epochs)) is not None:
            status, done_epochs = f"finished: {standing.name} stands for it", spec.budget.epochs
        elif checkpoint_problem(checkpoint, run_identity(spec)) is not None:
            status = "to run (its checkpoint does not match it: set aside, from epoch 0)"
        elif (epoch := checkpoint_epoch(checkpoint)) is not None:
            status, done_epochs = f"resumes after epoch {epoch}", epoch
        else:
            status = "to run"
        if corrupted:
            status += " (its finished files are corrupted: moved aside and redone)"
        steps_per_epoch = (
            spec.budget.cycles * spec.budget.episodes_per_cycle * task_spec(spec.task).max_episode_steps
        )
        remaining = (spec.budget.epochs - done_epochs) * steps_per_epoch
        rate, source = None, ""
        if remaining > 0:
            rate, source = _rate(spec, rates, campaign, steps_per_epoch)
        estimate = 0.0 if rate is None else rate * remaining
        resolved = make_agent(spec.agent, **spec.run_settings).settings()
        planned.append(PlannedRun(spec, status, resolved, estimate, source))
    return planned


def _rate(
    spec: RunSpec,
    rates: dict[tuple[str, str, str], float],
    campaign: dict[tuple[str, str], float],
    steps_per_epoch: int,
) -> tuple[float, str]:
    """The seconds per env step to estimate ``spec`` from, and its source (``ESTIMATE_SOURCES``);
    a probe's rate is kept in ``rates`` for the other runs of the same agent, task and budget."""
    if (found := rates.get((spec.agent, spec.task, "results"))) is not None:
        return found, "results"
    if (found := campaign.get((spec.agent, spec.task))) is not None:
        return found, "campaign"
    key = (spec.agent, spec.task, f"probe {json.dumps(spec.budget.record(), sort_keys=True)}")
    if key not in rates:
        rates[key] = _probe_seconds_per_env_step(spec, steps_per_epoch)
    return rates[key], "probe"


def _campaign_seconds_per_env_step() -> dict[tuple[str, str], float]:
    """(agent, task) -> seconds per env step of the committed campaign's runs (``CPU_ESTIMATES``)."""
    data = read_json(CPU_ESTIMATES)
    table = data.get("estimates", {}) if isinstance(data, dict) else {}
    return {
        (agent, task): float(entry["seconds_per_env_step"])
        for task, agents in table.items()
        for agent, entry in agents.items()
    }


def _probe_seconds_per_env_step(spec: RunSpec, steps_per_epoch: int) -> float:
    """Wall seconds per env step of ``spec``'s epochs, timed here: its agent (with its settings, but
    writing no modules: no ``save_to``; a transfer baseline's source pre-training cut to one cycle
    per source) trains one epoch of one cycle of the run's episodes and updates, one test episode
    per evaluation, on one torch thread; an epoch of the run's budget is then its cycles at the
    probe's cycle time and its test episodes at the probe's test episode time. Nothing is written."""
    import torch

    from modbench.core.budget import Budget
    from modbench.learn.agents import make_agent

    settings = {k: v for k, v in spec.run_settings.items() if k != "save_to"}
    resolved = make_agent(spec.agent, **settings).settings()
    if "pretrain_epochs" in resolved:  # the transfer baselines (modbench.baselines.pretraining)
        settings.update(pretrain_epochs=1, pretrain_cycles=max(1, len(resolved.get("sources") or [])))
    budget = spec.budget
    probe = Budget(
        epochs=1, cycles=1, rollouts_per_cycle=budget.rollouts_per_cycle,
        updates_per_cycle=budget.updates_per_cycle, test_episodes=1,
        workers_equivalent=budget.workers_equivalent,
    )  # fmt: skip
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as a worker trains
    try:
        curve = make_agent(spec.agent, **settings).train(spec.task, probe, spec.seed)
    finally:
        torch.set_num_threads(threads)
    episode = curve[0].wall_s  # the evaluation before training: one test episode
    cycle = max(curve[-1].wall_s - 2 * episode, 0.0)
    return (budget.cycles * cycle + budget.test_episodes * episode) / max(steps_per_epoch, 1)


def _seconds_per_env_step(results: Path) -> dict[tuple[str, str], float]:
    """(agent, task) -> wall seconds per env step of the finished runs in ``results`` (mean)."""
    found: dict[tuple[str, str], list[float]] = {}
    if not results.is_dir():
        return {}
    for done in results.glob(f"*/{DONE_FILE}"):
        try:
            record = read_run(done.parent)
        except CorruptRunError:
            continue
        key, rows = (record.agent, record.task), record.rows
        if rows and rows[-1]["env_steps"] > 0:
            found.setdefault(key, []).append(rows[-1]["wall_s"] / rows[-1]["env_steps"])
    return {key: sum(v) / len(v) for key, v in found.items()}


def run_matrix(
    matrix: Matrix,
    results: Path,
    workers: int,
    on_finish: Callable[[RunSpec, bool], None] | None = None,
    backend: str = "local",
    address: str | None = None,
    on_progress: Callable[[dict[str, int]], None] | None = None,
    on_start: Callable[[], None] | None = None,
    tensorboard: bool = False,
) -> MatrixReport:
    """Run the unfinished runs of ``matrix``; ``on_progress`` gets, every few seconds, the last
    checkpointed epoch of each run in progress (read from its checkpoint: no messages needed).
    With ``tensorboard``, the workers write each evaluation's scalars into ``RUN/tensorboard/``
    (``modbench.experiments.tensorboard``) as they train.

    Holds the results folder's lock throughout (``ModbenchError`` if another process holds it:
    then nothing is written and ``on_start`` is not called; it is called once the lock is held).
    On SIGINT or SIGTERM (see the module docstring) it writes the runs that had finished, stops
    the rest and raises ``MatrixInterrupted``."""
    if backend not in BACKENDS:
        raise ModbenchError(f"unknown backend {backend!r}; choose one of: {', '.join(BACKENDS)}")
    with locked_results(results), StopSignals().installed() as stop:
        if on_start is not None:
            on_start()
        report = _run_locked(
            matrix, results, workers, on_finish, backend, address, on_progress, stop, tensorboard
        )
        if stop.signum is not None:
            raise MatrixInterrupted(stop.signum, report, _resumable(matrix, results, report))
        record_filmstrips(_first_finished(matrix, results))  # the report only reads them
        return report


def _first_finished(matrix: Matrix, results: Path) -> list[Path]:
    """The folder of each arm's finished run of the lowest seed: the run its filmstrip shows."""
    first: dict[tuple[str, str], Path] = {}
    for spec in sorted(matrix.runs(), key=lambda s: s.seed):
        if (spec.scenario, spec.arm) not in first and is_finished(results / spec.key):
            first[(spec.scenario, spec.arm)] = results / spec.key
    return list(first.values())


def _resumable(matrix: Matrix, results: Path, report: MatrixReport) -> int:
    """How many of the matrix's unfinished runs have a checkpoint to resume from."""
    from modbench.learn.checkpoint import checkpoint_epoch

    done = {*report.skipped, *report.finished}
    keys = [spec.key for spec in matrix.runs() if spec.key not in done]
    return sum(checkpoint_epoch(results / CHECKPOINTS / key) is not None for key in keys)


def _run_locked(
    matrix: Matrix,
    results: Path,
    workers: int,
    on_finish: Callable[[RunSpec, bool], None] | None,
    backend: str,
    address: str | None,
    on_progress: Callable[[dict[str, int]], None] | None,
    stop: StopSignals,
    tensorboard: bool = False,
) -> MatrixReport:
    """``run_matrix``'s work, with the folder locked; returns early (what is written is written)
    once ``stop()`` is true."""
    from modbench.learn.checkpoint import POLICY, checkpoint_epoch  # torch-heavy: imported when a matrix runs

    specs = matrix.runs()
    report = MatrixReport(total=len(specs))
    manifest = matrix.manifest()
    if read_json(results / MATRIX_FILE) != manifest:  # rewritten only when the matrix changed
        write_json(results / MATRIX_FILE, manifest)
    targets = [s.target for s in matrix.scenarios]
    measure_floors(targets, results)  # once per task: the report only reads them
    repositories = [spec.settings.get("repo") for spec in specs if spec.agent == "mddpg"]
    if repositories:
        measure_similarity(targets, repositories[0], results)
    todo = pending_runs(matrix, results, report)
    if not todo:
        return report
    checkpoints = results / CHECKPOINTS
    if backend == "local":
        outcomes = local_results(todo, checkpoints, workers, stop, tensorboard)
    else:
        outcomes = ray_results(todo, checkpoints, workers, address, stop, tensorboard)
    unfinished = {spec.key for spec in todo}
    with closing(outcomes):  # an error while writing stops the workers before the lock goes
        for outcome in outcomes:  # the driver is the only writer of the store
            if outcome is None:
                if on_progress is not None:
                    epochs = {k: checkpoint_epoch(checkpoints / k) for k in sorted(unfinished)}
                    on_progress({k: e for k, e in epochs.items() if e is not None})
                continue
            spec, result = outcome
            unfinished.discard(spec.key)
            run_dir = results / spec.key
            config = {**spec.config(), "matrix": matrix.name}
            if "error" in result:
                if write_failed_run(run_dir, config, result["error"], result.get("log", "")):
                    report.failed[spec.key] = result["error"].splitlines()[0]
                else:  # finished meanwhile (by a driver that did not lock the folder): left as it is
                    report.skipped.append(spec.key)
            else:
                if result.get("reset_checkpoint") and spec.key not in report.reset_checkpoints:
                    report.reset_checkpoints.append(spec.key)  # its learners refused it: set aside
                config["resolved_settings"] = result["resolved_settings"]
                config["resumed_from_epoch"] = result["resumed_from_epoch"]
                write_finished_run(
                    run_dir, config, result["provenance"], result["rows"], result["run_info"], result["log"],
                    checkpoints / spec.key / POLICY,
                )  # fmt: skip
                shutil.rmtree(checkpoints / spec.key, ignore_errors=True)
                report.finished.append(spec.key)
            if on_finish is not None:
                on_finish(spec, "error" not in result)
    return report
