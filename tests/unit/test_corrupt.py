"""Corrupted results: reported with what is wrong, moved aside (never deleted) and redone."""

import json
import math
import subprocess
import sys

import pytest

from modbench.analysis.results import load_result_set
from modbench.experiments.matrix import load_matrix
from modbench.experiments.runner import CHECKPOINTS, run_matrix
from modbench.experiments.store import CORRUPT_DIR, check_curve, read_curve

ROW = {
    "epoch": 0.0,
    "env_steps": 0.0,
    "updates": 0.0,
    "wall_s": 0.1,
    "success_rate": 0.0,
    "mean_return": -50.0,
}


@pytest.mark.parametrize(
    ("rows", "message"),
    [
        ([], "no rows"),
        ([{k: v for k, v in ROW.items() if k != "env_steps"}], "lacks the column(s) ['env_steps']"),
        ([{**ROW, "mean_return": None}], "different number of fields"),
        ([{**ROW, "success_rate": math.nan}], "success_rate = nan is not a finite number"),
        ([{**ROW, "success_rate": math.inf}], "is not a finite number"),
        ([{**ROW, "success/push": 7.5}], "success/push = 7.5 is not a rate in [0, 1]"),
        ([{**ROW, "success_rate": "high"}], "success_rate = 'high' is not a finite number"),
        ([ROW, {**ROW, "epoch": 2.0}], "row 2: epoch 2, expected 1"),
        ([{**ROW, "env_steps": 100.0}, {**ROW, "epoch": 1.0}], "env_steps go down"),
    ],
)
def test_a_malformed_curve_is_named_for_what_is_wrong(rows, message):
    assert message in check_curve(rows)
    assert check_curve([ROW, {**ROW, "epoch": 1.0, "env_steps": 100.0}]) is None


def test_short_rows_and_impossible_rates_in_curve_csv_are_refused(tmp_path):
    (tmp_path / "curve.csv").write_text(
        "epoch,env_steps,updates,wall_s,success_rate,mean_return\n0,0,0,1,7.5,-50\n"
    )
    with pytest.raises(ValueError, match="not a rate"):
        read_curve(tmp_path)
    (tmp_path / "curve.csv").write_text("epoch,env_steps,updates,wall_s,success_rate,mean_return\n0,0,0\n")
    with pytest.raises(ValueError, match="different number of fields"):
        read_curve(tmp_path)


SMALL = (
    'scenarios = ["toy-push"]\narms = ["ddpg_her-scratch"]\nseeds = [0, 1]\n'
    "[budget]\nepochs = 1\ncycles = 1\nupdates_per_cycle = 2\ntest_episodes = 2\n"
)


def test_corrupted_runs_and_checkpoints_are_moved_aside_and_redone(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(SMALL)
    matrix = load_matrix(str(path))
    results = tmp_path / "results"
    run_matrix(matrix, results, workers=1)
    first, second = (r.key for r in matrix.runs())
    with open(results / first / "curve.csv", "a") as handle:
        handle.write("2,1\n")  # a short row: the report names it, never crashes
    (results / second / "config.json").write_text("[1, 2]")  # valid JSON of the wrong type
    reasons = {m.key: m.reason for m in load_result_set(results).missing}
    assert "different number of fields" in reasons[first] and "not a JSON object" in reasons[second]
    redo = run_matrix(matrix, results, workers=1)
    assert sorted(redo.redone_corrupt) == sorted([first, second]) and len(redo.finished) == 2
    assert {p.name for p in (results / CORRUPT_DIR).iterdir()} == {f"{first}.1", f"{second}.1"}
    assert (results / CORRUPT_DIR / f"{first}.1" / "curve.csv").read_text().endswith("2,1\n")
    assert not load_result_set(results).missing


def test_a_garbage_checkpoint_is_moved_aside_and_its_run_starts_again(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(SMALL.replace("seeds = [0, 1]", "seeds = [0]"))
    matrix = load_matrix(str(path))
    results = tmp_path / "results"
    (key,) = (r.key for r in matrix.runs())
    garbage = results / CHECKPOINTS / key
    garbage.mkdir(parents=True)
    (garbage / "state.json").write_text("this is not a checkpoint")
    report = run_matrix(matrix, results, workers=1)
    assert report.reset_checkpoints == [key] and report.finished == [key] and not report.failed
    assert (results / CORRUPT_DIR / f"{key}.1" / "state.json").read_text() == "this is not a checkpoint"


@pytest.mark.parametrize(
    "manifest",
    [{"runs": [{"key": "../../etc", "scenario": "s", "arm": "a", "seed": 0}]},
     {"runs": [{"key": "k", "scenario": "s", "arm": "a", "seed": "0"}]},
     {"runs": [], "scenarios": [{"name": "s", "target": "t", "arms": "ab"}]},
     {"runs": "everything"}],
)  # fmt: skip
def test_report_refuses_a_manifest_of_the_wrong_shape_in_one_line(tmp_path, manifest):
    (tmp_path / "matrix.json").write_text(json.dumps(manifest))
    result = subprocess.run([sys.executable, "-m", "modbench", "report", str(tmp_path)], capture_output=True,
                            text=True, timeout=120)  # fmt: skip
    assert result.returncode == 2 and "not a matrix manifest" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_fidelity_names_a_short_row_curve_in_one_line(tmp_path):
    run = tmp_path / "ddpg_her-seed0"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"task": "t", "agent": "ddpg_her", "seed": 0, "budget": {}}))
    (run / "curve.csv").write_text("epoch,env_steps,updates,wall_s,success_rate,mean_return\n0,0\n")
    (run / "DONE").write_text("done\n")
    command = [sys.executable, "-m", "modbench", "fidelity", str(tmp_path)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert (
        result.returncode == 2 and "not a readable run" in result.stderr and "Traceback" not in result.stderr
    )


def test_a_failed_runs_error_file_that_is_a_fifo_or_not_utf8_is_named_not_waited_on(tmp_path):
    """The report lists a failed run by the first line of its error.txt: a FIFO there is refused
    without being opened (opening it would wait for a writer), bytes that are not UTF-8 are shown
    replaced; a run without one has not failed."""
    import os

    from modbench.experiments.store import ERROR_FILE, failure_of

    fifo, garbled, fine = (tmp_path / name for name in ("fifo", "garbled", "fine"))
    for run in (fifo, garbled, fine):
        run.mkdir()
    os.mkfifo(fifo / ERROR_FILE)
    assert "cannot be read" in failure_of(fifo) and "not a regular file" in failure_of(fifo)
    (garbled / ERROR_FILE).write_bytes(b"RuntimeError: \xff\xfe broke\nTraceback ...\n")
    assert failure_of(garbled) == "RuntimeError: \ufffd\ufffd broke"
    assert failure_of(fine) is None
