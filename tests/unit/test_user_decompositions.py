"""Decompositions a user can write: the new built-ins (above_object, object_lifted, object_in_gripper),
a user's sub-goal and hand-over functions (by import path, by file, registered), the schema's help,
the shipped three-module pick-and-place, and the digests of the decompositions written before them."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from modbench.cli import main
from modbench.core import conditions
from modbench.core.conditions import GRIP_CLOSED_SPAN, TABLE_Z
from modbench.core.decompose import MODULE_KEYS, decomposed, register_handover, register_subgoal, shipped
from modbench.core.errors import SpecError
from modbench.core.features import FeatureLayout
from modbench.core.modules import Composer, ModuleView
from modbench.core.registry import task_ids, task_spec
from modbench.core.spec import HANDOVER_CONDITIONS, SUBGOAL_SOURCES, ModuleSpec

FETCH_PNP = task_spec("modbench/FetchPickAndPlace-v0")
STACK = task_spec("modbench/RobosuiteStack-v0")
FETCH_REACH = task_spec("modbench/FetchReach-v0")
TOY_PUSH = task_spec("modbench/ToyPush-v0")
LAYOUT = FeatureLayout(FETCH_PNP.features)

#: ``TaskSpec.modules_digest`` of every shipped decomposition, computed on the code before the
#: user-written sub-goals and hand-overs were added (committed results are keyed by them).
DIGESTS_BEFORE = {
    "modbench/FetchPickAndPlace-v0": {"centre": "83fdc9c5", "grasp": "7259e61b", "grasp-fingers": "e87554ca",
                                      "handback": "e2d1200a"},
    "modbench/FetchPush-v0": {"centre": "0672a59e", "behind": "456f4163", "handback": "703e2fb9"},
    "modbench/FetchReach-v0": {"centre": "bacfb074"},
    "modbench/FetchSlide-v0": {"centre": "89f29e9c", "behind": "aa93e6f8"},
    "modbench/ToyPush-v0": {"centre": "46da415a", "behind": "8a79a394", "handback": "8e844f70"},
    "modbench/ToyReach-v0": {"centre": "bacfb074"},
    "modbench/RobosuiteReach-v0": {"centre": "bacfb074"},
    "modbench/MetaWorldReach-v0": {"centre": "bacfb074"},
}  # fmt: skip
for _task in ("MetaWorldPush", "MetaWorldPushWall", "RobosuitePush"):
    DIGESTS_BEFORE[f"modbench/{_task}-v0"] = DIGESTS_BEFORE["modbench/FetchPush-v0"]
for _task in ("MetaWorldPickPlace", "MetaWorldPickPlaceWall", "MetaWorldShelfPlace", "RobosuitePickAndPlace",
              "RobosuiteStack"):  # fmt: skip
    DIGESTS_BEFORE[f"modbench/{_task}-v0"] = DIGESTS_BEFORE["modbench/FetchPickAndPlace-v0"]


def test_the_digests_of_the_decompositions_written_before_are_unchanged():
    assert set(DIGESTS_BEFORE) <= set(task_ids())
    for task_id, digests in DIGESTS_BEFORE.items():
        spec = task_spec(task_id)
        for name, digest in digests.items():
            assert decomposed(spec, name).modules_digest == digest, (task_id, name)
    assert spec.modules_digest == DIGESTS_BEFORE[spec.id]["centre"]  # the default modules too


def _obs(rel=(0.0, 0.0, 0.0), fingers=(0.05, 0.05), obj=(1.3, 0.75, TABLE_Z + 0.025)):
    obs = np.zeros(LAYOUT.size)
    obs[LAYOUT.slice("object_pos")] = obj
    obs[LAYOUT.slice("ee_pos")] = np.asarray(obj) - np.asarray(rel)
    obs[LAYOUT.slice("object_rel_pos")] = rel
    obs[LAYOUT.slice("gripper_state")] = fingers
    return obs


def _module(**fields):
    base = {
        "name": "m",
        "skill": "reach",
        "features": ("ee_pos",),
        "achieved": "ee_pos",
        "subgoal": "task_goal",
    }
    return ModuleSpec(**{**base, **fields})


def _view(module, spec=FETCH_PNP):
    task = spec.__class__(**{**spec.__dict__, "modules": (module,), "edges": ()})
    return ModuleView(task, module)


def test_object_lifted_reads_the_object_centre_height_above_the_table():
    view = _view(_module(handover="object_lifted", handover_threshold=0.05))
    heights = [0.025, 0.049, 0.051, 0.2]
    obs = np.stack([_obs(obj=(1.3, 0.75, TABLE_Z + h)) for h in heights])
    np.testing.assert_array_equal(view.hands_over(obs, np.zeros((4, 3))), [False, False, True, True])


def test_object_in_gripper_needs_the_object_between_the_fingers_and_the_gripper_closed_on_it():
    view = _view(_module(handover="object_in_gripper", handover_threshold=0.02))
    cases = [
        ((0.0, 0.0, 0.0), (0.024, 0.024), True),  # closed on a 5 cm box (Fetch, Panda)
        ((0.0, 0.0, 0.0), (0.05, 0.05), False),  # fully open around it
        ((0.0, 0.0, 0.03), (0.024, 0.024), False),  # closed above it
        ((0.03, 0.0, 0.0), (0.024, 0.024), False),  # closed beside it
        ((0.0, 0.0, 0.0), (0.0, 0.0), False),  # closed on nothing
    ]
    obs = np.stack([_obs(rel, fingers) for rel, fingers, _ in cases])
    np.testing.assert_array_equal(view.hands_over(obs, np.zeros((5, 3))), [c[2] for c in cases])
    assert GRIP_CLOSED_SPAN < 0.078  # under the Panda's open span (Fetch's: 0.10)


def test_above_object_is_over_the_object_at_subgoal_height_above_the_table():
    obs = _obs(obj=(1.2, 0.7, TABLE_Z + 0.025))
    goal = _view(_module(subgoal="above_object", subgoal_height=0.15)).subgoal(obs, np.zeros(3))
    np.testing.assert_allclose(goal, [1.2, 0.7, TABLE_Z + 0.15])
    default = _view(_module(subgoal="above_object")).subgoal(np.stack([obs, obs]), np.zeros((2, 3)))
    np.testing.assert_allclose(default, [[1.2, 0.7, TABLE_Z + 0.10]] * 2)


def test_a_feature_the_simulator_lacks_is_refused_in_one_line_when_validated():
    for task, handover, feature in ((FETCH_REACH, "object_lifted", "object_pos"),
                                    (TOY_PUSH, "object_in_gripper", "gripper_state")):  # fmt: skip
        module = _module(handover=handover)
        with pytest.raises(SpecError) as error:
            task.__class__(**{**task.__dict__, "modules": (module,), "edges": ()})
        message = str(error.value)
        assert "\n" not in message and f"['{feature}'" in message and "does not provide" in message
    with pytest.raises(SpecError, match=r"\['object_pos'\] the task does not provide"):
        _view(_module(subgoal="above_object"), FETCH_REACH)


def test_unknown_names_are_refused_in_one_line_listing_the_choices():
    for key, known in (("subgoal", SUBGOAL_SOURCES), ("handover", HANDOVER_CONDITIONS)):
        with pytest.raises(SpecError) as error:
            _module(**{key: "elsewhere"})
        message = str(error.value)
        assert "\n" not in message and f"unknown {key} 'elsewhere'" in message
        assert all(name in message for name in known) and "'package.module:function'" in message


def test_subgoal_height_is_refused_where_nothing_reads_it():
    with pytest.raises(SpecError, match="subgoal_height is read only by above_object"):
        _module(subgoal="object_pos", subgoal_height=0.1)
    with pytest.raises(SpecError, match="subgoal_height must be a number"):
        _module(subgoal="above_object", subgoal_height=True)
    with pytest.raises(SpecError, match="thresholds must be positive"):
        _module(handover="object_lifted", handover_threshold=-0.05)


HELPERS = '''
import numpy as np

def high(features, module):
    """the point 0.2 m above the task goal"""
    return features["task_goal"] + np.array([0.0, 0.0, 0.2])
high.features = ()

def near_goal(features, module):
    return np.linalg.norm(features["object_pos"] - features["task_goal"], axis=-1) < module.handover_threshold
near_goal.features = ("object_pos",)

def fingers(features, module):
    return features["gripper_state"].sum(axis=-1) > 0.5
fingers.features = ("gripper_state",)

def wrong_shape(features, module):
    return np.zeros(2)
'''


def _user_file(tmp_path, subgoal, handover, task="modbench/FetchPickAndPlace-v0"):
    path = tmp_path / "mine.toml"
    path.write_text(
        textwrap.dedent(f"""
        [[decomposition]]
        name = "mine"
        tasks = ["{task}"]

        [[decomposition.module]]
        name = "lift_to"
        skill = "reach"
        features = "reach"
        achieved = "ee_pos"
        subgoal = "{subgoal}"
        handover = "{handover}"
        handover_threshold = 0.1

        [[decomposition.module]]
        name = "carry"
        skill = "carry"
        features = "all"
        achieved = "object_pos"
        subgoal = "task_goal"
        """)
    )
    return path


def test_a_file_function_is_read_from_the_decomposition_file_folder(tmp_path):
    (tmp_path / "helpers.py").write_text(HELPERS)
    spec = decomposed(FETCH_PNP, str(_user_file(tmp_path, "helpers.py:high", "helpers.py:near_goal")))
    module = spec.modules[0]
    assert module.subgoal == f"{tmp_path / 'helpers.py'}:high"  # recorded as its absolute path
    view = ModuleView(spec, module)
    goal = np.array([1.3, 0.8, 0.5])
    np.testing.assert_allclose(view.subgoal(_obs(), goal), goal + [0, 0, 0.2])
    assert view.hands_over(_obs(obj=(1.3, 0.75, 0.5)), goal)  # 0.05 m < handover_threshold 0.1
    assert not view.hands_over(_obs(obj=(1.0, 0.75, 0.5)), goal)
    composer = Composer(spec)
    assert composer.reset(_obs(obj=(1.3, 0.75, 0.5)), goal) == 1


def test_an_import_path_function_is_imported_and_its_features_checked(tmp_path, monkeypatch):
    (tmp_path / "user_conditions_pkg.py").write_text(HELPERS)
    monkeypatch.syspath_prepend(str(tmp_path))
    path = _user_file(tmp_path, "task_goal", "user_conditions_pkg:fingers")
    spec = decomposed(FETCH_PNP, str(path))
    assert ModuleView(spec, spec.modules[0]).hands_over(_obs(fingers=(0.3, 0.3)), np.zeros(3))
    toy = _user_file(tmp_path, "task_goal", "user_conditions_pkg:fingers", task=TOY_PUSH.id)
    with pytest.raises(SpecError, match=r"\['gripper_state'\] the task does not provide"):
        decomposed(TOY_PUSH, str(toy))


@pytest.mark.parametrize(
    ("handover", "message"),
    [
        ("helpers.py:absent", "has no function 'absent'"),
        ("missing.py:high", "no such file"),
        ("no_such_module_xyz:high", "cannot import 'no_such_module_xyz'"),
        ("helpers.py:", "after ':' comes the function's name"),
        ("not a module:high", "a dotted module name or a file.py"),
    ],
)
def test_a_bad_reference_is_refused_in_one_line_naming_the_file(tmp_path, handover, message):
    (tmp_path / "helpers.py").write_text(HELPERS)
    path = _user_file(tmp_path, "task_goal", handover)
    with pytest.raises(SpecError) as error:
        decomposed(FETCH_PNP, str(path))
    text = str(error.value)
    assert message in text and str(path) in text and "\n" not in text


def test_a_function_returning_the_wrong_shape_is_refused(tmp_path):
    (tmp_path / "helpers.py").write_text(HELPERS)
    spec = decomposed(FETCH_PNP, str(_user_file(tmp_path, "helpers.py:wrong_shape", "subgoal_reached")))
    with pytest.raises(SpecError, match=r"returned shape \(2,\), expected \(3,\)"):
        ModuleView(spec, spec.modules[0]).subgoal(_obs(), np.zeros(3))


def test_registered_functions_are_named_like_built_ins(tmp_path, monkeypatch):
    monkeypatch.setattr(conditions, "_REGISTERED", {"subgoal": {}, "handover": {}})
    register_subgoal("over_goal", lambda f, m: f["task_goal"] + [0.0, 0.0, 0.3], description="above the goal")
    register_handover(
        "always", lambda f, m: np.ones(f["ee_pos"].shape[:-1], dtype=bool), features=("ee_pos",)
    )
    spec = decomposed(FETCH_PNP, str(_user_file(tmp_path, "over_goal", "always")))
    view = ModuleView(spec, spec.modules[0])
    np.testing.assert_allclose(view.subgoal(_obs(), np.zeros(3)), [0, 0, 0.3])
    assert Composer(spec).reset(_obs(), np.zeros(3)) == 1
    with pytest.raises(SpecError, match="'object_lifted' is a built-in handover"):
        register_handover("object_lifted", lambda f, m: None)
    with pytest.raises(SpecError, match="without ':'"):
        register_subgoal("a:b", lambda f, m: None)
    with pytest.raises(SpecError, match="unknown feature"):
        register_subgoal("bad", lambda f, m: None, features=("elbow",))
    with pytest.raises(SpecError, match=r"choose one of \[.*'always'\]"):
        _module(handover="nope")


def test_pick_lift_place_ships_for_fetch_and_stack_and_hands_over_twice():
    for task in (FETCH_PNP, STACK):
        assert "pick-lift-place" in shipped().names(task.id)
        spec = decomposed(task, "pick-lift-place")
        assert spec.module_names == ("reach_object", "grasp_lift", "place")
        assert [m.handover for m in spec.modules[:2]] == ["object_between_fingers", "object_lifted"]
        composer = Composer(spec)
        goal = np.array([1.3, 0.9, 0.6])
        assert composer.reset(_obs(rel=(0.1, 0.0, 0.0)), goal) == 0  # away from the object
        between = _obs(rel=(0.0, 0.0, 0.0), fingers=(0.04, 0.04))  # the object between the open fingers
        assert composer.step(between, goal) == 1
        assert composer.step(_obs(fingers=(0.024, 0.024)), goal) == 1  # grasped, on the table
        lifted = _obs(fingers=(0.024, 0.024), obj=(1.3, 0.75, TABLE_Z + 0.07))
        assert composer.step(lifted, goal) == 2
        np.testing.assert_allclose(composer.views[1].subgoal(lifted, goal), [1.3, 0.75, TABLE_Z + 0.10])


def test_the_help_gives_every_key_and_every_built_in(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["decompositions", "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    for word in (*MODULE_KEYS, "edges", "tasks", "description", *SUBGOAL_SOURCES, *HANDOVER_CONDITIONS):
        assert f"  {word} " in out or f"  {word}\n" in out, word
    assert "register_subgoal" in out and "my_pkg.module:function" in out


def test_the_cli_lists_the_three_modules_with_the_sub_goal_height(capsys):
    assert main(["decompositions", STACK.id]) == 0
    out = capsys.readouterr().out
    assert "grasp_lift[lift]: object_pos -> above_object at 0.1 m" in out
    assert "hands over to place when object_lifted (0.06 m)" in out


TOY_FILE = """
[[decomposition]]
name = "near-fn"
tasks = ["modbench/ToyPush-v0"]

[[decomposition.module]]
name = "approach"
skill = "reach"
features = "reach"
achieved = "ee_pos"
subgoal = "helpers.py:at_puck"
handover = "helpers.py:close"
handover_threshold = 0.06

[[decomposition.module]]
name = "shove"
skill = "push"
features = ["ee_pos", "object_pos", "object_rel_pos", "object_velp", "ee_velp"]
achieved = "object_pos"
subgoal = "task_goal"
"""
TOY_HELPERS = """
import numpy as np

def at_puck(features, module):
    return features["object_pos"]
at_puck.features = ("object_pos",)

def close(features, module):
    return np.linalg.norm(features["object_rel_pos"], axis=-1) < module.handover_threshold
close.features = ("object_rel_pos",)
"""


def test_a_matrix_arm_runs_a_decomposition_of_user_functions_in_its_worker(tmp_path):
    import json

    from modbench.experiments.matrix import load_matrix
    from modbench.experiments.runner import run_matrix

    (tmp_path / "decs").mkdir()
    (tmp_path / "decs" / "mine.toml").write_text(TOY_FILE)
    (tmp_path / "decs" / "helpers.py").write_text(TOY_HELPERS)
    matrix = tmp_path / "m.toml"
    matrix.write_text(
        'name = "fn"\nseeds = [0]\n'
        "[budget]\nepochs = 1\ncycles = 1\nupdates_per_cycle = 2\ntest_episodes = 2\n"
        '[scenario.toy-fn]\ntarget = "modbench/ToyPush-v0"\n'
        '[[scenario.toy-fn.arm]]\nname = "fn"\nagent = "mddpg"\n'
        'settings = { transfer = "none", decomposition = "decs/mine.toml" }\n'
    )
    report = run_matrix(load_matrix(str(matrix)), tmp_path / "results", workers=1)
    assert len(report.finished) == 1 and not report.failed
    (run,) = report.finished
    config = json.loads((tmp_path / "results" / run / "config.json").read_text())
    assert config["settings"]["decomposition"] == "decs/mine.toml"
    header = next((tmp_path / "results" / run / "curve.csv").open()).strip().split(",")
    assert {"success/approach", "success/shove"} <= set(header)


def test_the_cli_checks_a_file_of_user_functions_and_refuses_a_bad_one_in_one_line(tmp_path, capsys):
    (tmp_path / "helpers.py").write_text(HELPERS)
    good = _user_file(tmp_path, "helpers.py:high", "helpers.py:near_goal")
    assert main(["decompositions", "--file", str(good)]) == 0
    assert f"lift_to[reach]: ee_pos -> {tmp_path / 'helpers.py'}:high" in capsys.readouterr().out
    good.write_text(good.read_text().replace("helpers.py:near_goal", "helpers.py:nearer"))
    assert main(["decompositions", "--file", str(good)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(good) in err[0] and "has no function 'nearer'" in err[0]


CONDITION_PLUGIN = '''"""A plugin registering a task and a hand-over its decompositions may name."""
import dataclasses

import numpy as np

from modbench.core.decompose import register_handover
from modbench.core.registry import register_task, task_spec


def puck_close(features, module):
    return np.linalg.norm(features["object_rel_pos"], axis=-1) < module.handover_threshold


register_handover("puck_close", puck_close, features=("object_rel_pos",), description="the puck is close")
register_task(dataclasses.replace(task_spec("modbench/ToyPush-v0"), id="mine/ToyPushPuckClose-v0"),
              "modbench.tasks.toy:ToyTask", {"task": "push"})
'''


def test_a_plugin_registers_a_hand_over_that_a_decomposition_file_names(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(conditions, "_REGISTERED", {"subgoal": {}, "handover": {}})
    (tmp_path / "my_plugin.py").write_text(CONDITION_PLUGIN)
    path = tmp_path / "mine.toml"
    path.write_text(TOY_FILE.replace('"helpers.py:close"', '"puck_close"'))
    (tmp_path / "helpers.py").write_text(TOY_HELPERS)
    assert main(["decompositions", "--file", str(path)]) == 2  # without the plugin: unknown
    assert "unknown handover 'puck_close'" in capsys.readouterr().err
    assert main(["decompositions", "--file", str(path), "--plugin", str(tmp_path / "my_plugin.py")]) == 0
    assert "hands over to shove when puck_close (0.06 m)" in capsys.readouterr().out
    assert "puck_close" in conditions.registered("handover")
