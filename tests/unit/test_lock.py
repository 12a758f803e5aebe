"""One writer per results folder: a second runner is refused with one line, a stale lock is taken
over, the lock goes with its holder, and a finished run is never turned into a failed one."""

from __future__ import annotations

import json
import logging
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from modbench.core.errors import ModbenchError
from modbench.experiments.lock import LOCK_FILE, locked_results
from modbench.experiments.matrix import load_matrix
from modbench.experiments.runner import run_matrix
from modbench.experiments.store import (
    CONFIG_FILE,
    DONE_FILE,
    ERROR_FILE,
    MATRIX_FILE,
    write_failed_run,
    write_finished_run,
)

TINY = """name = "tiny"
scenarios = ["toy-push"]
arms = ["ddpg_her-scratch"]
seeds = [0]
[budget]
epochs = 1
cycles = 1
updates_per_cycle = 2
test_episodes = 1
"""
HOLD = """import sys
from pathlib import Path
from modbench.experiments.lock import locked_results
with locked_results(Path(sys.argv[1])):
    print("locked", flush=True)
    sys.stdin.read()
"""


def _matrix(tmp_path: Path) -> str:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return str(path)


def _dead_pid() -> int:
    process = subprocess.Popen(["true"])
    process.wait()
    return process.pid


def test_modbench_run_on_a_locked_folder_is_refused_with_one_line(tmp_path):
    results = tmp_path / "results"
    command = [sys.executable, "-m", "modbench", "run", _matrix(tmp_path), "--results", str(results)]
    with locked_results(results) as lock:
        record = json.loads(lock.read_text())
        assert (record["pid"], record["host"]) == (os.getpid(), socket.gethostname())
        refused = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert refused.returncode == 2
    assert refused.stderr.strip().splitlines() == [
        f"modbench: error: {results} is in use by {record['command']} (pid {os.getpid()} on host "
        f"{socket.gethostname()}, since {record['since']}); wait for it or stop it"
    ]
    assert list(results.iterdir()) == []  # nothing written; the lock went with the block


def test_run_matrix_is_refused_while_another_process_holds_the_lock(tmp_path):
    results = tmp_path / "results"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(results)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        with pytest.raises(ModbenchError, match=rf"is in use by python \(pid {holder.pid} on host "):
            run_matrix(load_matrix(_matrix(tmp_path)), results, workers=1)
        assert not (results / MATRIX_FILE).exists()  # refused before writing anything
        holder.communicate("", timeout=60)
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait()
    assert holder.returncode == 0 and not (results / LOCK_FILE).exists()
    with locked_results(results):  # free again
        pass


def test_a_lock_dies_with_its_holder(tmp_path):
    results = tmp_path / "results"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(results)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
    holder.kill()  # no clean-up: the file stays, the system drops the lock
    holder.wait()
    assert (results / LOCK_FILE).exists()
    with locked_results(results) as lock:
        assert json.loads(lock.read_text())["pid"] == os.getpid()


def test_the_lock_is_exclusive_in_one_process_too_and_released_however_the_block_ends(tmp_path):
    with locked_results(tmp_path):
        with pytest.raises(ModbenchError, match="is in use by"), locked_results(tmp_path):
            pass
        assert (tmp_path / LOCK_FILE).exists()  # the refused one did not remove the holder's file
    assert not (tmp_path / LOCK_FILE).exists()
    with pytest.raises(RuntimeError), locked_results(tmp_path):
        raise RuntimeError("boom")
    assert not (tmp_path / LOCK_FILE).exists()


def test_a_stale_lock_of_a_dead_process_is_taken_over_with_a_warning(tmp_path, caplog):
    dead = _dead_pid()
    stale = {"command": "modbench run", "pid": dead, "host": socket.gethostname(), "since": "2024-01-01"}
    (tmp_path / LOCK_FILE).write_text(json.dumps(stale))
    with (
        caplog.at_level(logging.WARNING, logger="modbench.experiments.store"),
        locked_results(tmp_path) as lock,
    ):
        assert json.loads(lock.read_text())["pid"] == os.getpid()
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "stale lock" in warnings[0] and f"pid {dead} " in warnings[0]
    assert not (tmp_path / LOCK_FILE).exists()


def test_modbench_run_takes_over_a_stale_lock_with_one_warning_line(tmp_path):
    results = tmp_path / "results"
    results.mkdir()
    dead = _dead_pid()
    stale = {"command": "modbench run", "pid": dead, "host": socket.gethostname(), "since": "2024-01-01"}
    (results / LOCK_FILE).write_text(json.dumps(stale))
    command = [sys.executable, "-m", "modbench", "run", _matrix(tmp_path), "--results", str(results)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    warnings = [line for line in result.stderr.splitlines() if "stale lock" in line]
    assert len(warnings) == 1 and f"pid {dead} " in warnings[0] and "Traceback" not in result.stderr
    assert "1 run(s) finished" in result.stdout and not (results / LOCK_FILE).exists()


def test_a_failure_never_turns_a_finished_run_into_a_failed_one(tmp_path):
    run = tmp_path / "run"
    config = {"seed": 0, "budget": {"epochs": 0}}
    row = {"epoch": 0, "env_steps": 0, "updates": 0, "wall_s": 1.0, "success_rate": 0.5, "mean_return": -10.0}
    write_finished_run(run, config, {}, [row], {})
    assert write_failed_run(run, {"seed": 0, "attempt": 2}, "RuntimeError: collided\n") is False
    assert (run / DONE_FILE).exists() and not (run / ERROR_FILE).exists()
    assert json.loads((run / CONFIG_FILE).read_text()) == config
    (run / "curve.csv").write_text("epoch\nnot a number\n")  # corrupted: the runner redoes it
    assert write_failed_run(run, {"seed": 0}, "RuntimeError: the redo failed\n") is True
    assert not (run / DONE_FILE).exists() and (run / ERROR_FILE).exists()
