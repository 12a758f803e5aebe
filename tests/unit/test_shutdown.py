"""Interrupting a matrix: SIGINT and SIGTERM stop it at once, keep what finished, leave no worker
behind and print one line; the same command then finishes it with the uninterrupted curves."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from modbench.experiments.lock import LOCK_FILE
from modbench.experiments.matrix import load_matrix
from modbench.experiments.runner import CHECKPOINTS, run_matrix
from modbench.experiments.store import DONE_FILE, load_results

pytestmark = pytest.mark.slow

MATRIX = """name = "shutdown"
scenarios = ["toy-push"]
arms = ["mddpg-from-reach", "ddpg_her-scratch"]
seeds = [0, 1]
[budget]
epochs = 6
cycles = 3
updates_per_cycle = 10
test_episodes = 5
"""
RUNS = 4
MESSAGE = re.compile(
    r"modbench: interrupted: (\d+) of (\d+) runs finished; run the same command again to resume "
    r"\((\d+) runs? resumes? from (?:its|their) checkpoints?\)"
)


def _interruptible() -> None:
    """In the child: SIGINT at its default, as in a terminal. A test run from a background job
    (``cmd &`` in a script, as CI may do) inherits SIGINT ignored, and Python keeps it ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _curves(root: Path) -> dict[str, list[dict[str, object]]]:
    frame = load_results(root).drop(columns=["wall_s"])
    return {run: group.drop(columns=["run"]).to_dict("records") for run, group in frame.groupby("run")}


@pytest.fixture(scope="module")
def matrix_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("matrix") / "shutdown.toml"
    path.write_text(MATRIX)
    return path


@pytest.fixture(scope="module")
def reference(
    matrix_file: Path, tmp_path_factory: pytest.TempPathFactory
) -> dict[str, list[dict[str, object]]]:
    root = tmp_path_factory.mktemp("reference")
    report = run_matrix(load_matrix(str(matrix_file)), root, workers=2)
    assert len(report.finished) == RUNS and not report.failed
    return _curves(root)


def _processes(field: int, value: int) -> set[int]:
    """The processes whose /proc stat ``field`` (after the name: 1 the parent, 3 the process group)
    is ``value`` (read from /proc: no psutil needed)."""
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[field]) == value:
            found.add(int(stat.parent.name))
    return found


def _children(pid: int) -> set[int]:
    return _processes(1, pid)


def _group(pgid: int) -> set[int]:
    return _processes(3, pgid)


def _run_command(matrix_file: Path, results: Path, *extra: str) -> list[str]:
    """``modbench run`` of the test matrix into ``results`` with two workers."""
    run = ["run", str(matrix_file), "--results", str(results), "--workers", "2", *extra]
    return [sys.executable, "-m", "modbench", *run]


def _start(command: list[str]) -> subprocess.Popen[str]:
    """``command`` in a session of its own, as from a terminal (SIGINT at its default)."""
    return subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        preexec_fn=_interruptible,
    )  # fmt: skip


def _wait_until(process: subprocess.Popen[str], ready: Callable[[], bool]) -> None:
    """Poll ``ready`` while ``process`` runs (at most 300 s); fail if it ended first."""
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and process.poll() is None and not ready():
        time.sleep(0.02)
    assert process.poll() is None, "the matrix ended before it could be interrupted"


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"  # a zombie has exited; only its parent's wait is missing


@pytest.mark.parametrize(
    ("signum", "whole_group", "code"),
    [
        (signal.SIGINT, True, 130),  # Ctrl-C in a terminal: the driver and its workers get it
        (signal.SIGTERM, False, 143),  # kill PID: the driver alone gets it
    ],
    ids=["sigint-to-the-group", "sigterm-to-the-driver"],
)
def test_a_signal_stops_the_matrix_at_once_and_a_rerun_finishes_it(
    matrix_file, reference, tmp_path, signum, whole_group, code
):
    results = tmp_path / "results"
    command = _run_command(matrix_file, results)
    process = _start(command)
    children: set[int] = set()
    try:

        def one_written_one_part_way() -> bool:
            done = {p.parent.name for p in results.glob(f"*/{DONE_FILE}")}
            return bool(done) and any(
                p.parent.name not in done for p in results.glob(f"{CHECKPOINTS}/*/state.json")
            )

        _wait_until(process, one_written_one_part_way)
        children = _children(process.pid)
        assert len(children) >= 2  # the two workers (and multiprocessing's resource tracker)
        sent = time.monotonic()
        if whole_group:
            os.killpg(process.pid, signum)
        else:
            os.kill(process.pid, signum)
        out, err = process.communicate(timeout=120)
        elapsed = time.monotonic() - sent
    finally:  # whatever happened, nothing of this matrix outlives the test
        if process.poll() is None or any(_alive(pid) for pid in children):  # the group is still ours
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)  # its own session: the driver and its workers
        process.wait()

    assert process.returncode == code, err
    assert elapsed < 10, f"took {elapsed:.1f} s to stop"
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    lines = [line for line in re.split(r"[\r\n]", err) if line.startswith("modbench:")]
    assert len(lines) == 1 and MESSAGE.fullmatch(lines[0]), err
    match = MESSAGE.fullmatch(lines[0])
    assert match is not None
    finished, total, resumable = (int(g) for g in match.groups())
    deadline = time.monotonic() + 10
    while any(_alive(pid) for pid in children) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [pid for pid in children if _alive(pid)], "worker processes outlived the driver"

    runs = [p for p in results.iterdir() if p.is_dir() and not p.name.startswith(".")]
    done = {p.name for p in runs if (p / DONE_FILE).exists()}
    assert total == RUNS and finished == len(done) and 1 <= finished < RUNS  # it did not train everything
    assert all(not (p / "curve.csv").exists() for p in runs if p.name not in done)  # no half-done run
    checkpoints = {p.parent.name for p in results.glob(f"{CHECKPOINTS}/*/state.json")} - done
    assert resumable == len(checkpoints) >= 1
    assert not (results / LOCK_FILE).exists()

    again = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert f"{RUNS - finished} run(s) finished, {finished} already done (skipped), 0 failed" in again.stdout
    resumed = {
        p.name
        for p in results.iterdir()
        if p.name not in done and (p / "config.json").exists()
        and json.loads((p / "config.json").read_text())["resumed_from_epoch"] is not None
    }  # fmt: skip
    assert resumed == checkpoints  # every interrupted run went on from its checkpoint
    assert _curves(results) == reference  # and ended with the uninterrupted curve


def test_sigkill_of_the_driver_ends_its_workers_and_a_rerun_finishes_the_matrix(
    matrix_file, reference, tmp_path
):
    """A driver killed outright (SIGKILL: no handler runs) takes its workers with it; the rerun
    resumes from the checkpoints they left and ends with the uninterrupted curves."""
    results = tmp_path / "results"
    command = _run_command(matrix_file, results)
    process = _start(command)
    children: set[int] = set()
    try:
        _wait_until(process, lambda: len(list(results.glob(f"{CHECKPOINTS}/*/state.json"))) >= 2)
        children = _children(process.pid)
        assert len(children) >= 2
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=30)
        deadline = time.monotonic() + 10
        while any(_alive(pid) for pid in children) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [pid for pid in children if _alive(pid)], "worker processes outlived the killed driver"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    again = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert _curves(results) == reference


def test_sigterm_stops_a_matrix_on_the_ray_backend_too(matrix_file, tmp_path, ray_alone):
    results = tmp_path / "results"
    command = _run_command(matrix_file, results, "--backend", "ray")
    process = _start(command)
    members: set[int] = set()
    try:
        _wait_until(process, lambda: any(results.glob(f"{CHECKPOINTS}/*/state.json")))
        members = _group(process.pid) - {process.pid}  # Ray's processes and its workers
        os.kill(process.pid, signal.SIGTERM)
        out, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None or any(_alive(pid) for pid in members):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    assert process.returncode == 143, err
    assert "Traceback" not in err and "SIGTERM received" not in err, err  # not Ray's own handler
    assert len([line for line in re.split(r"[\r\n]", err) if MESSAGE.fullmatch(line)]) == 1, err
    deadline = time.monotonic() + 15
    while any(_alive(pid) for pid in members) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [pid for pid in members if _alive(pid)], "Ray processes outlived the driver"
    runs = [p for p in results.iterdir() if p.is_dir() and not p.name.startswith(".")]
    assert all((p / "DONE").exists() or not (p / "curve.csv").exists() for p in runs)
    assert not (results / LOCK_FILE).exists()
