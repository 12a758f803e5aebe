"""The worker side of the runner: training one run (``execute``, ``train_run``), the process pool and
Ray backends that yield finished runs to the driver, and the stop signals they obey
(``modbench.experiments.runner`` has the whole protocol).
"""

from __future__ import annotations

import io
import json
import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Generator, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from multiprocessing.connection import wait as wait_for_sentinels
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

from modbench.core.errors import ModbenchError
from modbench.experiments.matrix import RunSpec

if TYPE_CHECKING:
    from modbench.learn.agents import OnEpoch

log = logging.getLogger(__name__)

#: How often (at least) the backends yield to the driver, so that it can show progress.
PROGRESS_SECONDS = 2.0
#: How often the driver looks for a stop signal while it waits for runs to finish.
POLL_SECONDS = 0.1
#: How long terminated workers get to exit before they are killed.
TERMINATE_SECONDS = 10.0
#: The signals that stop a matrix gracefully.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopSignals:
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
    def installed(self) -> Iterator[StopSignals]:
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


def setup_worker() -> None:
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
    setup_worker()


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


def execute(
    spec: RunSpec, checkpoint: Path | None = None, aside: Path | None = None, tensorboard: Path | None = None
) -> dict[str, Any]:
    """Train one run (in a worker), resuming from ``checkpoint`` if one is there (``aside``: the
    folder whose ``.corrupt/`` takes a checkpoint that does not match the run, see
    ``train_run``); returns what the driver writes, or the error. With ``tensorboard`` (a folder),
    each evaluation's scalars are written there as the run trains (``epoch_scalars``)."""
    from modbench.experiments.tensorboard import epoch_scalars

    log_text = io.StringIO()
    try:
        with epoch_scalars(tensorboard) as on_epoch:
            return train_run(spec, checkpoint, log_text, on_epoch, aside=aside)
    except Exception as error:  # noqa: BLE001 - a failed run is recorded, the matrix goes on
        return {
            "error": f"{type(error).__name__}: {error}\n\n{traceback.format_exc()}",
            "log": log_text.getvalue(),
        }


def run_identity(spec: RunSpec) -> dict[str, Any]:
    """What a checkpoint records of the run it belongs to, and is compared with before it is
    resumed (``modbench.learn.checkpoint.claim_checkpoint``): the run's key and config (as JSON)."""
    return {"key": spec.key, "config": json.loads(json.dumps(spec.config()))}


def set_checkpoint_aside(checkpoint: Path, aside: Path) -> list[Path]:
    """Move a checkpoint that does not match its run, with its ``.old`` and ``.tmp`` leftovers,
    into ``aside/.corrupt/`` (never deleted); returns where they went."""
    from modbench.experiments.store import move_aside
    from modbench.learn.checkpoint import checkpoint_paths

    return [move_aside(path, aside) for path in checkpoint_paths(checkpoint)]


def train_run(
    spec: RunSpec,
    checkpoint: Path | None,
    log_text: io.StringIO,
    on_epoch: OnEpoch | None = None,
    aside: Path | None = None,
) -> dict[str, Any]:
    """Train ``spec`` (its log into ``log_text``); what the driver writes of a finished run.

    With a ``checkpoint`` folder, the run resumes from the checkpoint there if it is one of this
    run (``checkpoint_problem`` with ``run_identity``) and its learners take it
    (``load_checkpoint``); any other checkpoint is moved into ``aside/.corrupt/`` (default: the
    checkpoint's parent folder) with a warning, and the run starts from epoch 0 (``reset_checkpoint``
    in the result says why; None when nothing was set aside)."""
    from modbench.core.provenance import provenance
    from modbench.learn.agents import make_agent
    from modbench.learn.checkpoint import (
        CheckpointMismatch,
        checkpoint_epoch,
        checkpoint_problem,
        claim_checkpoint,
    )

    handler = logging.StreamHandler(log_text)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    level = root.level
    root.addHandler(handler)
    root.setLevel(logging.INFO)
    logging.captureWarnings(True)
    identity = run_identity(spec)
    reset: str | None = None

    def set_aside(problem: str) -> None:
        assert checkpoint is not None
        moved = set_checkpoint_aside(checkpoint, aside if aside is not None else checkpoint.parent)
        log.warning("%s; moved to %s: the run starts again from epoch 0", problem, ", ".join(map(str, moved)))
        claim_checkpoint(checkpoint, identity)

    try:
        log.info("run %s: agent %s on %s, seed %d", spec.key, spec.agent, spec.task, spec.seed)
        spec.refuse_changed_files()  # the content its key records, or nothing
        spec.load_plugins()  # a spawned worker imports the plugins the run's agent and task come from
        agent = make_agent(spec.agent, **spec.run_settings)
        resumed = None
        if checkpoint is not None:
            reset = checkpoint_problem(checkpoint, identity)
            if reset is not None:
                set_aside(reset)
            claim_checkpoint(checkpoint, identity)
            resumed = checkpoint_epoch(checkpoint)
        if resumed is not None:  # this log holds this attempt only; config.json records the epoch too
            log.info("resuming from its checkpoint after epoch %d", resumed)
        try:
            curve = agent.train(spec.task, spec.budget, spec.seed, on_epoch=on_epoch, checkpoint=checkpoint)
        except CheckpointMismatch as error:  # its learners refused it, maybe after taking part of it
            reset, resumed = str(error), None
            set_aside(reset)
            agent = make_agent(spec.agent, **spec.run_settings)  # nothing of the refused one kept
            curve = agent.train(spec.task, spec.budget, spec.seed, on_epoch=on_epoch, checkpoint=checkpoint)
        log.info("finished: %d evaluations, last test success %.2f", len(curve), curve[-1].success_rate)
        return {
            "log": log_text.getvalue(),
            "resumed_from_epoch": resumed,
            "reset_checkpoint": reset,
            "rows": [p.row() for p in curve],
            "run_info": agent.run_info(),
            "resolved_settings": agent.settings(),
            "provenance": {**provenance(), **_plugin_provenance(spec)},
        }
    finally:
        root.removeHandler(handler)
        root.setLevel(level)


def _plugin_provenance(spec: RunSpec) -> dict[str, Any]:
    """What ``provenance.json`` records of the run's plugins (none: nothing): each one's name as
    written, where it was loaded from and the sha256 of its content."""
    if not spec.plugins:
        return {}
    recorded = {n: {"where": spec.plugin_paths[n], "sha256": d} for n, d in sorted(spec.plugins.items())}
    return {"plugins": recorded}


def execute_on_ray(
    spec: RunSpec, checkpoint: Path, aside: Path | None = None, tensorboard: Path | None = None
) -> dict[str, Any]:
    setup_worker()  # Ray's workers keep Ray's signal handling
    return execute(spec, checkpoint, aside, tensorboard)


def tensorboard_folder(checkpoints: Path, spec: RunSpec, tensorboard: bool) -> Path | None:
    """Where a matrix run's TensorBoard scalars go (``--tensorboard``): ``RUN/tensorboard/`` in the
    results folder (the parent of ``checkpoints``); None without ``tensorboard``."""
    from modbench.experiments.tensorboard import TENSORBOARD_DIR

    return checkpoints.parent / spec.key / TENSORBOARD_DIR if tensorboard else None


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


def local_results(
    todo: list[RunSpec], checkpoints: Path, workers: int, stop: Callable[[], bool], tensorboard: bool = False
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
                futures = {
                    pool.submit(
                        execute,
                        spec,
                        checkpoints / spec.key,
                        checkpoints.parent,
                        tensorboard_folder(checkpoints, spec, tensorboard),
                    ): spec
                    for spec in todo
                }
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


def ray_results(
    todo: list[RunSpec],
    checkpoints: Path,
    workers: int,
    address: str | None,
    stop: StopSignals,
    tensorboard: bool = False,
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
        remote = ray.remote(num_cpus=1)(execute_on_ray)
        if not stop():
            pending = {
                remote.remote(
                    spec,
                    checkpoints / spec.key,
                    checkpoints.parent,
                    tensorboard_folder(checkpoints, spec, tensorboard),
                ): spec
                for spec in todo
            }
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
