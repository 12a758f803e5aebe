"""The repository and similarity commands, on a repository of toy modules."""

import subprocess
import sys

import pytest

from modbench.core.budget import Budget
from modbench.learn.agents import make_agent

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
    assert "with force only: skill 'reach' is not 'push'" in out.split("module 'push'")[1]
    assert "mean of similarity and probe" in out  # the probe is folded into the ranking


def test_a_probed_ranking_sorts_by_the_mean_of_similarity_and_probe(repo):
    from modbench.mddpg.repository import ModuleRepository
    from modbench.mddpg.similarity import Match, probed_ranking

    first, second = ModuleRepository(repo).descriptors()[:2]  # two stored modules
    # the first is more similar by its descriptor, but only the second's actor succeeds zero-shot
    ranked = probed_ranking([Match(first, 0.9, ()), Match(second, 0.6, ())], [0.0, 1.0])
    assert [m.descriptor.id for m in ranked] == [second.id, first.id]
    assert [m.score for m in ranked] == [0.8, 0.45] and [m.probe_success for m in ranked] == [1.0, 0.0]


@pytest.mark.parametrize("entry_id", ["..", ".", ".hidden", "../inner"])
def test_repo_rm_refuses_ids_that_point_outside_or_at_the_repository(repo, tmp_path, entry_id):
    import shutil

    outer = tmp_path / "outer"
    shutil.copytree(repo, outer / "inner" / "repo")
    (outer / "keep.txt").write_text("a user's file")
    result = _run("repo", "rm", entry_id, "--repo", str(outer / "inner" / "repo"))
    assert result.returncode == 2 and "invalid module id" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert (outer / "keep.txt").exists() and len(list((outer / "inner" / "repo").iterdir())) == 3


def test_repo_rm_refuses_a_symlinked_entry_and_an_entry_with_foreign_files(repo, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(repo, copy)
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(copy / "ToyReach-v0.reach.seed0", elsewhere)
    (copy / "Linked-v0.reach.seed0").symlink_to(elsewhere, target_is_directory=True)
    linked = _run("repo", "rm", "Linked-v0.reach.seed0", "--repo", str(copy))
    assert linked.returncode == 2 and "symbolic link" in linked.stderr
    assert (elsewhere / "descriptor.json").exists()
    (copy / "ToyPush-v0.push.seed0" / "notes.txt").write_text("mine")
    foreign = _run("repo", "rm", "ToyPush-v0.push.seed0", "--repo", str(copy))
    assert foreign.returncode == 2 and "unexpected file" in foreign.stderr
    assert (copy / "ToyPush-v0.push.seed0" / "notes.txt").exists()
