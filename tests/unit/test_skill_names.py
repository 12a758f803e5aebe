"""Skill names are checked where a module names one: a stored module's descriptor (``repo ls``,
``similarity``, training from a repository) and the modules of a task given to ``register_task`` (a
plugin's task); decomposition files are checked in test_bad_input. And an M-DDPG arm that does not
set ``transfer`` says which stored module the default (hard) transfer copies, in its log and in the
dry run."""

import dataclasses
import json

import gymnasium
import numpy as np
import pytest

from modbench.cli import main
from modbench.core import decompose
from modbench.core.budget import Budget
from modbench.core.errors import ModbenchError, SpecError
from modbench.core.modules import Composer
from modbench.core.registry import register_task, task_ids, task_spec
from modbench.experiments.store import LOG_FILE
from modbench.learn.agents import make_agent
from modbench.mddpg.repository import SHIPPED, ModuleDescriptor, ModuleRepository, RepositoryError
from modbench.mddpg.similarity import rank
from modbench.mddpg.transfer import default_transfer_note

TASK = "modbench/ToyReach-v0"
#: the shipped decompositions' skills and skills.toml's
KNOWN = "known skills: " + ", ".join(sorted(decompose.known_skills()))


def _descriptor(skill: str, seed: int = 0) -> ModuleDescriptor:
    return ModuleDescriptor(
        task=TASK, module="reach", skill=skill, simulator="toy", robot="toy", features=("ee_pos",),
        achieved="ee_pos", subgoal="task_goal", obs_dim=3, goal_dim=3, action_dim=4, hidden=(8,), seed=seed,
        budget={}, env_steps=0, final_success=0.5, code_version={},
    )  # fmt: skip


@pytest.fixture
def misspelt_repo(tmp_path):
    """A user repository with one good module and one whose descriptor names the skill 'cary'."""
    repo = ModuleRepository(tmp_path / "repo")
    good = repo.save(_descriptor("reach", seed=0), {"actor.w": np.zeros(2, np.float32)})
    bad = repo.save(_descriptor("cary", seed=1), {"actor.w": np.zeros(2, np.float32)})
    return repo, good, bad


# --- module descriptors ----------------------------------------------------------------------------


def test_a_stored_module_naming_an_unknown_skill_is_refused_at_load(misspelt_repo):
    repo, good, bad = misspelt_repo
    assert repo.descriptor(good.id).skill == "reach"
    with pytest.raises(RepositoryError) as caught:
        repo.descriptor(bad.id)
    message = str(caught.value)
    assert f"{bad.id}/descriptor.json: skill: unknown skill 'cary'; {KNOWN}" in message
    assert "\n" not in message


def test_repo_ls_names_the_misspelt_descriptor_in_one_line_exit_2(misspelt_repo, capsys):
    repo, good, bad = misspelt_repo
    assert main(["repo", "ls", "--repo", str(repo.root)]) == 2
    out, err = capsys.readouterr()
    assert "1 module(s)" in out and good.id in out
    (line,) = err.strip().splitlines()
    assert bad.id in line and "unknown skill 'cary'" in line and KNOWN in line


def test_similarity_refuses_a_repository_with_a_misspelt_skill_in_one_line_exit_2(misspelt_repo, capsys):
    repo, _, bad = misspelt_repo
    assert main(["similarity", "modbench/ToyPush-v0", "--repo", str(repo.root)]) == 2
    out, err = capsys.readouterr()
    (line,) = err.strip().splitlines()
    assert bad.id in line and "skill: unknown skill 'cary'" in line and KNOWN in line
    assert "module 'reach_object'" not in out  # refused before anything is ranked


def test_the_dry_run_refuses_an_arm_whose_repository_holds_a_misspelt_skill(misspelt_repo):
    repo, _, bad = misspelt_repo
    agent = make_agent("mddpg", repo=str(repo.root))
    with pytest.raises(RepositoryError, match=f"{bad.id}.*unknown skill 'cary'"):
        agent.check_sources("modbench/ToyPush-v0")


def test_the_shipped_modules_name_known_skills():
    assert {d.skill for d in ModuleRepository(SHIPPED).descriptors()} <= decompose.known_skills()


# --- the modules of a registered task (a plugin's) ---------------------------------------------------


def _spec(task_id: str, skill: str):
    base = task_spec("modbench/ToyPush-v0")
    modules = (base.modules[0], dataclasses.replace(base.modules[1], skill=skill))
    return dataclasses.replace(base, id=task_id, modules=modules)


def test_register_task_refuses_a_module_with_an_unknown_skill_and_registers_nothing():
    task_id = "modbench-test/CaryPush-v0"
    with pytest.raises(SpecError) as caught:
        register_task(_spec(task_id, "cary"), "modbench.tasks.toy:ToyTask", {"task": "push"})
    assert str(caught.value).startswith(
        f"register_task: task {task_id!r}: modules[1] (push).skill: unknown skill 'cary'; {KNOWN}"
    )
    assert task_id not in task_ids() and task_id not in gymnasium.registry


def test_a_plugin_task_with_a_misspelt_skill_is_one_line_naming_the_plugin(tmp_path):
    from modbench.experiments.plugins import load_plugins

    plugin = tmp_path / "my_tasks.py"
    plugin.write_text(
        "import dataclasses\n"
        "from modbench.core.registry import register_task, task_spec\n"
        "base = task_spec('modbench/ToyReach-v0')\n"
        "module = dataclasses.replace(base.modules[0], skill='raech')\n"
        "spec = dataclasses.replace(base, id='mylab/RaechToy-v0', modules=(module,))\n"
        "register_task(spec, 'modbench.tasks.toy:ToyTask', {'task': 'reach'})\n"
    )
    with pytest.raises(ModbenchError) as caught:
        load_plugins(["my_tasks.py"], tmp_path, "--plugin")
    message = str(caught.value)
    assert message.startswith("--plugin: plugin 'my_tasks.py'") and "\n" not in message
    assert "modules[0] (reach).skill: unknown skill 'raech'" in message and KNOWN in message
    assert "mylab/RaechToy-v0" not in task_ids()


def test_a_skill_registered_first_is_accepted(monkeypatch):
    monkeypatch.setattr(decompose, "_SKILLS", set(decompose.known_skills()))  # this test's skill stays here
    decompose.register_skills(["wipe"])
    task_id = "modbench-test/WipePush-v0"
    register_task(_spec(task_id, "wipe"), "modbench.tasks.toy:ToyTask", {"task": "push"})
    assert task_spec(task_id).modules[1].skill == "wipe"


# --- the default transfer, said -------------------------------------------------------------------------

TOY_PUSH = "modbench/ToyPush-v0"
TINY = Budget(epochs=1, cycles=1, updates_per_cycle=2, test_episodes=2)


def _expected_notes(**settings):
    """What the default hard transfer copies into each module of ToyPush, from the ranking itself."""
    agent = make_agent("mddpg", **settings)
    spec, stored = task_spec(TOY_PUSH), ModuleRepository(SHIPPED).descriptors()
    notes = {}
    for view in Composer(spec).views:
        usable = [m for m in rank(spec, view.spec, view.obs_dim, agent.config.hidden, stored) if m.compatible]
        best = usable[0] if usable else None
        notes[view.spec.name] = default_transfer_note(view.spec.name, best, SHIPPED)
    return notes


def test_an_arm_without_transfer_says_which_module_hard_transfer_copies():
    notes = _expected_notes()
    assert notes["reach_object"].startswith(
        "transfer not set: hard transfer copies modbench/ToyReach-v0:reach (ToyReach-v0.reach.seed0) "
        "into reach_object (similarity "
    )
    assert make_agent("mddpg").plan_notes(TOY_PUSH) == list(notes.values())
    # a module that sources names is not hard-transferred; an arm that sets transfer is not told
    sources = {"reach_object": "modbench/ToyReach-v0:reach"}
    assert make_agent("mddpg", sources=sources).plan_notes(TOY_PUSH) == [notes["push"]]
    for transfer in ("hard", "none", "soft"):
        assert make_agent("mddpg", transfer=transfer).plan_notes(TOY_PUSH) == []


STUDY = """name = "notes"
seeds = [0]
[budget]
epochs = 1
cycles = 1
updates_per_cycle = 2
test_episodes = 2

[scenario.toy]
target = "modbench/ToyPush-v0"

[[scenario.toy.arm]]
name = "mddpg-xyz"
agent = "mddpg"

[[scenario.toy.arm]]
name = "mddpg-hard"
agent = "mddpg"
settings = { transfer = "hard" }
"""


def test_the_dry_run_says_what_an_arm_without_transfer_copies(tmp_path, capsys):
    (tmp_path / "study.toml").write_text(STUDY)
    results = tmp_path / "results"
    assert main(["run", str(tmp_path / "study.toml"), "--dry-run", "--results", str(results)]) == 0
    out = capsys.readouterr().out
    said = [line for line in out.splitlines() if "transfer not set" in line]
    assert said == [f"mddpg-xyz (scenario toy): {note}" for note in _expected_notes().values()]
    assert not results.exists()  # a dry run writes nothing


def test_the_runs_log_says_what_the_default_transfer_copied(tmp_path):
    from modbench.experiments.matrix import train_spec
    from modbench.experiments.runner import run_one

    spec = train_spec("mddpg", {"batch_size": 16}, TOY_PUSH, TINY, 0)  # the shipped modules' 3x256
    run_one(spec, tmp_path / "run", None, **spec.config())
    log = (tmp_path / "run" / LOG_FILE).read_text()
    notes = _expected_notes()
    for note in notes.values():
        assert note in log
    # it says what the run did: run_info.json records the same source
    info = json.loads((tmp_path / "run" / "run_info.json").read_text())
    (reach,) = [c for c in info["transfer"] if c["module"] == "reach_object"]
    assert reach["mode"] == "hard" and reach["sources"][0][0] == "ToyReach-v0.reach.seed0"
    assert f"(similarity {reach['similarity']:.2f})" in notes["reach_object"]


def test_repo_ls_knows_the_skill_a_plugin_registers(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(decompose, "_SKILLS", set(decompose.known_skills()))  # the plugin's skill stays here
    repo = ModuleRepository(tmp_path / "repo")
    stored = repo.save(_descriptor("sweep"), {"actor.w": np.zeros(2, np.float32)})
    assert main(["repo", "ls", "--repo", str(repo.root)]) == 2
    assert "unknown skill 'sweep'" in capsys.readouterr().err
    plugin = tmp_path / "sweep_skill.py"
    plugin.write_text(
        "import dataclasses\n"
        "from modbench.core.decompose import register_skills\n"
        "from modbench.core.registry import register_task, task_spec\n"
        "register_skills(['sweep'])\n"
        "base = task_spec('modbench/ToyReach-v0')\n"
        "module = dataclasses.replace(base.modules[0], skill='sweep')\n"
        "spec = dataclasses.replace(base, id='mylab/SweepToy-v0', modules=(module,))\n"
        "register_task(spec, 'modbench.tasks.toy:ToyTask', {'task': 'reach'})\n"
    )
    monkeypatch.chdir(tmp_path)
    assert main(["repo", "ls", "--repo", str(repo.root), "--plugin", "sweep_skill.py"]) == 0
    assert stored.id in capsys.readouterr().out
