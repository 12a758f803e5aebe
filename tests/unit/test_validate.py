"""User values are checked by type in one place: one line naming the key and what was expected."""

import json
import os
import subprocess
import sys

import pytest

from modbench.core.budget import Budget
from modbench.core.errors import ModbenchError
from modbench.core.validate import check_device, checked
from modbench.learn.agents import make_agent
from modbench.learn.ddpg import DDPGConfig
from modbench.mddpg.repository import SHIPPED, ModuleRepository


@pytest.mark.parametrize(
    ("value", "hint", "expected"),
    [(1e6, int, 1_000_000), (3, float, 3.0), ([1, 2], tuple[int, ...], (1, 2)), (None, str | None, None),
     ({"a": "b"}, dict[str, str], {"a": "b"}), (("x",), list[str], ["x"]), (True, bool, True)],
)  # fmt: skip
def test_checked_accepts_what_people_naturally_write(value, hint, expected):
    assert checked(value, hint, "k") == expected


@pytest.mark.parametrize(
    ("value", "hint"),
    [(True, int), (1.5, int), ("no", bool), (1, bool), (float("nan"), float), ("0.5", float),
     ([1.5], tuple[int, ...]), ({"a": 1}, dict[str, str]), (7, str), (float("inf"), int)],
)  # fmt: skip
def test_checked_refuses_what_python_would_let_through(value, hint):
    with pytest.raises(ModbenchError, match=r"^where(\[0\]|\.a)?: expected"):
        checked(value, hint, "where")


def test_configs_budgets_and_agents_check_their_types():
    assert DDPGConfig(buffer_size=1e6).buffer_size == 1_000_000  # type: ignore[arg-type]
    with pytest.raises(ModbenchError, match="ddpg config: hidden\\[0\\]: expected an integer, got 1.5"):
        DDPGConfig(hidden=(1.5,))  # type: ignore[arg-type]
    with pytest.raises(ModbenchError, match="budget: epochs: expected an integer, got True"):
        Budget(epochs=True)
    with pytest.raises(ModbenchError, match="budget: stop_at_success: expected a number or none, got '0.6'"):
        Budget(stop_at_success="0.6")  # type: ignore[arg-type]
    with pytest.raises(ModbenchError, match="force: expected true or false or a list of strings, got 'no'"):
        make_agent("mddpg", force="no")
    for device in ("bogus", 7, "cpu:1", "cuda:x"):
        with pytest.raises(ModbenchError, match="device"):
            make_agent("ddpg_her", device=device)
    assert check_device("cuda:1") == "cuda:1"


def _modbench(*args, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "modbench", *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--device", "bogus"], "unknown device 'bogus'"),
        (["--set", "device=7"], "device: expected a string, got 7"),
        (["--set", "hidden=[1.5]"], "hidden[0]: expected an integer, got 1.5"),
        (["--set", "buffer_size=1e15"], "GiB, more than this machine's"),
        (["--seed", str(2**64)], "a seed lies in [0, 2**63 - 1]"),
        (["--set", "force=no"], "force: expected true or false"),
        (["--set", "repo=/no/such/repo", "--set", "transfer=hard"], "repo '/no/such/repo' is not a folder"),
    ],
)
def test_train_refuses_bad_settings_in_one_line(tmp_path, args, message):
    agent = "ddpg_her" if args[0] == "--device" or "hidden" in args[1] or "buffer" in args[1] else "mddpg"
    result = _modbench("train", "--agent", agent, "--task", "modbench/ToyPush-v0", "--epochs", "1",
                       "--cycles", "1", "--out", str(tmp_path / "run"), *args)  # fmt: skip
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in result.stderr


def test_repo_commands_refuse_a_missing_repository_and_odd_entries(tmp_path):
    missing = _modbench("repo", "ls", "--repo", str(tmp_path / "typo"))
    assert missing.returncode == 2 and "no such module repository" in missing.stderr
    repo = tmp_path / "repo"
    for name, edit in (("fifo", "fifo"), ("latin", "latin"), ("success", "success")):
        entry = repo / f"{name}"
        entry.mkdir(parents=True)
        source = ModuleRepository(SHIPPED).descriptor("ToyReach-v0.reach.seed0").to_json()
        if edit == "fifo":
            os.mkfifo(entry / "descriptor.json")
        elif edit == "latin":
            (entry / "descriptor.json").write_bytes(json.dumps(source).encode().replace(b"toy", b"t\xe9y"))
        else:
            (entry / "descriptor.json").write_text(json.dumps({**source, "final_success": "high"}))
        result = _modbench("repo", "show", name, "--repo", str(repo), timeout=30)
        assert result.returncode == 2, (name, result.stderr)
        assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr
