"""Matrices as data, the results store and the local runner, on the toy smoke profile."""

import json
import subprocess
import sys

import pytest
from run_state import assert_same_state

from modbench.core.errors import ModbenchError
from modbench.experiments.matrix import load_matrix
from modbench.experiments.runner import run_matrix
from modbench.experiments.store import DONE_FILE, ERROR_FILE, load_results


def _write(tmp_path, text):
    path = tmp_path / "m.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("scenarios = [", "not valid TOML"),
        ('scenarios = ["toy-push"]\ncolour = "red"', "unknown key(s) ['colour']"),
        ('scenarios = ["toy-pull"]', "unknown scenario 'toy-pull'"),
        ('scenarios = ["toy-push"]\narms = ["mddpg-from-mars"]', "unknown arm(s) ['mddpg-from-mars']"),
        ('scenarios = ["toy-push"]\nseeds = [0, -1]', "seeds must be a non-empty list of integers"),
        ('scenarios = ["toy-push"]\n[budget]\ncycles = 0', "cycles must be an integer >= 1"),
        ('scenarios = ["toy-push"]\n[budget]\ncylces = 3', "budget: unknown key(s) ['cylces']"),
        ('scenarios = ["toy-push"]\n[arm_budget.nobody]\nepochs = 3', "arm_budget: unknown arm 'nobody'"),
        (
            'scenarios = ["toy-push"]\n[arm_budget.ddpg_her-scratch]\nepochs = -1',
            "arm_budget.ddpg_her-scratch",
        ),
    ],
)
def test_malformed_matrices_are_refused_with_file_and_key(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(ModbenchError, match=r"m\.toml") as error:
        load_matrix(path)
    assert message in str(error.value)
    result = subprocess.run([sys.executable, "-m", "modbench", "run", path], capture_output=True, text=True)
    assert result.returncode == 2 and message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_an_arm_budget_replaces_the_matrix_budget_for_that_arm_only(tmp_path):
    text = 'scenarios = ["toy-push"]\n[budget]\nepochs = 4\ncycles = 2\n'
    text += "[arm_budget.ddpg_her-scratch]\nepochs = 9\n"
    matrix = load_matrix(_write(tmp_path, text))
    budgets = {r.arm: r.budget for r in matrix.runs()}
    assert (budgets["ddpg_her-scratch"].epochs, budgets["ddpg_her-scratch"].cycles) == (9, 2)
    assert budgets["mddpg-from-reach"].epochs == 4
    assert matrix.manifest()["arm_budget"]["ddpg_her-scratch"]["epochs"] == 9


def test_a_matrix_narrowed_to_scenarios_or_arms_runs_only_those_and_refuses_unknown_names():
    matrix = load_matrix("ci")
    narrowed = matrix.with_scenarios(["thesis-s2"]).with_arms(["mddpg-from-reach"])
    assert {(r.scenario, r.arm) for r in narrowed.runs()} == {("thesis-s2", "mddpg-from-reach")}
    assert {r.key for r in narrowed.runs()} <= {r.key for r in matrix.runs()}  # the same runs, not others
    with pytest.raises(ModbenchError, match=r"scenario\(s\) \['thesis-s9'\]; it has: thesis-s1, thesis-s2"):
        matrix.with_scenarios(["thesis-s9"])
    with pytest.raises(ModbenchError, match=r"unknown arm\(s\) \['finetune'\]"):
        matrix.with_arms(["finetune"])  # a thesis arm, but not one of this matrix


def test_run_keys_are_deterministic_and_change_with_the_config():
    first, second = load_matrix("smoke").runs(), load_matrix("smoke").runs()
    assert [r.key for r in first] == [r.key for r in second]
    arms = {a.name for a in load_matrix("smoke").scenarios[0].arms}
    assert len({r.key for r in first}) == len(first) == 2 * len(arms)  # every arm, 2 seeds
    assert all(r.key.startswith(f"{r.scenario}.{r.arm}.seed{r.seed}.") for r in first)


@pytest.mark.slow
def test_smoke_matrix_runs_skips_finished_runs_and_redoes_corrupted_ones(tmp_path):
    matrix = load_matrix("smoke")
    report = run_matrix(matrix, tmp_path, workers=2)
    assert len(report.finished) == len(matrix.runs()) and not report.failed
    frame = load_results(tmp_path)
    assert set(frame["run"]) == {r.key for r in matrix.runs()}
    assert set(frame["arm"]) == {a.name for a in matrix.scenarios[0].arms}
    run_dir = tmp_path / matrix.runs()[0].key
    assert {p.name for p in run_dir.iterdir()} >= {
        "config.json",
        "provenance.json",
        "curve.csv",
        "log.txt",
        "DONE",
    }
    assert "finished: 3 evaluations" in (run_dir / "log.txt").read_text()
    stamps = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()}

    again = run_matrix(matrix, tmp_path, workers=2)
    assert again.finished == [] and len(again.skipped) == len(matrix.runs())

    victim = tmp_path / matrix.runs()[0].key / "curve.csv"
    victim.write_text("epoch,env_steps\nnot,numbers\n")
    redo = run_matrix(matrix, tmp_path, workers=1)
    assert redo.redone_corrupt == [matrix.runs()[0].key] and redo.finished == [matrix.runs()[0].key]
    untouched = {p: t for p, t in stamps.items() if matrix.runs()[0].key not in str(p)}
    assert all(p.stat().st_mtime_ns == t for p, t in untouched.items())


@pytest.mark.slow
def test_a_failing_run_records_its_error_and_the_matrix_goes_on(tmp_path):
    path = _write(
        tmp_path,
        'scenarios = ["mine"]\nseeds = [0]\n'
        "[budget]\nepochs = 1\ncycles = 1\nupdates_per_cycle = 2\ntest_episodes = 1\n"
        '[scenario.mine]\ntarget = "modbench/ToyPush-v0"\n'
        '[[scenario.mine.arm]]\nname = "broken"\nagent = "mddpg"\n'
        'settings = { transfer = "none", sources = { reach_object = "modbench/ToyReach-v0:nothing" } }\n'
        '[[scenario.mine.arm]]\nname = "ddpg_her"\nagent = "ddpg_her"\n',
    )
    report = run_matrix(load_matrix(path), tmp_path / "results", workers=1)
    assert len(report.failed) == 1 and len(report.finished) == 1  # no stored module 'nothing'
    run_dir = tmp_path / "results" / next(iter(report.failed))
    assert (run_dir / ERROR_FILE).exists() and not (run_dir / DONE_FILE).exists()
    assert (tmp_path / "results" / report.finished[0] / DONE_FILE).exists()


KILL_MATRIX = """name = "kill"
scenarios = ["toy-push"]
arms = ["mddpg-from-reach", "ddpg_her-scratch"]
seeds = [0, 1]
[budget]
epochs = 4
cycles = 3
updates_per_cycle = 10
test_episodes = 3
"""


def _curves(root):
    frame = load_results(root).drop(columns=["wall_s"])
    return {run: group.drop(columns=["run"]).to_dict("records") for run, group in frame.groupby("run")}


@pytest.mark.slow
def test_sigkill_part_way_then_rerun_loses_and_redoes_nothing(tmp_path):
    import os
    import signal
    import time

    path = _write(tmp_path, KILL_MATRIX)
    matrix = load_matrix(path)
    reference = tmp_path / "reference"
    run_matrix(matrix, reference, workers=2)

    results = tmp_path / "results"
    command = [sys.executable, "-m", "modbench", "run", path, "--results", str(results), "--workers", "1"]
    process = subprocess.Popen(
        command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        done = {p.parent.name for p in results.glob(f"*/{DONE_FILE}")}
        in_progress = [p for p in results.glob(".checkpoints/*/state.json") if p.parent.name not in done]
        if done and in_progress:
            break
        time.sleep(0.02)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    finished_before = {p.parent.name: p.stat().st_mtime_ns for p in results.glob(f"*/{DONE_FILE}")}
    assert 1 <= len(finished_before) < len(matrix.runs())

    report = run_matrix(matrix, results, workers=1)
    assert set(report.skipped) == set(finished_before)  # nothing finished was recomputed
    assert all((results / k / DONE_FILE).stat().st_mtime_ns == t for k, t in finished_before.items())
    assert {p.parent.name for p in results.glob(f"*/{DONE_FILE}")} == {r.key for r in matrix.runs()}
    resumed = [
        json.loads((results / k / "config.json").read_text())["resumed_from_epoch"] for k in report.finished
    ]
    assert any(epoch is not None for epoch in resumed)  # the killed run went on from its checkpoint
    assert _curves(results) == _curves(reference)  # resumed runs end with the uninterrupted curves


@pytest.mark.slow
def test_one_run_ends_in_the_same_state_on_the_local_and_ray_backends(tmp_path, ray_alone):
    """The same run executed in this process and in a Ray worker: same curve, and the same final
    checkpoint (every parameter, normalizer statistic, buffer entry and RNG state)."""
    import dataclasses

    import ray

    from modbench.experiments.workers import execute, execute_on_ray

    path = _write(
        tmp_path,
        'scenarios = ["toy-push"]\narms = ["ddpg_her-scratch"]\nseeds = [3]\n'
        "[budget]\nepochs = 2\ncycles = 2\nupdates_per_cycle = 5\ntest_episodes = 3\n",
    )
    spec = dataclasses.replace(load_matrix(path).runs()[0], settings={"hidden": [32, 32], "batch_size": 32})
    local = execute(spec, tmp_path / "local")
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.get(ray.remote(num_cpus=1)(execute_on_ray).remote(spec, tmp_path / "ray"))
    finally:
        ray.shutdown()
    assert "error" not in local and "error" not in remote, (local.get("error"), remote.get("error"))

    def rows(outcome):
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in outcome["rows"]]

    assert rows(local) == rows(remote)
    assert_same_state(tmp_path / "local", tmp_path / "ray")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('scenarios = ["toy-push", "toy-push"]', "['toy-push'] listed more than once"),
        ('scenarios = ["toy-push"]\nseeds = [0, 0]', "repeats a seed"),
        ('scenarios = ["toy-push"]\nseeds = [true]', "seeds must be a non-empty list of integers"),
        ('name = "../outside"\nscenarios = ["toy-push"]', "name must be a plain name"),
    ],
)
def test_a_matrix_that_would_count_a_run_twice_or_escape_results_is_refused(tmp_path, text, message):
    with pytest.raises(ModbenchError) as error:
        load_matrix(_write(tmp_path, text))
    assert message in str(error.value)


def test_train_refuses_an_out_folder_that_already_holds_something(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "run_info.json").write_text("{}")
    result = subprocess.run(
        [sys.executable, "-m", "modbench", "train", "--agent", "ddpg_her", "--task", "modbench/ToyReach-v0",
         "--epochs", "1", "--cycles", "1", "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 2 and "already holds ['run_info.json']" in result.stderr
    assert [p.name for p in out.iterdir()] == ["run_info.json"]


TRAIN = ["train", "--agent", "ddpg_her", "--task", "modbench/ToyReach-v0", "--epochs", "4", "--cycles", "2",
         "--updates-per-cycle", "5", "--test-episodes", "2", "--set", "hidden=[16, 16]"]  # fmt: skip


def _train_curve(out):
    rows = load_results(out.parent).drop(columns=["wall_s"]).to_dict("records")
    return [row for row in rows if row["run"] == out.name]


@pytest.mark.slow
def test_a_train_run_killed_part_way_resumes_with_the_same_curve(tmp_path):
    """``modbench train`` writes runs as the runner does: SIGKILL after an epoch, the same command
    resumes from the run's checkpoint and ends with the uninterrupted curve."""
    import signal
    import time

    reference = tmp_path / "reference" / "run"
    subprocess.run(
        [sys.executable, "-m", "modbench", *TRAIN, "--out", str(reference)], check=True, timeout=300
    )
    out = tmp_path / "killed" / "run"
    command = [sys.executable, "-m", "modbench", *TRAIN, "--out", str(out)]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    checkpoint = out / ".checkpoint" / "state.json"
    deadline = time.monotonic() + 300
    while not checkpoint.exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert process.poll() is None, "the run ended before it could be killed"
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert not (out / DONE_FILE).exists()
    again = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    resumed = json.loads((out / "config.json").read_text())["resumed_from_epoch"]
    assert resumed is not None
    assert f"resuming from its checkpoint after epoch {resumed}" in (out / "log.txt").read_text()
    assert _train_curve(out) == _train_curve(reference)


def test_run_matrix_restores_the_signal_handlers_and_runs_off_the_main_thread(tmp_path):
    import signal
    import threading

    path = _write(
        tmp_path,
        'scenarios = ["toy-push"]\narms = ["ddpg_her-scratch"]\nseeds = [0]\n'
        "[budget]\nepochs = 1\ncycles = 1\nupdates_per_cycle = 2\ntest_episodes = 1\n",
    )
    matrix = load_matrix(path)
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    report = run_matrix(matrix, tmp_path / "results", workers=1)
    assert len(report.finished) == 1 and not report.failed
    assert {s: signal.getsignal(s) for s in handlers} == handlers  # the caller's handlers are back
    outcome = []  # signal handlers can only be set in the main thread: elsewhere none are installed
    thread = threading.Thread(target=lambda: outcome.append(run_matrix(matrix, tmp_path / "results", 1)))
    thread.start()
    thread.join(timeout=300)
    assert outcome and outcome[0].skipped == [matrix.runs()[0].key]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('scenarios = ["toy-push"]\narms = "ddpg_her-scratch"', "arms must be a non-empty list of arm names"),
        ('scenarios = ["toy-push"]\nbudget = 3', "budget must be a table"),
        ('scenarios = ["toy-push"]\n[budget]\nstop_at_success = "0.6"', "stop_at_success: expected a number"),
    ],
)
def test_a_matrix_value_of_the_wrong_type_is_refused(tmp_path, text, message):
    with pytest.raises(ModbenchError) as error:
        load_matrix(_write(tmp_path, text))
    assert message in str(error.value)


def test_an_unwritable_results_folder_is_one_line_and_exit_2(tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("a file where the results folder should be")
    result = subprocess.run(
        [sys.executable, "-m", "modbench", "run", "smoke", "--results", str(blocked / "results")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and str(blocked) in result.stderr


@pytest.mark.slow
def test_a_matrix_run_on_the_ray_backend_is_given_the_settings_the_local_backend_gives(
    tmp_path, monkeypatch, ray_alone
):
    """``run_matrix`` end to end on both backends, with settings as the matrix writes them (a
    decomposition file found beside the matrix, from another folder: ``RunSpec.run_settings``, not
    the settings as written): the same resolved settings in config.json, the same curve and the
    same final policy (README: "Matrices, the results store and resume")."""
    from pathlib import Path

    from safetensors import safe_open

    from modbench.experiments.store import CONFIG_FILE, CURVE_FILE, POLICY_FILE

    study = tmp_path / "study"
    study.mkdir()
    (study / "d.toml").write_text((Path(__file__).parent / "data" / "near.toml").read_text(encoding="utf-8"))
    (study / "m.toml").write_text(
        'name = "backends"\nseeds = [1]\n'
        "[budget]\nepochs = 2\ncycles = 1\nupdates_per_cycle = 3\ntest_episodes = 2\n"
        "[settings]\nhidden = [24, 24]\nbatch_size = 24\n"
        '[scenario.toy-own]\ndescription = "ToyPush in a decomposition of one\'s own"\n'
        'target = "modbench/ToyPush-v0"\n'
        '[[scenario.toy-own.arm]]\nname = "mddpg-scratch"\nagent = "mddpg"\n'
        'settings = { transfer = "none", decomposition = "d.toml:near" }\n'
    )
    elsewhere = tmp_path / "elsewhere"  # no d.toml here: the run must be given the path found
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    matrix = load_matrix(str(study / "m.toml"))
    (spec,) = matrix.runs()
    local = run_matrix(matrix, elsewhere / "local", 1, backend="local")
    remote = run_matrix(matrix, elsewhere / "ray", 1, backend="ray")
    assert (local.failed, remote.failed) == ({}, {})
    assert local.finished == remote.finished == [spec.key]

    def finished(results):
        run = results / spec.key
        config = json.loads((run / CONFIG_FILE).read_text())
        curve = [line.split(",") for line in (run / CURVE_FILE).read_text().splitlines()]
        wall = curve[0].index("wall_s")
        with safe_open(str(run / POLICY_FILE), framework="numpy") as handle:
            policy = handle.metadata(), {k: handle.get_tensor(k).tolist() for k in handle.keys()}  # noqa: SIM118
        return config, [row[:wall] + row[wall + 1 :] for row in curve], policy

    (local_config, local_curve, local_policy), (ray_config, ray_curve, ray_policy) = map(
        finished, (elsewhere / "local", elsewhere / "ray")
    )
    resolved = local_config["resolved_settings"]
    assert resolved["decomposition"] == f"{study / 'd.toml'}:near"  # what the run was given
    assert (resolved["hidden"], resolved["batch_size"]) == ([24, 24], 24)
    assert ray_config["resolved_settings"] == resolved  # no setting changed or dropped on the Ray path
    assert ray_config == local_config
    assert ray_curve == local_curve and len(ray_curve) == 1 + 3
    assert ray_policy == local_policy
