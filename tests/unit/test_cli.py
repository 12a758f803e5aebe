import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from modbench.cli import main


def _run(*args):
    return subprocess.run(
        [sys.executable, "-m", "modbench", *args], capture_output=True, text=True, timeout=120, check=False
    )


def test_tasks_lists_every_task_with_its_modules(capsys):
    assert main(["tasks"]) == 0
    out = capsys.readouterr().out
    for task, graph in [
        ("modbench/FetchReach-v0", "reach[reach]"),
        ("modbench/FetchPush-v0", "reach_object[reach] -> push[push]"),
        ("modbench/FetchPickAndPlace-v0", "reach_object[reach] -> carry[carry]"),
        ("modbench/FetchSlide-v0", "reach_object[reach] -> slide[slide]"),
        ("modbench/ToyPush-v0", "reach_object[reach] -> push[push]"),
    ]:
        line = next(line for line in out.splitlines() if line.startswith(task))
        assert graph in line


def test_listing_tasks_loads_no_simulator():
    code = (
        "import sys; from modbench.cli import main; main(['tasks']); "
        "print(sorted(m for m in sys.modules if m.startswith(('mujoco', 'gymnasium_robotics'))))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip().endswith("[]")


def test_check_passes_on_the_toy_task():
    result = _run("check", "modbench/ToyPush-v0")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "8/8 checks passed" in result.stdout


def test_unknown_task_is_one_line_and_exit_2():
    result = _run("check", "modbench/FetchPsuh-v0")
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0
    assert "unknown task 'modbench/FetchPsuh-v0'" in result.stderr
    assert "Traceback" not in result.stderr


def test_unknown_command_exits_2():
    assert _run("frobnicate").returncode == 2


def test_train_writes_config_provenance_and_curve(tmp_path):
    out = tmp_path / "run"
    result = _run(
        "train", "--agent", "ddpg_her", "--task", "modbench/ToyReach-v0", "--epochs", "1", "--cycles", "1",
        "--updates-per-cycle", "2", "--test-episodes", "2", "--seed", "3", "--out", str(out),
        "--set", "hidden=[16, 16]",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    config = json.loads((out / "config.json").read_text())
    assert config["seed"] == 3 and config["settings"]["hidden"] == [16, 16]  # as asked
    assert config["resolved_settings"]["batch_size"] == 256 and config["threads"] == 1  # as it ran
    assert (config["scenario"], config["arm"], config["agent"]) == ("ToyReach-v0", "ddpg_her", "ddpg_her")
    recorded = json.loads((out / "provenance.json").read_text())
    assert recorded["packages"]["torch"].startswith("2.13.0")
    if Path("/proc/cpuinfo").exists():  # the processor beyond its model name, as Linux reports it
        assert re.fullmatch(r"\S+ family \d+ model \d+ stepping \d+, torch kernels \w+", recorded["cpu_id"])
    lines = (out / "curve.csv").read_text().splitlines()
    assert lines[0].startswith("epoch,env_steps,updates,wall_s,success_rate,mean_return,success/reach")
    assert len(lines) == 3  # header, epoch 0 (before training), epoch 1
    # one run format: DONE last, the log, no checkpoint left; the report reads the folder above it
    assert (out / "DONE").exists() and "finished: 2 evaluations" in (out / "log.txt").read_text()
    assert not (out / ".checkpoint").exists() and not (out / ".lock").exists()
    again = _run(*result.args[3:])
    assert again.returncode == 0 and "test success" in again.stdout  # finished: nothing is trained
    assert (out / "curve.csv").read_text().splitlines() == lines
    other = _run(*[a if a != "3" else "4" for a in result.args[3:]])  # another seed, the same --out
    assert other.returncode == 2 and "holds a finished run of another configuration" in other.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--agent", "ddgp_her"], "unknown agent 'ddgp_her'"),
        (["--task", "modbench/Nope-v0"], "unknown task"),
        (["--cycles", "0"], "must be >= 1"),
        (["--epochs", "-3"], "must be >= 0"),
        (["--set", "polyak=1.5"], "polyak"),
        (["--set", "learning_rat=0.1"], "bad setting"),
        (["--set", "oops"], "KEY=VALUE"),
        pytest.param(
            ["--device", "cuda"],
            "CUDA is not available",
            marks=pytest.mark.skipif(torch.cuda.is_available(), reason="a CUDA device is here"),
        ),  # fmt: skip
    ],
)
def test_train_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    base = {
        "--agent": "ddpg_her",
        "--task": "modbench/ToyReach-v0",
        "--epochs": "1",
        "--out": str(tmp_path / "r"),
    }
    argv = [part for flag, value in base.items() if flag not in args for part in (flag, value)]
    result = _run("train", *argv, *args)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr


def test_run_scenario_is_an_in_memory_matrix_with_a_jumpstart_table(tmp_path):
    results = tmp_path / "toy"
    budget = ["--epochs", "1", "--cycles", "1", "--updates-per-cycle", "2", "--test-episodes", "2"]
    argv = [
        "run",
        "--scenario",
        "toy-push",
        "--seeds",
        "0",
        *budget,
        "--results",
        str(results),
        "--workers",
        "2",
    ]
    first = _run(*argv)
    assert first.returncode == 0, first.stderr
    assert "mddpg-from-reach  reach_object" in first.stdout and "epoch-0 success" in first.stdout
    manifest = json.loads((results / "matrix.json").read_text())
    assert manifest["name"] == "toy-push" and manifest["budget"]["epochs"] == 1 and manifest["seeds"] == [0]
    again = _run(*argv)
    assert again.returncode == 0 and "0 run(s) finished, 7 already done (skipped)" in again.stdout
    assert "7 already finished; 2 worker(s), local backend" in again.stdout
    # a dry run of two seeds: seed 0 finished, seed 1 to run, estimated from seed 0's cost; nothing written
    before = sorted((p.relative_to(results), p.stat().st_mtime_ns) for p in results.rglob("*"))
    dry = _run(*argv[:4], "0", "1", *argv[5:], "--dry-run")
    assert dry.returncode == 0, dry.stderr
    lines = [
        line for line in dry.stdout.splitlines() if line.startswith("toy-push.") and ": budget" not in line
    ]
    assert len(lines) == 14 and sum(" finished " in line for line in lines) == 7
    assert all(" to run " in line and " min" in line for line in lines if ".seed1." in line)
    assert "7 finished, 7 to do; estimated CPU" in dry.stdout and '"batch_size": 256' in dry.stdout
    assert sorted((p.relative_to(results), p.stat().st_mtime_ns) for p in results.rglob("*")) == before


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run"], "name a matrix (file or profile) or --scenario NAME"),
        (["run", "smoke", "--scenario", "toy-push"], "not both or neither"),
        (["run", "smoke", "--epochs", "3"], "go with --scenario"),
        (["run", "--scenario", "toy-pull"], "unknown scenario 'toy-pull'"),
        (["run", "--scenario", "toy-push", "--cycles", "0"], "must be >= 1"),
    ],
)
def test_run_refuses_a_matrix_and_a_scenario_mixed_in_one_line(argv, message):
    result = _run(*argv)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and message in lines[0], result.stderr


def test_agents_lists_every_agent_with_its_settings_and_defaults(capsys):
    assert main(["agents"]) == 0
    out = capsys.readouterr().out
    for name in (
        "ddpg_her",
        "mddpg",
        "finetune",
        "mtl_onehot",
        "mtl_multihead",
        "reptile",
        "maml_fo",
        "sb3_ddpg_her",
    ):
        assert f"\n{name}: " in f"\n{out}"
    mddpg = out.split("\nmddpg: ")[1].split("\nmtl_multihead: ")[0]
    assert "transfer" in mddpg and "default 'hard'" in mddpg and "frozen           list[str]" in mddpg
    assert "meta_step" in out.split("\nreptile: ")[1].split("\nsb3_ddpg_her: ")[0]
    assert (
        "lr_actor" in out.split("DDPG settings of every agent")[1]
        and "default 0.001" in out.split("DDPG settings of every agent")[1]
    )
