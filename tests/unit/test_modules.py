import numpy as np
import pytest

from modbench.core.modules import BEHIND_OBJECT_OFFSET, Composer, ModuleView
from modbench.core.registry import make_task, task_spec
from modbench.core.spec import ModuleSpec
from modbench.tasks.toy import CONTACT

PUSH = task_spec("modbench/ToyPush-v0")


def _obs(ee, puck):
    ee, puck = np.asarray(ee, float), np.asarray(puck, float)
    return np.concatenate([ee, puck, puck - ee, np.zeros(3), np.zeros(3)])


def test_reach_object_view_sees_arm_features_and_the_object_as_subgoal():
    view = ModuleView(PUSH, PUSH.module("reach_object"))
    step = view.observe(_obs([0.1, 0.2, 0], [0.5, 0.5, 0]), np.array([0.9, 0.9, 0]))
    np.testing.assert_array_equal(step.observation, [0.1, 0.2, 0, 0, 0, 0])
    np.testing.assert_array_equal(step.achieved_goal, [0.1, 0.2, 0])
    np.testing.assert_array_equal(step.desired_goal, [0.5, 0.5, 0])


def test_push_view_has_the_task_goal_and_the_object_as_achieved():
    view = ModuleView(PUSH, PUSH.module("push"))
    step = view.observe(_obs([0.1, 0.2, 0], [0.5, 0.5, 0]), np.array([0.9, 0.9, 0]))
    assert step.observation.shape == (15,)
    np.testing.assert_array_equal(step.achieved_goal, [0.5, 0.5, 0])
    np.testing.assert_array_equal(step.desired_goal, [0.9, 0.9, 0])


def test_behind_object_subgoal_lies_on_the_line_from_the_goal_through_the_object():
    module = ModuleSpec("r", "reach", ("ee_pos", "ee_velp"), achieved="ee_pos", subgoal="behind_object")
    view = ModuleView(PUSH, module)
    obs = np.stack([_obs([0, 0, 0], [0.5, 0.5, 0]), _obs([0, 0, 0], [0.2, 0.6, 0])])
    goal = np.array([[0.5, 0.9, 0], [0.6, 0.6, 0]])
    np.testing.assert_allclose(
        view.subgoal(obs, goal), [[0.5, 0.5 - BEHIND_OBJECT_OFFSET, 0], [0.2 - BEHIND_OBJECT_OFFSET, 0.6, 0]]
    )


def test_module_reward_is_batched_and_relabelling_succeeds():
    view = ModuleView(PUSH, PUSH.module("push"))
    achieved = np.array([[0, 0, 0], [0.5, 0.5, 0]])
    desired = np.array([[0.01, 0, 0], [0.9, 0.5, 0]])
    np.testing.assert_array_equal(view.compute_reward(achieved, desired), [0.0, -1.0])
    np.testing.assert_array_equal(view.compute_reward(achieved, achieved), [0.0, 0.0])


def test_composer_hands_over_once_the_object_is_reached_and_never_goes_back():
    composer = Composer(PUSH)
    goal = np.array([0.9, 0.9, 0])
    assert composer.reset(_obs([0.1, 0.1, 0], [0.5, 0.5, 0]), goal) == 0
    assert composer.step(_obs([0.4, 0.4, 0], [0.5, 0.5, 0]), goal) == 0
    assert composer.step(_obs([0.5 - CONTACT, 0.5, 0], [0.5, 0.5, 0]), goal) == 1
    assert composer.active_name == "push"
    assert composer.step(_obs([0.1, 0.1, 0], [0.5, 0.5, 0]), goal) == 1
    assert composer.reset(_obs([0.1, 0.1, 0], [0.5, 0.5, 0]), goal) == 0


@pytest.mark.parametrize("task", ["modbench/ToyReach-v0", "modbench/ToyPush-v0"])
def test_toy_task_is_seeded(task):
    def episode(seed):
        env = make_task(task)
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        out = [obs["observation"]]
        for _ in range(20):
            out.append(env.step(env.action_space.sample())[0]["observation"])
        return np.stack(out)

    np.testing.assert_array_equal(episode(3), episode(3))
    assert not np.array_equal(episode(3), episode(4))


def test_toy_push_moves_the_puck_only_on_contact():
    env = make_task("modbench/ToyPush-v0").unwrapped
    env.reset(seed=0)
    env._ee, env._puck = np.array([0.3, 0.5, 0.0]), np.array([0.5, 0.5, 0.0])
    obs, *_ = env.step(np.array([1.0, 0, 0, 0]))  # ee -> 0.34: no contact
    np.testing.assert_allclose(obs["achieved_goal"], [0.5, 0.5, 0])
    for _ in range(4):  # ee -> 0.50: the puck is pushed ahead by CONTACT
        obs, *_ = env.step(np.array([1.0, 0, 0, 0]))
    np.testing.assert_allclose(obs["observation"][:3], [0.50, 0.5, 0])
    np.testing.assert_allclose(obs["achieved_goal"], [0.50 + CONTACT, 0.5, 0])
