"""Decompositions as data: the shipped file, user files, bad files, and what a decomposition changes."""

from pathlib import Path

import numpy as np
import pytest

from modbench.cli import main
from modbench.core.budget import Budget
from modbench.core.decompose import decomposed, resolve, shipped
from modbench.core.episodes import Episode
from modbench.core.errors import ModbenchError, SpecError, UnknownNameError
from modbench.core.modules import BEHIND_OBJECT_OFFSET, Composer, ModuleView, object_between_fingers
from modbench.core.registry import task_ids, task_spec
from modbench.core.spec import ALL_FEATURES, REACH_FEATURES
from modbench.experiments.matrix import load_matrix
from modbench.learn.agents import make_agent
from modbench.learn.training import handover_behind
from modbench.mddpg.agent import ModularController
from modbench.mddpg.repository import SHIPPED, ModuleRepository

PUSH = task_spec("modbench/ToyPush-v0")
FETCH_PUSH = task_spec("modbench/FetchPush-v0")
FETCH_PNP = task_spec("modbench/FetchPickAndPlace-v0")

USER_FILE = (Path(__file__).parent / "data" / "near.toml").read_text(encoding="utf-8")


def _toy_obs(ee, puck):
    ee, puck = np.asarray(ee, float), np.asarray(puck, float)
    return np.concatenate([ee, puck, puck - ee, np.zeros(3), np.zeros(3)])


def test_every_shipped_task_starts_with_its_centre_decomposition():
    from modbench.tasks import FETCH_TASKS, METAWORLD_TASKS, ROBOSUITE_TASKS, TOY_TASKS

    shipped_ids = [
        s.id for tasks in (FETCH_TASKS, METAWORLD_TASKS, ROBOSUITE_TASKS, TOY_TASKS) for s in tasks.values()
    ]
    assert len(shipped_ids) == 16 and set(shipped_ids) <= set(task_ids())
    for task_id in shipped_ids:
        spec = task_spec(task_id)
        assert spec.decomposition == "centre"
        assert shipped().names(task_id)[0] == "centre"
        assert spec.modules == shipped().modules(task_id, "centre")


def test_centre_is_the_thesis_reading_reach_the_object_centre_then_manipulate():
    reach, push = FETCH_PUSH.modules
    assert (reach.name, reach.skill, reach.features, reach.subgoal) == (
        "reach_object", "reach", REACH_FEATURES, "object_pos",
    )  # fmt: skip
    assert (reach.success_threshold, reach.handover, reach.handover_threshold) == (
        0.05,
        "subgoal_reached",
        0.05,
    )
    assert (push.name, push.features, push.achieved, push.subgoal) == (
        "push",
        ALL_FEATURES,
        "object_pos",
        "task_goal",
    )
    assert FETCH_PUSH.edges == (("reach_object", "push"),)


def test_push_and_pick_and_place_ship_their_side_specific_decompositions():
    for task_id in ("modbench/FetchPush-v0", "modbench/MetaWorldPush-v0", "modbench/RobosuitePush-v0",
                    "modbench/FetchSlide-v0"):  # fmt: skip
        behind = decomposed(task_spec(task_id), "behind").modules[0]
        assert (behind.subgoal, behind.handover_threshold) == ("behind_object", 0.03)
    for task_id in ("modbench/FetchPickAndPlace-v0", "modbench/MetaWorldPickPlace-v0",
                    "modbench/RobosuitePickAndPlace-v0"):  # fmt: skip
        assert decomposed(task_spec(task_id), "grasp-fingers").modules[0].handover == "object_between_fingers"
        grasp = decomposed(task_spec(task_id), "grasp").modules[0]
        assert (grasp.handover, grasp.handover_threshold) == ("subgoal_reached", 0.02)


def test_a_decomposition_replaces_only_the_modules_and_records_its_name():
    behind = decomposed(FETCH_PUSH, "behind")
    assert behind.decomposition == "behind"
    assert (behind.id, behind.features, behind.max_episode_steps) == (
        FETCH_PUSH.id, FETCH_PUSH.features, FETCH_PUSH.max_episode_steps,
    )  # fmt: skip
    assert decomposed(FETCH_PUSH, None) is FETCH_PUSH


def test_an_unknown_decomposition_names_the_choices():
    with pytest.raises(UnknownNameError, match="centre, behind, handback"):
        decomposed(FETCH_PUSH, "grasp")


def test_a_user_file_is_read_by_path_and_by_path_and_name(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(USER_FILE)
    spec = decomposed(PUSH, str(path))
    assert spec.module_names == ("approach", "shove") and spec.decomposition == "near"
    assert resolve(PUSH.id, f"{path}:near").name == "near"
    with pytest.raises(SpecError, match="no decomposition 'far'"):
        resolve(PUSH.id, f"{path}:far")
    with pytest.raises(SpecError, match="no decomposition for modbench/FetchPush-v0"):
        resolve(FETCH_PUSH.id, str(path))


EDGE = 'tasks = ["modbench/ToyPush-v0"]\nedges = [["approach", "nowhere"]]'
BAD_FILES = {
    "unknown sub-goal": (
        ('subgoal = "object_pos"', 'subgoal = "elsewhere"'),
        r"module\[0\].*unknown subgoal",
    ),
    "unknown feature set": (('features = "reach"', 'features = "fingers"'), r"module\[0\].features: unknown"),
    "misspelt key": (('skill = "reach"', 'skil = "reach"'), r"module\[0\]: unknown key\(s\) \['skil'\]"),
    "edge to a missing module": (
        ('tasks = ["modbench/ToyPush-v0"]', EDGE),
        "edges: edge 'approach' -> 'nowhere' names a module that is not declared",
    ),
    "a feature the task lacks": (
        ('subgoal = "task_goal"', 'subgoal = "task_goal"\nhandover = "object_between_fingers"'),
        r"feature\(s\) \['gripper_state'\] the task does not provide",
    ),
    "not TOML": (("[[decomposition]]", "[[decomposition]"), "not valid TOML"),
}


@pytest.mark.parametrize(("edit", "message"), BAD_FILES.values(), ids=BAD_FILES.keys())
def test_a_malformed_decomposition_names_the_file_and_the_key(tmp_path, edit, message):
    path = tmp_path / "bad.toml"
    path.write_text(USER_FILE.replace(*edit, 1))
    with pytest.raises(SpecError, match=message) as error:
        decomposed(PUSH, str(path))
    assert str(path) in str(error.value)


def test_cli_lists_decompositions_and_refuses_a_bad_file_in_one_line(tmp_path, capsys):
    assert main(["decompositions", "modbench/FetchPush-v0"]) == 0
    out = capsys.readouterr().out
    assert "behind" in out and "behind_object" in out and "hands over to push" in out
    path = tmp_path / "bad.toml"
    path.write_text(USER_FILE.replace('achieved = "ee_pos"', 'achieved = "ee_velocity"'))
    assert main(["decompositions", "--file", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and "achieved" in err[0]
    assert main(["train", "--agent", "mddpg", "--task", PUSH.id, "--epochs", "1", "--cycles", "1",
                 "--set", f"decomposition={path}", "--out", str(tmp_path / "run")]) == 2  # fmt: skip
    assert not (tmp_path / "run").exists()


def test_a_matrix_with_a_bad_decomposition_is_refused_before_anything_runs(tmp_path):
    scenario = tmp_path / "m.toml"
    scenario.write_text('scenarios = ["toy-push"]\nsettings = { decomposition = "sideways" }\n')
    message = (  # one line naming the matrix, the arm and where the setting comes from
        r"m\.toml: scenario toy-push, arm mddpg-from-reach \(\[settings\]\): "
        "decomposition 'sideways': unknown decomposition of modbench/ToyPush-v0 'sideways'"
    )
    with pytest.raises(ModbenchError, match=message):
        load_matrix(str(scenario))


def test_object_between_fingers_needs_the_object_in_the_span_and_at_the_fingers_height():
    layout = Composer(FETCH_PNP).layout
    obs = np.zeros((4, layout.size))
    rel, fingers = layout.slice("object_rel_pos"), layout.slice("gripper_state")
    obs[:, fingers] = [[0.04, 0.04], [0.04, 0.04], [0.01, 0.01], [0.04, 0.04]]
    obs[:, rel] = [[0.02, 0.02, 0.0], [0.0, 0.0, 0.03], [0.02, 0.0, 0.0], [0.0, 0.05, 0.0]]
    # inside; too low under the fingertips; fingers closed to 0.02 m; outside the 0.08 m span
    np.testing.assert_array_equal(object_between_fingers(layout, obs, 0.02), [True, False, False, False])


def test_the_grasp_fingers_reach_module_hands_over_only_with_the_object_between_the_fingers():
    spec = decomposed(FETCH_PNP, "grasp-fingers")
    view = ModuleView(spec, spec.modules[0])
    layout = Composer(spec).layout
    obs = np.zeros(layout.size)
    obs[layout.slice("gripper_state")] = [0.04, 0.04]
    obs[layout.slice("object_rel_pos")] = [0.0, 0.0, 0.04]  # 4 cm below: centre hands over, grasp-fingers not
    assert not view.hands_over(obs, np.zeros(3))
    assert ModuleView(FETCH_PNP, FETCH_PNP.modules[0]).hands_over(obs, np.zeros(3))


def test_behind_hands_over_at_the_pre_push_point_not_at_the_object():
    spec = decomposed(PUSH, "behind")
    composer = Composer(spec)
    goal = np.array([0.5, 0.9, 0.0])
    at_object = _toy_obs([0.5, 0.48, 0], [0.5, 0.5, 0])
    behind = _toy_obs([0.5, 0.5 - BEHIND_OBJECT_OFFSET + 0.01, 0], [0.5, 0.5, 0])
    assert composer.reset(at_object, goal) == 0
    assert composer.step(behind, goal) == 1


def test_handback_returns_control_after_the_object_is_lost_for_k_steps():
    spec = decomposed(PUSH, "handback")
    steps = spec.module("push").handback_steps
    composer = Composer(spec)
    goal = np.array([0.5, 0.9, 0.0])
    assert composer.reset(_toy_obs([0.5, 0.45, 0], [0.5, 0.5, 0]), goal) == 1
    far = _toy_obs([0.1, 0.1, 0], [0.5, 0.5, 0])
    assert [composer.step(far, goal) for _ in range(steps)] == [1] * (steps - 1) + [0]
    assert Composer(PUSH).reset(far, goal) == 0  # centre has no hand-back: it never returns
    centre = Composer(PUSH)
    centre.reset(_toy_obs([0.5, 0.45, 0], [0.5, 0.5, 0]), goal)
    assert [centre.step(far, goal) for _ in range(steps + 2)] == [1] * (steps + 2)


def _episode(active):
    t = len(active) - 1
    obs = np.stack([_toy_obs([0.1 * i, 0, 0], [0.5, 0.5, 0]) for i in range(t + 1)])
    goals = np.tile([0.5, 0.9, 0.0], (t + 1, 1))
    return Episode(obs, obs[:, 3:6], goals, np.zeros((t, 4)), np.array(active), np.zeros(t), False)


def test_a_module_that_acts_twice_gets_two_segments_and_a_frozen_module_none():
    spec = decomposed(PUSH, "handback")
    views = Composer(spec).views
    episode = _episode([0, 0, 1, 1, 0, 1, 1])
    segments = ModularController(views, [None, None]).segments(episode)  # type: ignore[list-item]
    assert [(m, len(s.actions)) for m, s in segments] == [(0, 2), (1, 2), (0, 1), (1, 1)]
    frozen = ModularController(views, [None, None], frozenset({0})).segments(episode)  # type: ignore[list-item]
    assert [m for m, _ in frozen] == [1, 1]


def test_handover_side_is_behind_when_the_gripper_is_on_the_far_side_from_the_goal():
    composer = Composer(PUSH)
    goal = [0.5, 0.9, 0.0]
    for ee, expected in (([0.5, 0.4, 0], True), ([0.5, 0.6, 0], False)):
        obs = np.stack([_toy_obs(ee, [0.5, 0.5, 0])] * 2)
        episode = Episode(obs, obs[:, 3:6], np.array([goal, goal]), np.zeros((1, 4)), np.array([0, 1]),
                          np.zeros(1), False)  # fmt: skip
        assert handover_behind(episode, composer) == {"reach_object": expected}


def test_a_frozen_transferred_module_is_never_updated(tmp_path):
    budget = Budget(epochs=1, cycles=2, updates_per_cycle=3, test_episodes=2)
    agent = make_agent(
        "mddpg", transfer="none", sources={"reach_object": "modbench/ToyReach-v0:reach"},
        frozen=["reach_object"], decomposition="behind", save_to=str(tmp_path / "repo"),
    )  # fmt: skip
    agent.train(PUSH.id, budget, seed=0)
    assert agent.run_info()["decomposition"] == "behind"
    assert agent.run_info()["transfer"][0]["mode"] == "source"
    # the budgets table compares this with the baselines' source pre-training
    assert agent.run_info()["pretraining"]["source_modules"] == {"ToyReach-v0.reach.seed0": 5000}
    saved = ModuleRepository(tmp_path / "repo")
    reach = saved.load("ToyPush-v0.reach_object.seed0")
    assert reach.descriptor.decomposition == "behind" and reach.descriptor.subgoal == "behind_object"
    source = ModuleRepository(SHIPPED).load("ToyReach-v0.reach.seed0").tensors
    assert set(reach.tensors) == set(source)
    for name, value in source.items():
        np.testing.assert_array_equal(reach.tensors[name], value, err_msg=name)
    push = saved.load("ToyPush-v0.push.seed0").tensors  # the learning module did learn
    fresh = make_agent("mddpg", transfer="none", decomposition="behind", save_to=str(tmp_path / "fresh"))
    fresh.train(PUSH.id, Budget(epochs=0, test_episodes=1), seed=0)
    untrained = ModuleRepository(tmp_path / "fresh").load("ToyPush-v0.push.seed0").tensors
    assert any(not np.array_equal(push[n], untrained[n]) for n in push)


def test_frozen_must_name_modules_of_the_task():
    with pytest.raises(ModbenchError, match="frozen names unknown module"):
        make_agent("mddpg", frozen=["nothing"]).train(PUSH.id, Budget(epochs=0, test_episodes=1), seed=0)
