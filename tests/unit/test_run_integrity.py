"""A run is never stale, doubled or silently wrong: checkpoints are checked against the run they
resume (its key, its budget, their curve, their learners), finished runs against their budget and
key, ``train --out`` never resumes or replaces another configuration nor writes into a results
folder another command holds, and nothing that is not a regular file is ever opened.

The runs are toy runs (``modbench/ToyPush-v0``, ``modbench/ToyReach-v0``) of a few cycles."""

from __future__ import annotations

import dataclasses
import io
import json
import logging
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from modbench.analysis.results import load_result_set
from modbench.core.budget import Budget
from modbench.core.errors import ModbenchError
from modbench.experiments.lock import LOCK_FILE, locked_results
from modbench.experiments.matrix import load_matrix, train_spec
from modbench.experiments.runner import CHECKPOINTS, MatrixReport, pending_runs, run_matrix, run_one
from modbench.experiments.store import (
    CONFIG_FILE,
    CORRUPT_DIR,
    CURVE_FILE,
    DONE_FILE,
    ERROR_FILE,
    CorruptRunError,
    load_results,
    read_run,
)
from modbench.experiments.workers import train_run

META = "state.json"  # modbench.learn.checkpoint.META
IDENTITY = "run.json"  # what a checkpoint records of its run (absent in checkpoints made before it)
SEEDS = 8
MATRIX = f"""name = "integrity"
scenarios = ["toy-push"]
arms = ["ddpg_her-scratch"]
seeds = {list(range(SEEDS))}
[settings]
hidden = [16, 16]
batch_size = 32
buffer_size = 5000
[budget]
epochs = 3
cycles = 1
updates_per_cycle = 2
test_episodes = 1
"""


def _rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in row.items() if k != "wall_s"} for row in rows]


class _Stop(Exception):
    """Raised from a run's ``on_epoch`` to end it as a kill would: its checkpoint stays."""


def _checkpoint_after(spec, directory: Path, epoch: int) -> None:
    """Train ``spec`` into the checkpoint folder ``directory`` and stop it after ``epoch``."""

    def stop(point) -> None:  # called before the epoch's checkpoint is written
        if point.epoch > epoch:
            raise _Stop

    with pytest.raises(_Stop):
        train_run(spec, directory, io.StringIO(), on_epoch=stop)


def _edit_meta(directory: Path, edit) -> None:
    meta = json.loads((directory / META).read_text())
    edit(meta)
    (directory / META).write_text(json.dumps(meta))


@pytest.fixture(scope="module")
def matrix_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("matrix") / "integrity.toml"
    path.write_text(MATRIX)
    return path


@pytest.fixture(scope="module")
def reference(matrix_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The matrix run once without interruption."""
    root = tmp_path_factory.mktemp("reference")
    report = run_matrix(load_matrix(str(matrix_file)), root, workers=1)
    assert len(report.finished) == SEEDS and not report.failed, report.failed
    return root


def _same_curves(results: Path, reference: Path, keys: list[str]) -> None:
    for key in keys:
        assert _rows(read_run(results / key).rows) == _rows(read_run(reference / key).rows), key


# --- 1. checkpoints are checked by their contents, not by their header alone ---------------------


def _no_learners(directory: Path) -> None:
    _edit_meta(directory, lambda meta: meta.update(learners=[]))


def _garbage_rng(directory: Path) -> None:
    def edit(meta: dict[str, Any]) -> None:
        meta["learners"][0]["rng"] = {"bit_generator": "PCG64", "state": "garbage"}

    _edit_meta(directory, edit)


def _nan_in_curve(directory: Path) -> None:
    _edit_meta(directory, lambda meta: meta["curve"][1].update(success_rate=math.nan))


def _wrong_type_in_curve(directory: Path) -> None:
    _edit_meta(directory, lambda meta: meta["curve"][0].update(env_steps="none yet"))


def _epoch_beyond_budget(directory: Path) -> None:
    _edit_meta(directory, lambda meta: meta["counters"].update(epoch=99))


def _a_file(directory: Path) -> None:
    shutil.rmtree(directory)
    directory.write_text("a file where the checkpoint folder should be")


#: mutation of a sound checkpoint after epoch 1 -> what it stands for
CHECKPOINT_DEFECTS = {
    "no learners": _no_learners,
    "garbage RNG state": _garbage_rng,
    "NaN in its curve": _nan_in_curve,
    "a string in its curve": _wrong_type_in_curve,
    "epoch 99 of a 3-epoch run": _epoch_beyond_budget,
    "a file instead of a folder": _a_file,
}


@pytest.fixture(scope="module")
def sound_checkpoints(matrix_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Seed 0's checkpoint after epoch 1, seed 99's (another run of the same arm), and seed 0's of
    another network size without a record of its run (as checkpoints made before that record)."""
    root = tmp_path_factory.mktemp("sound")
    spec = load_matrix(str(matrix_file)).runs()[0]
    _checkpoint_after(spec, root / "seed0", 1)
    _checkpoint_after(dataclasses.replace(spec, seed=99), root / "seed99", 1)
    other_size = dataclasses.replace(spec, settings={**spec.settings, "hidden": [8]})
    _checkpoint_after(other_size, root / "other-size", 1)
    (root / "other-size" / IDENTITY).unlink(missing_ok=True)
    return root


def _plant(sound: Path, results: Path, key: str, defect: str) -> Path:
    """Put a checkpoint with ``defect`` where the run ``key`` of ``results`` resumes from."""
    target = results / CHECKPOINTS / key
    target.parent.mkdir(parents=True, exist_ok=True)
    source = {"another run's checkpoint": "seed99", "a legacy checkpoint of another size": "other-size"}
    shutil.copytree(sound / source.get(defect, "seed0"), target)
    if defect in CHECKPOINT_DEFECTS:
        CHECKPOINT_DEFECTS[defect](target)
    return target


@pytest.mark.parametrize("defect", [*CHECKPOINT_DEFECTS, "another run's checkpoint"])
def test_a_checkpoint_that_does_not_match_its_run_is_set_aside_before_the_run_starts(
    matrix_file, sound_checkpoints, tmp_path, defect
):
    matrix = load_matrix(str(matrix_file))
    key = matrix.runs()[0].key
    results = tmp_path / "results"
    _plant(sound_checkpoints, results, key, defect)
    report = MatrixReport(total=len(matrix.runs()))
    todo = pending_runs(matrix, results, report)
    assert key in {spec.key for spec in todo}
    assert report.reset_checkpoints == [key], defect
    assert not (results / CHECKPOINTS / key).exists()
    assert (results / CORRUPT_DIR / f"{key}.1").exists()


def test_a_sound_checkpoint_of_its_own_run_is_kept(matrix_file, sound_checkpoints, tmp_path):
    matrix = load_matrix(str(matrix_file))
    key = matrix.runs()[0].key
    results = tmp_path / "results"
    _plant(sound_checkpoints, results, key, "sound")
    report = MatrixReport(total=len(matrix.runs()))
    pending_runs(matrix, results, report)
    assert report.reset_checkpoints == [] and (results / CHECKPOINTS / key / META).exists()


def test_every_mismatched_checkpoint_restarts_its_run_and_ends_with_the_uninterrupted_curve(
    matrix_file, reference, sound_checkpoints, tmp_path
):
    """One matrix whose every run has a checkpoint that does not match it: no run fails, none
    resumes, every curve is the uninterrupted one (a NaN, a wrong DONE or a traceback never)."""
    matrix = load_matrix(str(matrix_file))
    keys = [spec.key for spec in sorted(matrix.runs(), key=lambda s: s.seed)]
    defects = [*CHECKPOINT_DEFECTS, "another run's checkpoint", "a legacy checkpoint of another size"]
    assert len(defects) == SEEDS
    results = tmp_path / "results"
    for key, defect in zip(keys, defects, strict=True):
        _plant(sound_checkpoints, results, key, defect)
    report = run_matrix(matrix, results, workers=1)
    assert not report.failed, report.failed
    assert sorted(report.finished) == sorted(keys)
    assert sorted(report.reset_checkpoints) == sorted(keys)
    for key in keys:
        config = json.loads((results / key / CONFIG_FILE).read_text())
        assert config["resumed_from_epoch"] is None, key
        assert (results / CORRUPT_DIR / f"{key}.1").exists(), key
    _same_curves(results, reference, keys)


# --- the resume guarantee: a resumed run trains only the epochs after its checkpoint ------------


def test_a_run_resumed_after_epoch_k_trains_and_evaluates_only_the_epochs_after_k(
    matrix_file, reference, tmp_path, monkeypatch
):
    """Restoring turned off (a run silently retrained from scratch) would redo epochs 1..k: the
    learner's updates and the evaluations done after the resume are counted."""
    import modbench.learn.training as training
    from modbench.learn.ddpg import DDPGLearner

    spec = load_matrix(str(matrix_file)).runs()[0]
    budget, k = spec.budget, 2
    checkpoint = tmp_path / "results" / CHECKPOINTS / spec.key
    _checkpoint_after(spec, checkpoint, k)
    counted = {"updates": 0, "evaluations": 0}
    update, evaluate = DDPGLearner.update, training.evaluate

    def counting_update(self, *args, **kwargs):
        counted["updates"] += 1
        return update(self, *args, **kwargs)

    def counting_evaluate(*args, **kwargs):
        counted["evaluations"] += 1
        return evaluate(*args, **kwargs)

    monkeypatch.setattr(DDPGLearner, "update", counting_update)
    monkeypatch.setattr(training, "evaluate", counting_evaluate)
    result = train_run(spec, checkpoint, io.StringIO())
    assert result["resumed_from_epoch"] == k
    assert counted["evaluations"] == budget.epochs - k  # epochs k+1..E, not epoch 0..k again
    assert counted["updates"] == (budget.epochs - k) * budget.cycles * budget.updates_per_cycle
    assert [row["epoch"] for row in result["rows"]] == list(range(budget.epochs + 1))
    assert _rows(result["rows"]) == _rows(read_run(reference / spec.key).rows)


# --- 2. finished runs are checked against their budget and their key ------------------------------


def _cut_short(run: Path) -> None:
    lines = (run / CURVE_FILE).read_text().splitlines(keepends=True)
    (run / CURVE_FILE).write_text("".join(lines[:-1]))


def _edit_curve(run: Path, edit) -> None:
    import csv

    with open(run / CURVE_FILE, newline="") as handle:
        rows = list(csv.DictReader(handle))
    rows = edit(rows)
    with open(run / CURVE_FILE, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


def _huge_env_steps(run: Path) -> None:
    _edit_curve(run, lambda rows: [*rows[:-1], {**rows[-1], "env_steps": "1e308"}])


def _doubled_env_steps(run: Path) -> None:
    _edit_curve(run, lambda rows: [{**r, "env_steps": str(2 * float(r["env_steps"]))} for r in rows])


def _no_module_columns(run: Path) -> None:
    _edit_curve(run, lambda rows: [{k: v for k, v in r.items() if "/" not in k} for r in rows])


def _an_extra_epoch(run: Path) -> None:
    def edit(rows: list[dict[str, str]]) -> list[dict[str, str]]:
        last = rows[-1]
        steps = float(last["env_steps"]) + float(rows[1]["env_steps"])
        return [*rows, {**last, "epoch": str(int(last["epoch"]) + 1), "env_steps": str(steps)}]

    _edit_curve(run, edit)


def _another_seed(run: Path) -> None:
    config = json.loads((run / CONFIG_FILE).read_text())
    config["seed"] += 1000
    (run / CONFIG_FILE).write_text(json.dumps(config))


FINISHED_DEFECTS = {
    "cut short": (_cut_short, "epoch"),
    "env steps of 1e308": (_huge_env_steps, "env_steps"),
    "env steps doubled": (_doubled_env_steps, "env_steps"),
    "an epoch beyond the budget": (_an_extra_epoch, "epoch"),
    "a config of another key": (_another_seed, "key"),
}


def _copy_results(reference: Path, into: Path) -> Path:
    shutil.copytree(reference, into, ignore=shutil.ignore_patterns(CHECKPOINTS, LOCK_FILE))
    return into


@pytest.mark.parametrize("defect", FINISHED_DEFECTS)
def test_a_finished_run_that_does_not_match_its_config_is_corrupted(reference, matrix_file, tmp_path, defect):
    mutate, named = FINISHED_DEFECTS[defect]
    key = load_matrix(str(matrix_file)).runs()[0].key
    run = tmp_path / key
    shutil.copytree(reference / key, run)
    read_run(run)  # sound as written
    mutate(run)
    with pytest.raises(CorruptRunError, match=named):
        read_run(run)


def test_a_run_the_stop_rule_did_not_end_is_not_finished_early(reference, matrix_file, tmp_path):
    """A curve shorter than its budget stands only where its stop rule ended it (a train --out
    folder: no run key to check, the budget alone)."""
    key = load_matrix(str(matrix_file)).runs()[0].key
    run = tmp_path / "train-out"
    shutil.copytree(reference / key, run)
    config = json.loads((run / CONFIG_FILE).read_text())
    config["budget"]["stop_at_success"] = 0.99  # never reached by these runs
    (run / CONFIG_FILE).write_text(json.dumps(config))
    read_run(run)  # the full budget: sound
    _cut_short(run)
    with pytest.raises(CorruptRunError, match="stop"):
        read_run(run)


def test_the_report_lists_mismatched_runs_as_corrupted_and_the_runner_redoes_them(
    reference, matrix_file, tmp_path
):
    matrix = load_matrix(str(matrix_file))
    results = _copy_results(reference, tmp_path / "results")
    keys = [spec.key for spec in sorted(matrix.runs(), key=lambda s: s.seed)]
    defects = {
        **{d: mutate for d, (mutate, _) in FINISHED_DEFECTS.items()},
        "no module columns": _no_module_columns,
    }
    broken = dict(zip(keys, defects, strict=False))
    for key, defect in broken.items():
        defects[defect](results / key)
    loaded = load_result_set(results)
    reasons = {m.key: m.reason for m in loaded.missing}
    assert set(reasons) == set(broken) and all(r.startswith("corrupted") for r in reasons.values())
    (arm,) = loaded.arms.values()
    sound = sorted(set(range(SEEDS)) - {int(k.split(".seed")[1].split(".")[0]) for k in broken})
    assert list(arm.seeds) == sound  # averaged over the sound runs only
    assert arm.env_steps.max() < 1e6 and set(arm.modules) == {"reach_object", "push"}
    assert (arm.evaluated == matrix.runs()[0].budget.epochs + 1).all()
    no_columns = next(k for k, d in broken.items() if d == "no module columns")
    assert "lacks the column(s) ['success/push', 'success/reach_object']" in reasons[no_columns]
    frame = load_results(results)
    assert set(frame.attrs["skipped"]) == set(broken) and not set(frame["run"]) & set(broken)
    redo = run_matrix(matrix, results, workers=1)
    assert sorted(redo.redone_corrupt) == sorted(broken) and sorted(redo.finished) == sorted(broken)
    assert not load_result_set(results).missing
    _same_curves(results, reference, keys)


def test_a_run_without_the_module_columns_of_its_arm_is_corrupted(reference, matrix_file, tmp_path):
    """Seed 0 without its success/<module> columns would silently drop the arm's module metrics."""
    matrix = load_matrix(str(matrix_file))
    results = _copy_results(reference, tmp_path / "results")
    key = matrix.runs()[0].key
    _no_module_columns(results / key)
    read_run(results / key)  # sound on its own: its arm's other runs tell
    (reason,) = [m.reason for m in load_result_set(results).missing if m.key == key]
    assert "lacks the column(s) ['success/push', 'success/reach_object']" in reason
    (arm,) = load_result_set(results).arms.values()
    assert 0 not in arm.seeds and set(arm.modules) == {"reach_object", "push"}
    assert key in load_results(results).attrs["skipped"]
    report = MatrixReport(total=len(matrix.runs()))
    todo = pending_runs(matrix, results, report)
    assert [spec.key for spec in todo] == [key] and report.redone_corrupt == [key]
    assert (results / CORRUPT_DIR / f"{key}.1" / CURVE_FILE).exists()


# --- 3. train --out never resumes nor replaces another configuration -----------------------------

TRAIN = ["--agent", "ddpg_her", "--task", "modbench/ToyReach-v0", "--epochs", "3", "--cycles", "1",
         "--updates-per-cycle", "2", "--test-episodes", "1", "--set", "hidden=[16, 16]"]  # fmt: skip


def _train_spec(seed: int):
    budget = Budget(epochs=3, cycles=1, updates_per_cycle=2, test_episodes=1)
    return train_spec("ddpg_her", {"device": "cpu", "hidden": [16, 16]}, "modbench/ToyReach-v0", budget, seed)


def _modbench(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "modbench", *args], capture_output=True, text=True, timeout=timeout
    )


def _one_line_refusal(result: subprocess.CompletedProcess[str], message: str) -> None:
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert message in result.stderr, result.stderr


def _stopped_in_process(spec, out: Path, error: type[BaseException]) -> None:
    """``run_one`` of ``spec`` into ``out`` stopped after epoch 1: by ``KeyboardInterrupt`` as a
    kill leaves it (its checkpoint), by another exception as a crash does (error.txt)."""

    def stop(point) -> None:
        if point.epoch > 1:
            raise error("stopped by the test")

    with pytest.raises(error):
        run_one(spec, out, stop, threads=1)


def test_train_refuses_to_resume_the_checkpoint_of_another_configuration(tmp_path):
    out = tmp_path / "run"
    _stopped_in_process(_train_spec(0), out, KeyboardInterrupt)
    state = (out / ".checkpoint" / META).read_text()
    result = _modbench("train", *TRAIN, "--seed", "1", "--out", str(out))
    _one_line_refusal(result, f"{out} holds a checkpoint of another configuration (seed 0)")
    assert "pass another --out or remove it" in result.stderr
    assert (out / ".checkpoint" / META).read_text() == state and not (out / DONE_FILE).exists()
    again = _modbench("train", *TRAIN, "--seed", "0", "--out", str(out))  # its own: resumed
    assert again.returncode == 0, again.stderr
    assert json.loads((out / CONFIG_FILE).read_text())["resumed_from_epoch"] == 1


def test_train_refuses_to_replace_the_failed_run_of_another_configuration(tmp_path):
    out = tmp_path / "run"
    _stopped_in_process(_train_spec(0), out, RuntimeError)
    assert (out / ERROR_FILE).exists()
    error = (out / ERROR_FILE).read_text()
    result = _modbench("train", *TRAIN, "--seed", "1", "--out", str(out))
    _one_line_refusal(result, f"{out} holds a failed run of another configuration (seed 0)")
    assert (out / ERROR_FILE).read_text() == error
    assert json.loads((out / CONFIG_FILE).read_text())["seed"] == 0


# --- 4. train --out into a results folder that a running `modbench run` holds ---------------------


def test_train_into_a_results_folder_held_by_another_command_is_refused(reference, tmp_path):
    results = _copy_results(reference, tmp_path / "results")
    out = results / "extra-run"
    with locked_results(results):  # as `modbench run` holds it while it runs
        result = _modbench("train", *TRAIN, "--out", str(out))
    _one_line_refusal(result, f"{results} is in use by")
    assert not out.exists()
    free = _modbench("train", *TRAIN, "--out", str(out))  # once free: it trains, and lets go
    assert free.returncode == 0, free.stderr
    assert (out / DONE_FILE).exists() and not (results / LOCK_FILE).exists()


# --- 5. modbench.load_results --------------------------------------------------------------------


def test_load_results_refuses_a_missing_folder_a_file_and_a_symlink_loop_in_one_line(tmp_path):
    import modbench

    (tmp_path / "file").write_text("not a folder")
    (tmp_path / "loop").symlink_to(tmp_path / "loop")
    for path, named in (("missing", "no such"), ("file", "not a folder"), ("loop", "symbolic link")):
        with pytest.raises(ModbenchError, match=named) as error:
            modbench.load_results(tmp_path / path)
        assert len(str(error.value).splitlines()) == 1 and str(tmp_path / path) in str(error.value)


def test_load_results_skips_a_corrupted_run_with_a_warning_and_names_it(reference, tmp_path, caplog):
    import modbench

    results = _copy_results(reference, tmp_path / "results")
    bad_json, bad_curve = sorted(p.parent.name for p in results.glob(f"*/{DONE_FILE}"))[:2]
    (results / bad_json / CONFIG_FILE).write_text("{not json")
    _huge_env_steps(results / bad_curve)
    with caplog.at_level(logging.WARNING):
        frame = modbench.load_results(results)
    names = {p.parent.name for p in results.glob(f"*/{DONE_FILE}")}
    skipped = {bad_json, bad_curve}
    assert set(frame["run"]) == names - skipped and set(frame.attrs["skipped"]) == skipped
    assert all(name in caplog.text for name in skipped)


# --- 6. nothing that is not a regular file is opened ----------------------------------------------


def _fifo(path: Path) -> None:
    path.unlink()
    os.mkfifo(path)


@pytest.mark.parametrize("name", [CURVE_FILE, CONFIG_FILE])
def test_a_fifo_in_a_finished_run_is_a_corrupted_run_not_a_hang(reference, matrix_file, tmp_path, name):
    matrix = load_matrix(str(matrix_file))
    results = _copy_results(reference, tmp_path / "results")
    key = matrix.runs()[0].key
    _fifo(results / key / name)
    code = (
        "import modbench, sys; frame = modbench.load_results(sys.argv[1]); "
        "print(sorted(frame.attrs['skipped']))"
    )
    loaded = subprocess.run([sys.executable, "-c", code, str(results)], capture_output=True, text=True,
                            timeout=60)  # fmt: skip
    assert loaded.returncode == 0 and key in loaded.stdout, loaded.stderr
    dry = _modbench("run", str(matrix_file), "--results", str(results), "--dry-run", timeout=60)
    assert dry.returncode == 0, dry.stderr
    assert f"{SEEDS - 1} finished, 1 to do" in dry.stdout, dry.stdout
    run = _modbench("run", str(matrix_file), "--results", str(results), "--workers", "1", timeout=240)
    assert run.returncode == 0, run.stderr
    assert "1 corrupted and redone" in run.stdout, run.stdout
    assert (results / key / name).is_file() and not (results / LOCK_FILE).exists()
    _same_curves(results, reference, [key])


def test_a_fifo_in_a_checkpoint_is_set_aside_not_read(matrix_file, sound_checkpoints, tmp_path):
    matrix = load_matrix(str(matrix_file))
    key = matrix.runs()[0].key
    results = tmp_path / "results"
    target = _plant(sound_checkpoints, results, key, "sound")
    _fifo(target / META)
    dry = _modbench("run", str(matrix_file), "--results", str(results), "--dry-run", timeout=60)
    assert dry.returncode == 0 and "resumes after" not in dry.stdout, dry.stderr
    code = (
        "import sys; from pathlib import Path\n"
        "from modbench.experiments.builtins import load_builtin_agents, load_builtin_tasks\n"
        "load_builtin_tasks(); load_builtin_agents()\n"
        "from modbench.experiments.matrix import load_matrix\n"
        "from modbench.experiments.runner import MatrixReport, pending_runs\n"
        "m = load_matrix(sys.argv[1]); r = MatrixReport(total=1)\n"
        "pending_runs(m, Path(sys.argv[2]), r); print(r.reset_checkpoints)\n"
    )
    moved = subprocess.run([sys.executable, "-c", code, str(matrix_file), str(results)], capture_output=True,
                           text=True, timeout=60)  # fmt: skip
    assert moved.returncode == 0 and key in moved.stdout, moved.stderr
    assert (results / CORRUPT_DIR / f"{key}.1").exists() and not (results / CHECKPOINTS / key).exists()
