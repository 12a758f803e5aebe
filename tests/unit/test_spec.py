import dataclasses

import pytest

from modbench.core.errors import SpecError, UnknownNameError
from modbench.core.registry import task_spec
from modbench.core.spec import ModuleSpec, TaskSpec

ARM = ("ee_pos", "ee_velp")
OBJ = ("ee_pos", "object_pos", "ee_velp")


def _modules():
    return (
        ModuleSpec("a", "reach", ARM, achieved="ee_pos", subgoal="object_pos"),
        ModuleSpec("b", "push", OBJ, achieved="object_pos", subgoal="task_goal"),
    )


def _task(**changes):
    base = TaskSpec(
        id="t",
        simulator="toy",
        robot="point",
        max_episode_steps=10,
        features=OBJ,
        distance_threshold=0.05,
        modules=_modules(),
        edges=(("a", "b"),),
    )
    return dataclasses.replace(base, **changes)


def test_valid_spec_and_successor():
    spec = _task()
    assert spec.module_names == ("a", "b")
    assert spec.successor("a") == "b" and spec.successor("b") is None
    with pytest.raises(UnknownNameError, match="choose one of: a, b"):
        spec.module("c")


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"edges": (("a", "b"), ("b", "a"))}, "cycle"),
        ({"edges": ()}, "not reachable"),
        ({"edges": (("a", "z"),)}, "unknown module"),
        ({"features": ARM}, "does not provide"),
        ({"max_episode_steps": 0}, "positive"),
        ({"modules": ()}, "at least one module"),
    ],
)
def test_inconsistent_specs_are_refused(changes, message):
    with pytest.raises(SpecError, match=message):
        _task(**changes)


def test_bad_module_specs_are_refused():
    with pytest.raises(SpecError, match="unknown subgoal"):
        ModuleSpec("a", "reach", ARM, achieved="ee_pos", subgoal="the_moon")
    with pytest.raises(SpecError, match="3-dim"):
        ModuleSpec("a", "reach", ARM, achieved="gripper_state", subgoal="task_goal")
    with pytest.raises(SpecError, match="unknown handover"):
        ModuleSpec("a", "reach", ARM, achieved="ee_pos", subgoal="task_goal", handover="telepathy")


def test_registered_fetch_modules_follow_the_thesis():
    assert task_spec("modbench/FetchReach-v0").module_names == ("reach",)
    assert task_spec("modbench/FetchPush-v0").module_names == ("reach_object", "push")
    assert task_spec("modbench/FetchPickAndPlace-v0").module_names == ("reach_object", "carry")
    assert task_spec("modbench/FetchSlide-v0").module_names == ("reach_object", "slide")
    # the reach modules observe the same features, so Reach's module can initialize them
    reach = task_spec("modbench/FetchReach-v0").modules[0]
    for task in ("Push", "PickAndPlace", "Slide"):
        assert task_spec(f"modbench/Fetch{task}-v0").modules[0].features == reach.features


def test_unknown_task_lists_the_choices():
    with pytest.raises(UnknownNameError, match="modbench/FetchPush-v0"):
        task_spec("modbench/FetchPsuh-v0")
