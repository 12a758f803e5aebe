"""Runs a matrix on this machine: skips finished runs, runs the rest in a process pool.

The driver is the only writer of the results store: workers train and return their curve, the
driver writes each run's directory (config, provenance, curve, run info, DONE last). Workers
checkpoint their run after every epoch under ``.checkpoints/``; a run interrupted part-way resumes
from its checkpoint and ends with the same curve. A run that fails writes its error and the
matrix goes on. A finished run whose files are corrupted is
reported by name and redone; nothing else is touched.

One driver at a time: ``run_matrix`` holds the results folder's lock
(``modbench.experiments.store.locked_results``) while it runs, so a second driver on the same folder is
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
import multiprocessing
import os
import shutil
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Generator, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import closing, contextmanager
from dataclasses import dataclass, field
from multiprocessing.connection import wait as wait_for_sentinels
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

from modbench.core.errors import ModbenchError
from modbench.core.files import read_json, write_json
from modbench.experiments.matrix import Matrix, RunSpec
from modbench.experiments.store import (
    CONFIG_FILE,
    CORRUPT_DIR,
    DONE_FILE,
    ERROR_FILE,
    LOCK_FILE,
    LOG_FILE,
    MATRIX_FILE,
    CorruptRunError,
    finished_curve,
    is_finished,
    locked_results,
    move_aside,
    write_failed_run,
    write_finished_run,
)

if TYPE_CHECKING:
    from modbench.learn.agents import OnEpoch

log = logging.getLogger(__name__)
#: Scratch folder of in-progress runs' checkpoints, inside the results folder.
CHECKPOINTS = ".checkpoints"
PROGRESS_SECONDS = 2.0
#: How often the driver looks for a stop signal while it waits for runs to finish.
POLL_SECONDS = 0.1
#: How long terminated workers get to exit before they are killed.
TERMINATE_SECONDS = 10.0
#: The signals that stop a matrix gracefully.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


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


class _StopSignals:
    """Records the first SIGINT or SIGTERM while a matrix runs, so the driver can stop at a safe
    point: the handler only records the signal (no exception in the middle of writing a run)."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._handled: list[int] = []

    def __call__(self) -> bool:
        """Whether a stop was asked for."""
        return self.signum is not None

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signum is None:
            self.signum = signum

    @contextmanager
    def installed(self) -> Iterator[_StopSignals]:
        """Handle the stop signals for the duration of the block (from the main thread only; a
        signal the caller ignores, as a shell does for background jobs, stays ignored)."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {}
        for signum in STOP_SIGNALS:
            if signal.getsignal(signum) is not signal.SIG_IGN:
                previous[signum] = signal.signal(signum, self._handle)
        self._handled = list(previous)
        try:
            yield self
        finally:
            self._handled = []
            for signum, handler in previous.items():
                signal.signal(signum, handler if handler is not None else signal.SIG_DFL)

    def reclaim(self) -> None:
        """Install the handlers again after a library replaced them (``ray.init`` installs its
        own SIGTERM handler, which would end the driver without writing anything)."""
        if threading.current_thread() is threading.main_thread():
            for signum in self._handled:
                signal.signal(signum, self._handle)


@contextmanager
def _sigint_blocked() -> Iterator[None]:
    """Block SIGINT in this thread for the duration of the block: worker processes started in it
    inherit the blocked signal (until ``_init_worker`` ignores it), so a Ctrl-C that reaches the
    whole process group while a worker starts up prints no traceback; the driver gets it after."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _setup_worker() -> None:
    import torch

    from modbench.experiments.builtins import load_builtin_agents, load_builtin_tasks

    torch.set_num_threads(1)
    load_builtin_tasks()
    load_builtin_agents()


def _init_worker(driver: int) -> None:
    """Initializer of the pool's workers: SIGINT ignored (the driver alone reacts to it and
    terminates the workers), ended with the driver ``driver`` (pid) even if it is killed, one
    torch thread, the built-in tasks and agents registered."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # first: a Ctrl-C pending since spawn is dropped
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    _end_with_the_driver(driver)
    _setup_worker()


def _end_with_the_driver(driver: int) -> None:
    """Ask Linux to send this worker SIGTERM when its parent, the driver, dies (a SIGKILL of the
    driver would otherwise leave the workers training to the end with nobody to write their runs;
    the checkpoint of their last epoch stays). Elsewhere nothing is done."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(pr_set_pdeathsig, signal.SIGTERM, 0, 0, 0) != 0:
        log.debug("could not ask to end with the driver: errno %d", ctypes.get_errno())
    if os.getppid() != driver:  # it died before the request was in place
        os._exit(1)


def execute(spec: RunSpec, checkpoint: Path | None = None) -> dict[str, Any]:
    """Train one run (in a worker), resuming from ``checkpoint`` if one is there; returns what
    the driver writes, or the error."""
    log_text = io.StringIO()
    try:
        return _train(spec, checkpoint, log_text)
    except Exception as error:  # noqa: BLE001 - a failed run is recorded, the matrix goes on
        return {
            "error": f"{type(error).__name__}: {error}\n\n{traceback.format_exc()}",
            "log": log_text.getvalue(),
        }


def _train(
    spec: RunSpec, checkpoint: Path | None, log_text: io.StringIO, on_epoch: OnEpoch | None = None
) -> dict[str, Any]:
    """Train ``spec`` (its log into ``log_text``); what the driver writes of a finished run."""
    from modbench.core.provenance import provenance
    from modbench.learn.agents import make_agent
    from modbench.learn.checkpoint import checkpoint_epoch

    handler = logging.StreamHandler(log_text)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    level = root.level
    root.addHandler(handler)
    root.setLevel(logging.INFO)
    logging.captureWarnings(True)
    try:
        log.info("run %s: agent %s on %s, seed %d", spec.key, spec.agent, spec.task, spec.seed)
        agent = make_agent(spec.agent, **spec.settings)
        resumed = checkpoint_epoch(checkpoint) if checkpoint is not None else None
        curve = agent.train(spec.task, spec.budget, spec.seed, on_epoch=on_epoch, checkpoint=checkpoint)
        log.info("finished: %d evaluations, last test success %.2f", len(curve), curve[-1].success_rate)
        return {
            "log": log_text.getvalue(),
            "resumed_from_epoch": resumed,
            "rows": [p.row() for p in curve],
            "run_info": agent.run_info(),
            "resolved_settings": agent.settings(),
            "provenance": provenance(),
        }
    finally:
        root.removeHandler(handler)
        root.setLevel(level)


#: Inside a single run's folder (``run_one``): its checkpoint while it trains.
RUN_CHECKPOINT = ".checkpoint"


def run_one(
    spec: RunSpec, run_dir: Path, on_epoch: OnEpoch | None = None, **config: Any
) -> list[dict[str, Any]]:
    """Train one run into ``run_dir`` (``modbench train``) as the runner writes a matrix's runs:
    ``DONE`` last, ``log.txt``, the folder locked while it trains and a checkpoint after every epoch
    (``run_dir/.checkpoint``), so that the same command after a kill resumes with the same curve.
    ``config`` is recorded beside the run's own (the torch threads, say). Returns the curve rows.

    A finished run of the same configuration is not trained again; a folder holding anything else
    (another run, other files) is refused with ``ModbenchError``, as is a setting the agent refuses
    (nothing is written then). A run that crashes leaves ``error.txt`` and raises."""
    if run_dir.exists() and not run_dir.is_dir():
        raise ModbenchError(f"{run_dir}: exists and is not a folder; pass another --out")
    expected = json.loads(json.dumps({**spec.config(), **config}))
    created = not run_dir.exists()
    try:
        return _run_one_locked(spec, run_dir, on_epoch, expected)
    except ModbenchError:
        if created:  # refused before anything was written: no folder left behind
            with contextlib.suppress(OSError):
                run_dir.rmdir()
        raise


def _run_one_locked(
    spec: RunSpec, run_dir: Path, on_epoch: OnEpoch | None, expected: dict[str, Any]
) -> list[dict[str, Any]]:
    from modbench.learn.checkpoint import (  # torch-heavy: imported when a run trains
        POLICY,
        checkpoint_problem,
    )

    with locked_results(run_dir):
        if is_finished(run_dir):
            recorded = read_json(run_dir / CONFIG_FILE) or {}
            if {k: recorded.get(k) for k in expected} != expected:
                raise ModbenchError(
                    f"{run_dir}: holds a finished run of another configuration; pass another --out, "
                    "or remove it yourself"
                )
            return finished_curve(run_dir)
        ours = {LOCK_FILE, RUN_CHECKPOINT, CORRUPT_DIR, ERROR_FILE, CONFIG_FILE, LOG_FILE}
        others = sorted(p.name for p in run_dir.iterdir() if p.name not in ours)
        if others:
            raise ModbenchError(
                f"{run_dir}: already holds {others} (an earlier run's files?); pass another --out, "
                "or remove it yourself"
            )
        checkpoint = run_dir / RUN_CHECKPOINT
        problem = checkpoint_problem(checkpoint)
        if problem is not None:
            aside = move_aside(checkpoint, run_dir)
            log.warning("%s; moved to %s: the run starts again from epoch 0", problem, aside)
        log_text = io.StringIO()
        try:
            result = _train(spec, checkpoint, log_text, on_epoch)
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
    matrix stopped part-way has its arms at the same seeds, ready to compare."""
    from modbench.learn.checkpoint import checkpoint_problem  # torch-heavy: imported when a matrix runs

    todo = []
    for spec in matrix.runs():
        run_dir = results / spec.key
        if is_finished(run_dir):
            try:
                finished_curve(run_dir)
                report.skipped.append(spec.key)
                continue
            except CorruptRunError as error:
                aside = move_aside(run_dir, results)
                log.warning("%s; moved to %s and redoing the run", error, aside)
                report.redone_corrupt.append(spec.key)
        checkpoint = results / CHECKPOINTS / spec.key
        problem = checkpoint_problem(checkpoint)
        if problem is not None:
            aside = move_aside(checkpoint, results)
            log.warning("%s; moved to %s: the run starts again from epoch 0", problem, aside)
            report.reset_checkpoints.append(spec.key)
        todo.append(spec)
    return sorted(todo, key=lambda spec: spec.seed)


@dataclass(frozen=True)
class PlannedRun:
    """What ``modbench run`` would do with one run of a matrix (``plan``)."""

    spec: RunSpec
    status: str  # "finished", "resumes after epoch N" or "to run"
    resolved_settings: dict[str, Any]
    estimate_s: float | None  # CPU seconds still to spend (None: nothing measured to estimate from)


def plan(matrix: Matrix, results: Path) -> list[PlannedRun]:
    """The runs of ``matrix`` in the order they would start, what is already done of each in
    ``results``, the settings each agent resolves, and an estimate of the CPU seconds each still
    costs: its remaining env steps at the seconds per env step that the finished runs of the same
    agent and task in ``results`` took (evaluations included). Reads only: nothing is moved or written."""
    from modbench.core.registry import task_spec
    from modbench.learn.agents import make_agent
    from modbench.learn.checkpoint import checkpoint_epoch

    rates = _seconds_per_env_step(results)
    planned = []
    for spec in sorted(matrix.runs(), key=lambda s: s.seed):
        done_epochs = 0
        if is_finished(results / spec.key):
            status, done_epochs = "finished", spec.budget.epochs
        elif (epoch := checkpoint_epoch(results / CHECKPOINTS / spec.key)) is not None:
            status, done_epochs = f"resumes after epoch {epoch}", epoch
        else:
            status = "to run"
        steps_per_epoch = (
            spec.budget.cycles * spec.budget.episodes_per_cycle * task_spec(spec.task).max_episode_steps
        )
        rate = rates.get((spec.agent, spec.task))
        remaining = (spec.budget.epochs - done_epochs) * steps_per_epoch
        estimate = None if rate is None else rate * remaining
        planned.append(PlannedRun(spec, status, make_agent(spec.agent, **spec.settings).settings(), estimate))
    return planned


def _seconds_per_env_step(results: Path) -> dict[tuple[str, str], float]:
    """(agent, task) -> wall seconds per env step of the finished runs in ``results`` (mean)."""
    found: dict[tuple[str, str], list[float]] = {}
    if not results.is_dir():
        return {}
    for done in results.glob(f"*/{DONE_FILE}"):
        try:
            rows = finished_curve(done.parent)
            config = read_json(done.parent / CONFIG_FILE) or {}
            key = (str(config["agent"]), str(config["task"]))
        except (CorruptRunError, KeyError):
            continue
        if rows and rows[-1]["env_steps"] > 0:
            found.setdefault(key, []).append(rows[-1]["wall_s"] / rows[-1]["env_steps"])
    return {key: sum(v) / len(v) for key, v in found.items()}


def _execute_on_ray(spec: RunSpec, checkpoint: Path) -> dict[str, Any]:
    _setup_worker()  # Ray's workers keep Ray's signal handling
    return execute(spec, checkpoint)


Outcome = tuple[RunSpec, dict[str, Any]] | None  # None: nothing finished within PROGRESS_SECONDS


def _failure(error: BaseException) -> dict[str, Any]:
    """The outcome of a run whose worker raised instead of returning (it died, say): a failure."""
    text = "".join(traceback.format_exception(error))
    return {"error": f"{type(error).__name__}: {error}\n\n{text}", "log": ""}


def _outcome(future: Future[dict[str, Any]]) -> dict[str, Any]:
    try:
        return future.result()
    except Exception as error:  # noqa: BLE001 - a worker that died: the run failed, the matrix goes on
        return _failure(error)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Terminate the pool's workers (SIGTERM, then SIGKILL for one still there after
    ``TERMINATE_SECONDS``), cancel the queued runs and wait for the pool's threads: a future
    that had finished keeps its result, the others end cancelled or with ``BrokenProcessPool``."""
    processes = list((pool._processes or {}).values())  # no public way before Python 3.14
    for process in processes:
        process.terminate()
    left: dict[Any, Any] = {process.sentinel: process for process in processes}
    deadline = time.monotonic() + TERMINATE_SECONDS
    while left and (remaining := deadline - time.monotonic()) > 0:
        for sentinel in wait_for_sentinels(list(left), timeout=remaining):
            left.pop(sentinel)
    for stuck in left.values():
        log.warning("worker %s did not stop within %.0f s; killing it", stuck.pid, TERMINATE_SECONDS)
        stuck.kill()
    pool.shutdown(wait=True, cancel_futures=True)  # the pool's thread reaps the workers


def _local_results(
    todo: list[RunSpec], checkpoints: Path, workers: int, stop: Callable[[], bool]
) -> Generator[Outcome, None, None]:
    """Process pool, one torch thread per worker (spawned: no state shared with the driver).

    Once ``stop()`` is true (or the consumer stops iterating) the queued runs are cancelled and
    the workers terminated; then the runs that had finished meanwhile are still yielded."""
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=context, initializer=_init_worker, initargs=(os.getpid(),)
    )
    futures: dict[Future[dict[str, Any]], RunSpec] = {}
    pending: set[Future[dict[str, Any]]] = set()
    stopped = True  # until the loop ends with every run yielded
    try:
        if not stop():
            with _sigint_blocked():  # the workers start here: see _sigint_blocked
                futures = {pool.submit(execute, spec, checkpoints / spec.key): spec for spec in todo}
        pending = set(futures)
        shown = time.monotonic()
        while pending and not stop():
            done, pending = wait(pending, timeout=POLL_SECONDS, return_when=FIRST_COMPLETED)
            if stop():
                pending |= done  # written below, once the workers are stopped
                break
            for future in done:
                yield futures[future], _outcome(future)
            if not done and time.monotonic() - shown >= PROGRESS_SECONDS:
                shown = time.monotonic()
                yield None
        stopped = bool(pending) or stop()
    finally:
        if stopped:
            _stop_pool(pool)
        else:
            pool.shutdown(wait=True)
    for future, spec in futures.items():  # in submission order
        if future in pending and future.done() and not future.cancelled() and future.exception() is None:
            yield spec, future.result()


def _ray_results(
    todo: list[RunSpec], checkpoints: Path, workers: int, address: str | None, stop: _StopSignals
) -> Generator[Outcome, None, None]:
    """Ray tasks of one CPU each, on a local Ray instance (``workers`` CPUs) or the cluster at ``address``.

    Once ``stop()`` is true (or the consumer stops iterating) the remaining tasks are cancelled
    (``force``: a running task's worker is killed, its checkpoint stays); the runs that had
    finished are still yielded."""
    try:
        import ray
    except ImportError:
        raise ModbenchError("the ray backend needs Ray: pip install 'modbench[ray]'") from None
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"address": address} if address else {"num_cpus": workers}
        ray.init(include_dashboard=False, log_to_driver=False, **kwargs)
        stop.reclaim()
    pending: dict[Any, RunSpec] = {}

    def cancel(refs: list[Any]) -> None:
        for ref in refs:
            try:
                ray.cancel(ref, force=True)
            except Exception as error:  # noqa: BLE001 - a task that ended meanwhile
                log.debug("could not cancel a Ray task: %s", error)

    def result(ref: Any) -> dict[str, Any]:
        try:
            return dict(ray.get(ref))
        except Exception as error:  # noqa: BLE001 - a task that died: the run failed, the matrix goes on
            return _failure(error)

    try:
        remote = ray.remote(num_cpus=1)(_execute_on_ray)
        if not stop():
            pending = {remote.remote(spec, checkpoints / spec.key): spec for spec in todo}
        shown = time.monotonic()
        while pending and not stop():
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_SECONDS)
            if stop():
                break
            for ref in ready:
                yield pending.pop(ref), result(ref)
            if not ready and time.monotonic() - shown >= PROGRESS_SECONDS:
                shown = time.monotonic()
                yield None
        if pending:  # stopped: cancel what is not done, then hand over what is
            ready, rest = ray.wait(list(pending), num_returns=len(pending), timeout=0)
            cancel(rest)
            for ref in rest:
                pending.pop(ref)
            for ref in ready:
                yield pending.pop(ref), result(ref)
    finally:
        cancel(list(pending))  # the consumer stopped iterating (an error while writing, say)
        if started:
            ray.shutdown()


BACKENDS = ("local", "ray")


def run_matrix(
    matrix: Matrix,
    results: Path,
    workers: int,
    on_finish: Callable[[RunSpec, bool], None] | None = None,
    backend: str = "local",
    address: str | None = None,
    on_progress: Callable[[dict[str, int]], None] | None = None,
    on_start: Callable[[], None] | None = None,
) -> MatrixReport:
    """Run the unfinished runs of ``matrix``; ``on_progress`` gets, every few seconds, the last
    checkpointed epoch of each run in progress (read from its checkpoint: no messages needed).

    Holds the results folder's lock throughout (``ModbenchError`` if another process holds it:
    then nothing is written and ``on_start`` is not called; it is called once the lock is held).
    On SIGINT or SIGTERM (see the module docstring) it writes the runs that had finished, stops
    the rest and raises ``MatrixInterrupted``."""
    if backend not in BACKENDS:
        raise ModbenchError(f"unknown backend {backend!r}; choose one of: {', '.join(BACKENDS)}")
    with locked_results(results), _StopSignals().installed() as stop:
        if on_start is not None:
            on_start()
        report = _run_locked(matrix, results, workers, on_finish, backend, address, on_progress, stop)
        if stop.signum is not None:
            raise MatrixInterrupted(stop.signum, report, _resumable(matrix, results, report))
        return report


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
    stop: _StopSignals,
) -> MatrixReport:
    """``run_matrix``'s work, with the folder locked; returns early (what is written is written)
    once ``stop()`` is true."""
    from modbench.learn.checkpoint import POLICY, checkpoint_epoch  # torch-heavy: imported when a matrix runs

    specs = matrix.runs()
    report = MatrixReport(total=len(specs))
    manifest = matrix.manifest()
    if read_json(results / MATRIX_FILE) != manifest:  # rewritten only when the matrix changed
        write_json(results / MATRIX_FILE, manifest)
    todo = pending_runs(matrix, results, report)
    if not todo:
        return report
    checkpoints = results / CHECKPOINTS
    if backend == "local":
        outcomes = _local_results(todo, checkpoints, workers, stop)
    else:
        outcomes = _ray_results(todo, checkpoints, workers, address, stop)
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
