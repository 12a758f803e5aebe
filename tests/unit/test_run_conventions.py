"""``modbench run --set``, ``--tensorboard`` (``run`` and ``train``) and what ``--dry-run`` checks and
estimates before anything trains: the toy push at a budget of seconds."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from modbench.cli import main
from modbench.core.budget import EvalPoint
from modbench.experiments.matrix import load_matrix
from modbench.experiments.runner import CPU_ESTIMATES, ESTIMATE_SOURCES
from modbench.experiments.store import CONFIG_FILE, CURVE_FILE, DONE_FILE, read_curve
from modbench.experiments.tensorboard import TENSORBOARD_DIR, epoch_scalars

BUDGET = "[budget]\nepochs = 2\ncycles = 1\nupdates_per_cycle = 1\ntest_episodes = 1\n"
ARMS = ["mddpg-from-reach", "ddpg_her-scratch"]
TRAIN_BUDGET = ["--epochs", "1", "--cycles", "1", "--updates-per-cycle", "1", "--test-episodes", "1"]


def _matrix(tmp_path: Path, text: str = "", name: str = "conventions") -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(
        f'name = "{name}"\nscenarios = ["toy-push"]\narms = {json.dumps(ARMS)}\nseeds = [0]\n{BUDGET}{text}'
    )
    return path


def _refused(capsys, *argv: str, message: str = "") -> str:
    """Run the CLI; it must exit 2 with one line on stderr that holds ``message``."""
    code = main(list(argv))
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and message in lines[0], (code, lines)
    return lines[0]


def _scalars(folder: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar tag of the event files in ``folder``: (step, value) in step order, read with
    TensorBoard's own reader."""
    events = EventAccumulator(str(folder))
    events.Reload()
    return {tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]}


# --- 1. --set -------------------------------------------------------------------------------------


def test_no_overrides_keep_the_matrix_and_its_run_keys(tmp_path):
    for matrix in (load_matrix("smoke"), load_matrix(str(_matrix(tmp_path)))):
        assert matrix.with_settings({}) is matrix
        assert [r.key for r in matrix.with_settings({}).runs()] == [r.key for r in matrix.runs()]


def test_overrides_land_in_every_arm_or_one_arm_and_in_the_keys(tmp_path):
    matrix = load_matrix(str(_matrix(tmp_path)))
    before = {r.arm: r for r in matrix.runs()}
    every = {r.arm: r for r in matrix.with_settings({"lr_actor": 0.0005}).runs()}
    assert all(r.settings["lr_actor"] == 0.0005 and r.config()["settings"]["lr_actor"] == 0.0005
               for r in every.values())  # fmt: skip
    assert all(every[arm].key != before[arm].key for arm in ARMS)
    assert every["mddpg-from-reach"].settings["sources"] == {"reach_object": "modbench/ToyReach-v0:reach"}
    one = {r.arm: r for r in matrix.with_settings({"ddpg_her-scratch.lr_actor": 0.0005}).runs()}
    assert one["mddpg-from-reach"].key == before["mddpg-from-reach"].key  # untouched: the same run
    assert one["ddpg_her-scratch"].key == every["ddpg_her-scratch"].key  # the same settings, the same run
    both = {
        r.arm: r
        for r in matrix.with_settings({"lr_actor": 0.001, "ddpg_her-scratch.lr_actor": 0.0005}).runs()
    }
    assert both["ddpg_her-scratch"].settings["lr_actor"] == 0.0005  # the arm's own override wins
    assert both["mddpg-from-reach"].settings["lr_actor"] == 0.001
    # an override wins over the arm's own settings (the scenario's transfer = "none")
    soft = {r.arm: r for r in matrix.with_settings({"mddpg-from-reach.transfer": "soft"}).runs()}
    assert soft["mddpg-from-reach"].settings["transfer"] == "soft"


@pytest.mark.parametrize(
    ("given", "message"),
    [
        (
            ["nobody.lr_actor=0.1"],
            "unknown arm(s) ['nobody']; matrix conventions runs: ddpg_her-scratch, mddpg-from-reach",
        ),
        (["colour=red"], "arm mddpg-from-reach: settings: agent 'mddpg': bad setting"),
        (["ddpg_her-scratch.gamma=1.5"], "gamma must lie in (0, 1)"),
        (["mddpg-from-reach.transfer=sideways"], "unknown transfer 'sideways'"),
        (["lr_actor"], "--set expects KEY=VALUE, got 'lr_actor'"),
        (["ddpg_her-scratch.=1"], "expected KEY=VALUE or ARM.KEY=VALUE"),
        (
            ["mddpg-from-reach.decomposition=nowhere.toml"],
            "arm mddpg-from-reach: decomposition 'nowhere.toml'",
        ),
    ],
)
def test_a_bad_override_is_one_line_and_exit_2(tmp_path, capsys, given, message):
    sets = [arg for value in given for arg in ("--set", value)]
    line = _refused(capsys, "run", str(_matrix(tmp_path)), *sets, "--dry-run", message=message)
    assert "--set" in line
    assert not (tmp_path / "results").exists()


def test_dry_run_shows_the_overrides_in_the_resolved_settings(tmp_path, capsys):
    path = _matrix(tmp_path)
    results = tmp_path / "results"
    argv = [
        "run",
        str(path),
        "--dry-run",
        "--results",
        str(results),
        "--set",
        "ddpg_her-scratch.lr_actor=0.0005",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    overridden = load_matrix(str(path)).with_settings({"ddpg_her-scratch.lr_actor": 0.0005})
    key = next(r.key for r in overridden.runs() if r.arm == "ddpg_her-scratch")
    settings = out.split(f"{key}: budget", 1)[1].split("\n")[1]
    assert '"lr_actor": 0.0005' in settings
    assert not results.exists()  # a dry run writes nothing


# --- 2. --tensorboard -----------------------------------------------------------------------------


def test_run_with_set_and_tensorboard_writes_the_scalars_of_every_epoch(tmp_path, capsys):
    path = _matrix(tmp_path)
    results = tmp_path / "results"
    argv = [
        "run",
        str(path),
        "--results",
        str(results),
        "--workers",
        "2",
        "--set",
        "ddpg_her-scratch.lr_actor=0.0005",
    ]
    assert main([*argv, "--tensorboard"]) == 0
    capsys.readouterr()
    matrix = load_matrix(str(path)).with_settings({"ddpg_her-scratch.lr_actor": 0.0005})
    for spec in matrix.runs():  # the override is in the key and config.json; TensorBoard is in neither
        run_dir = results / spec.key
        assert (run_dir / DONE_FILE).exists()
        config = json.loads((run_dir / CONFIG_FILE).read_text())
        assert config["settings"] == spec.settings and "tensorboard" not in json.dumps(config)
        if spec.arm == "ddpg_her-scratch":
            assert config["settings"]["lr_actor"] == 0.0005 == config["resolved_settings"]["lr_actor"]
        curve = read_curve(run_dir)
        scalars = _scalars(run_dir / TENSORBOARD_DIR)
        steps = [int(row["env_steps"]) for row in curve]
        assert len(curve) == 3  # epochs 0, 1, 2
        assert scalars["test/success_rate"] == [
            (s, pytest.approx(r["success_rate"])) for s, r in zip(steps, curve, strict=True)
        ]
        assert scalars["test/mean_return"] == [
            (s, pytest.approx(r["mean_return"])) for s, r in zip(steps, curve, strict=True)
        ]
        assert [v for _, v in scalars["progress/epoch"]] == [0.0, 1.0, 2.0]
        modules = [c for c in curve[0] if c.startswith(("success/", "behind/"))]
        assert modules
        for column in modules:
            assert scalars[column] == [
                (s, pytest.approx(r[column])) for s, r in zip(steps, curve, strict=True)
            ]
    assert {"success/reach_object", "success/push", "behind/reach_object"} <= set(
        _scalars(run_dir / TENSORBOARD_DIR)
    )
    # the same command again: every run finished, nothing trained, nothing refused
    assert main(argv) == 0
    assert "0 run(s) finished, 2 already done (skipped)" in capsys.readouterr().out


def test_train_with_tensorboard_and_a_folder_holding_only_its_events(tmp_path, capsys):
    out = tmp_path / "one"
    (out / TENSORBOARD_DIR).mkdir(parents=True)  # an attempt killed before its first checkpoint
    argv = ["train", "--agent", "ddpg_her", "--task", "modbench/ToyPush-v0", *TRAIN_BUDGET, "--out", str(out)]
    assert main([*argv, "--tensorboard"]) == 0
    capsys.readouterr()
    curve = read_curve(out)
    scalars = _scalars(out / TENSORBOARD_DIR)
    assert [s for s, _ in scalars["test/success_rate"]] == [int(r["env_steps"]) for r in curve]
    assert [v for _, v in scalars["progress/epoch"]] == [0.0, 1.0]
    assert "tensorboard" not in (out / CONFIG_FILE).read_text()
    assert main(argv) == 0 and (out / CURVE_FILE).exists()  # finished: the same run, not refused


def test_without_tensorboard_installed_the_flag_is_one_line_before_any_run(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # its import fails
    results = tmp_path / "results"
    line = _refused(
        capsys,
        "run",
        str(_matrix(tmp_path)),
        "--tensorboard",
        "--results",
        str(results),
        message="--tensorboard",
    )
    assert "pip install 'modbench[tensorboard]'" in line and not results.exists()
    out = tmp_path / "one"
    argv = ["train", "--agent", "ddpg_her", "--task", "modbench/ToyPush-v0", *TRAIN_BUDGET, "--out", str(out)]
    _refused(capsys, *argv, "--tensorboard", message="needs TensorBoard")
    assert not out.exists()


def _point(epoch: int, success: float) -> EvalPoint:
    return EvalPoint(
        epoch, 100 * epoch, 10 * epoch, float(epoch), success, -1.0, {"reach": success}, {"reach": 0.0}
    )


def test_a_resumed_run_shows_one_curve(tmp_path):
    folder = tmp_path / TENSORBOARD_DIR
    with epoch_scalars(folder) as hook:  # killed after epoch 2 (its checkpoint: epoch 1)
        assert hook is not None
        for epoch in range(3):
            hook(_point(epoch, 0.1))
    seen = []
    with epoch_scalars(folder, seen.append) as hook:  # resumed: the checkpoint's epochs reported again
        assert hook is not None
        for epoch in range(4):
            hook(_point(epoch, 0.5))
    assert [p.epoch for p in seen] == [0, 1, 2, 3]
    scalars = _scalars(folder)
    assert scalars["test/success_rate"] == [(s, 0.5) for s in (0, 100, 200, 300)]
    assert scalars["success/reach"] == [(s, 0.5) for s in (0, 100, 200, 300)]
    with epoch_scalars(None, seen.append) as hook:
        assert hook == seen.append  # no folder: the hook itself, nothing written


# --- 3. --dry-run: sources, repositories, estimates -----------------------------------------------


def test_a_misspelt_source_is_one_line_naming_the_arm_the_id_and_the_stored_ones(tmp_path, capsys):
    bad = 'mddpg-from-reach.sources={"reach_object": "modbench/ToyReach-v0:rech"}'
    line = _refused(
        capsys, "run", str(_matrix(tmp_path)), "--set", bad, "--dry-run", message="arm mddpg-from-reach"
    )
    assert "no stored module 'modbench/ToyReach-v0:rech' for 'reach_object'" in line
    assert "modbench/ToyReach-v0:reach" in line and "modbench/FetchReach-v0:reach" in line  # the ids there
    line = _refused(
        capsys, "run", "--scenario", "toy-push", "--dry-run", "--set", bad, message="arm mddpg-from-reach"
    )
    assert "modbench/ToyReach-v0:rech" in line


def test_a_missing_repository_is_one_line(tmp_path, capsys):
    missing = tmp_path / "no-such-repo"
    line = _refused(
        capsys, "run", str(_matrix(tmp_path)), "--set", f"mddpg-from-reach.repo={missing}", "--dry-run",
        message="scenario toy-push, arm mddpg-from-reach",
    )  # fmt: skip
    assert f"repo {str(missing)!r} is not a folder" in line


def test_a_source_in_a_repository_of_ones_own_is_found(tmp_path, capsys):
    repo = tmp_path / "repo"
    shipped = Path(__file__).resolve().parents[2] / "modbench" / "mddpg" / "shipped_modules"
    (repo / "ToyReach-v0.reach.seed0").mkdir(parents=True)
    for name in ("descriptor.json", "weights.safetensors"):
        (repo / "ToyReach-v0.reach.seed0" / name).write_bytes(
            (shipped / "ToyReach-v0.reach.seed0" / name).read_bytes()
        )
    path = _matrix(tmp_path, "[settings]\n")
    argv = [
        "run",
        str(path),
        "--dry-run",
        "--results",
        str(tmp_path / "results"),
        "--set",
        f"mddpg-from-reach.repo={repo}",
    ]
    assert main(argv) == 0
    capsys.readouterr()
    bad = 'mddpg-from-reach.sources={"reach_object": "modbench/FetchReach-v0:reach"}'
    line = _refused(capsys, *argv, "--set", bad, message="no stored module 'modbench/FetchReach-v0:reach'")
    assert f"in {repo}; stored: modbench/ToyReach-v0:reach" in line  # only what that repository holds


def test_a_first_run_is_estimated_by_a_probe_and_says_so(tmp_path, capsys):
    results = tmp_path / "results"
    assert main(["run", str(_matrix(tmp_path)), "--dry-run", "--results", str(results)]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("toy-push.") and ": budget" not in line]
    assert len(rows) == 2 and all(" to run " in row and row.rstrip().endswith(" probe") for row in rows), out
    assert "unknown" not in out
    assert f"estimated from probe: {ESTIMATE_SOURCES['probe']}" in out
    assert not results.exists()


def test_a_first_run_of_a_campaign_task_is_estimated_from_the_committed_table(tmp_path, capsys):
    scenario = """
[scenario.push]
description = "Fetch Push, both agents from scratch"
target = "modbench/FetchPush-v0"

[[scenario.push.arm]]
name = "scratch"
agent = "mddpg"
settings = { transfer = "none" }

[[scenario.push.arm]]
name = "ddpg_her"
agent = "ddpg_her"
"""
    path = tmp_path / "push.toml"
    path.write_text('name = "push"\nseeds = [0]\n[budget]\nepochs = 40\n' + scenario)
    assert main(["run", str(path), "--dry-run", "--results", str(tmp_path / "results")]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("push.") and ": budget" not in line]
    assert len(rows) == 2 and all(row.rstrip().endswith(" campaign") for row in rows), out
    table = json.loads(CPU_ESTIMATES.read_text())["estimates"]["modbench/FetchPush-v0"]
    steps = 40 * 50 * 2 * 50  # epochs x cycles x episodes x episode steps
    hours = (
        (table["mddpg"]["seconds_per_env_step"] + table["ddpg_her"]["seconds_per_env_step"]) * steps / 3600
    )
    assert f"estimated CPU {hours:.1f} h" in out and "estimated from campaign: " in out


def test_the_committed_table_is_what_its_tool_makes(tmp_path):
    data = json.loads(CPU_ESTIMATES.read_text())
    assert data["command"] == "python tools/cpu_estimates.py"
    tool = Path(__file__).resolve().parents[2] / "tools" / "cpu_estimates.py"
    subprocess.run(
        [sys.executable, str(tool), "--out", str(tmp_path / "t.json")], check=True, capture_output=True
    )
    assert json.loads((tmp_path / "t.json").read_text()) == data
    for agents in data["estimates"].values():
        for entry in agents.values():
            assert entry["runs"] >= 1 and entry["seconds_per_epoch"] > 0 and entry["seconds_per_env_step"] > 0
