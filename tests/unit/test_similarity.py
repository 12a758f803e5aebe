"""The similarity ranking, pinned on hand-made descriptors: graded skills, the simulator first."""

import dataclasses

import pytest

from modbench.core.errors import SpecError
from modbench.core.spec import ALL_FEATURES, REACH_FEATURES, ModuleSpec, TaskSpec, chain_edges
from modbench.mddpg.repository import ModuleDescriptor
from modbench.mddpg.similarity import (
    WEIGHTS,
    descriptor_similarity,
    load_skill_relatedness,
    rank,
    shipped_relatedness,
)

OBJECT_FEATURES = (
    "ee_pos", "object_pos", "object_rel_pos", "gripper_state", "object_rot", "object_velp", "object_velr",
    "ee_velp", "gripper_vel",
)  # fmt: skip


def _stored(task, module, skill, simulator="gymnasium-robotics", robot="fetch", features=OBJECT_FEATURES,
            subgoal="task_goal", achieved="object_pos"):  # fmt: skip
    return ModuleDescriptor(
        task=task, module=module, skill=skill, simulator=simulator, robot=robot, features=features,
        achieved=achieved, subgoal=subgoal, obs_dim=0, goal_dim=3, action_dim=4, hidden=(16,), seed=0,
        budget={}, env_steps=0, final_success=0.0, code_version={},
    )  # fmt: skip


FETCH = [
    _stored("modbench/FetchReach-v0", "reach", "reach", features=REACH_FEATURES, achieved="ee_pos"),
    _stored(
        "modbench/FetchPush-v0",
        "reach_object",
        "reach",
        features=REACH_FEATURES,
        subgoal="object_pos",
        achieved="ee_pos",
    ),  # fmt: skip
    _stored("modbench/FetchPush-v0", "push", "push"),
    _stored("modbench/FetchPickAndPlace-v0", "carry", "carry"),
]
TOY_REACH = _stored(
    "modbench/ToyReach-v0", "reach", "reach", "toy", "point", REACH_FEATURES, achieved="ee_pos"
)
METAWORLD_PUSH = _stored("modbench/MetaWorldPush-v0", "push", "push", "metaworld", "sawyer")


def _fetch_task(task_id, *modules):
    return TaskSpec(
        id=task_id, simulator="gymnasium-robotics", robot="fetch", max_episode_steps=50,
        features=ALL_FEATURES, distance_threshold=0.05, modules=modules, edges=chain_edges(modules),
    )  # fmt: skip


REACH_OBJECT = ModuleSpec("reach_object", "reach", REACH_FEATURES, "ee_pos", "object_pos")
SLIDE_TASK = _fetch_task(
    "modbench/FetchSlide-v0",
    REACH_OBJECT,
    ModuleSpec("slide", "slide", OBJECT_FEATURES, "object_pos", "task_goal"),
)


def _ranked_ids(task, module, stored):
    return [m.descriptor.id for m in rank(task, module, 2, (16,), stored)]


def test_the_shipped_relatedness_grades_skills_and_is_symmetric():
    related = shipped_relatedness()
    assert related("reach", "reach") == related("slide", "slide") == 1.0
    assert related("push", "slide") == related("slide", "push") > related("carry", "push") > 0
    assert related("carry", "slide") < related("push", "slide")
    assert related("reach", "push") == related("reach", "carry") == 0.0


def test_a_slide_module_ranks_push_above_carry_by_relatedness_not_by_name():
    # by name alone FetchPickAndPlace sorts before FetchPush: the old binary skill test tied them
    ranked = _ranked_ids(SLIDE_TASK, SLIDE_TASK.modules[1], FETCH)
    assert ranked[:2] == ["FetchPush-v0.push.seed0", "FetchPickAndPlace-v0.carry.seed0"]
    assert set(ranked[2:]) == {"FetchReach-v0.reach.seed0", "FetchPush-v0.reach_object.seed0"}


def test_a_reach_module_ranks_reach_modules_first_and_the_same_sub_goal_highest():
    ranked = _ranked_ids(SLIDE_TASK, REACH_OBJECT, FETCH)
    assert ranked[:2] == ["FetchPush-v0.reach_object.seed0", "FetchReach-v0.reach.seed0"]


@pytest.mark.parametrize("target_module", [REACH_OBJECT, SLIDE_TASK.modules[1]], ids=["reach", "slide"])
def test_a_module_of_another_simulator_ranks_below_every_module_of_the_targets_simulator(target_module):
    ranked = rank(SLIDE_TASK, target_module, 2, (16,), [TOY_REACH, METAWORLD_PUSH, *FETCH])
    assert [m.descriptor.simulator for m in ranked[:4]] == ["gymnasium-robotics"] * 4
    assert min(m.score for m in ranked[:4]) > max(m.score for m in ranked[4:])
    # even a point-mass reach module with the same features, sub-goal and achieved goal
    toy = descriptor_similarity(
        SLIDE_TASK, REACH_OBJECT, dataclasses.replace(TOY_REACH, subgoal="object_pos")
    )
    assert toy < WEIGHTS["simulator"] <= min(m.score for m in ranked[:4])


def test_graded_skills_change_the_score_by_the_skill_weight_times_the_relatedness():
    push, carry = FETCH[2], FETCH[3]
    slide = SLIDE_TASK.modules[1]
    difference = descriptor_similarity(SLIDE_TASK, slide, push) - descriptor_similarity(
        SLIDE_TASK, slide, carry
    )
    related = shipped_relatedness()
    assert difference == pytest.approx(
        WEIGHTS["skill"] * (related("push", "slide") - related("carry", "slide"))
    )


@pytest.mark.parametrize(
    "text, message",
    [
        ("[[related]]\nskills = ['push']\nrelatedness = 0.5\n", "a list of two skill names"),
        ("[[related]]\nskills = ['push', 'push']\nrelatedness = 0.5\n", "twice"),
        ("[[related]]\nskills = ['push', 'slide']\nrelatedness = 1.5\n", "in [0, 1]"),
        ("[[related]]\nskills = ['push', 'slide']\nrelatedness = true\n", "in [0, 1]"),
        (
            "[[related]]\nskills = ['push', 'slide']\nrelatedness = 0.5\nweight = 1\n",
            "unknown key(s) ['weight']",
        ),
        (
            "[[related]]\nskills = ['push', 'slide']\nrelatedness = 0.5\n"
            "[[related]]\nskills = ['slide', 'push']\nrelatedness = 0.4\n",
            "declared twice",
        ),  # fmt: skip
        ("[related\n", "not valid TOML"),
        ("skill = 1\n", "unknown key(s) ['skill']"),
    ],
)
def test_a_malformed_skill_file_is_refused_with_one_line_naming_it(tmp_path, text, message):
    path = tmp_path / "skills.toml"
    path.write_text(text)
    with pytest.raises(SpecError) as error:
        load_skill_relatedness(path)
    assert message in str(error.value) and str(path) in str(error.value) and "\n" not in str(error.value)
