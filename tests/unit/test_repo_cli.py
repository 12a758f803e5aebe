"""The repository and similarity commands, on a repository of toy modules."""

import subprocess
import sys

import pytest

from modbench.agents import Budget, make_agent

TINY = Budget(epochs=1, cycles=1, updates_per_cycle=2, test_episodes=2)


@pytest.fixture(scope="module")
def repo(tmp_path_factory):
    root = tmp_path_factory.mktemp("repo")
    for task in ("modbench/ToyReach-v0", "modbench/ToyPush-v0"):
        make_agent("mddpg", transfer="none", save_to=str(root), hidden=(16, 16)).train(task, TINY, seed=0)
    return root


def _run(*args):
    return subprocess.run(
        [sys.executable, "-m", "modbench", *args], capture_output=True, text=True, timeout=120
    )


def test_repo_ls_lists_modules_with_their_descriptors(repo):
    result = _run("repo", "ls", "--repo", str(repo))
    assert result.returncode == 0, result.stderr
    assert "3 module(s)" in result.stdout
    line = next(line for line in result.stdout.splitlines() if line.startswith("ToyReach-v0.reach.seed0"))
    assert "modbench/ToyReach-v0" in line and "ee_pos+ee_velp" in line


def test_repo_show_verifies_and_rm_removes(repo, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(repo, copy)
    shown = _run("repo", "show", "ToyReach-v0.reach.seed0", "--repo", str(copy))
    assert shown.returncode == 0 and "sha256 verified" in shown.stdout
    assert _run("repo", "rm", "ToyReach-v0.reach.seed0", "--repo", str(copy)).returncode == 0
    assert not (copy / "ToyReach-v0.reach.seed0").exists()
    missing = _run("repo", "show", "ToyReach-v0.reach.seed0", "--repo", str(copy))
    assert missing.returncode == 2 and "no module 'ToyReach-v0.reach.seed0'" in missing.stderr


def test_similarity_ranks_stored_modules_for_each_module(repo):
    result = _run(
        "similarity", "modbench/ToyPush-v0", "--repo", str(repo), "--probe", "2", "--hidden", "16", "16"
    )
    assert result.returncode == 0, result.stderr
    out = result.stdout
    reach_part = out.split("module 'push'")[0]
    assert "ToyReach-v0.reach.seed0" in reach_part and "compatible" in reach_part
    assert "ToyPush-v0.reach_object" not in reach_part  # a task never transfers from itself
    assert "incompatible: skill 'reach' is not 'push'" in out.split("module 'push'")[1]
