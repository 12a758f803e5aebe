"""check_task passes on the toy tasks, and each check fails on a task that breaks its contract."""

import dataclasses

import numpy as np
import pytest

from modbench.core.checks import check_task
from modbench.core.registry import register_task, task_spec
from modbench.tasks.toy import ToyTask


def _results(task_id):
    return {r.name: r for r in check_task(task_id)}


@pytest.mark.parametrize("task", ["modbench/ToyReach-v0", "modbench/ToyPush-v0"])
def test_toy_tasks_pass_every_check(task):
    failed = [f"{r.name}: {r.message}" for r in check_task(task) if not r.passed]
    assert failed == []


class GoalBlindReward(ToyTask):
    """Returns the stored reward whatever goals it is given, like robosuite's gym wrapper."""

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        stored = super().compute_reward(self._achieved(), self._goal, info)
        return np.broadcast_to(stored, np.shape(achieved_goal)[:-1]).copy()


class RowOnlyReward(ToyTask):
    """Computes the distance over the whole batch at once: right for one row, wrong for a batch."""

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        return -np.float32(np.linalg.norm(np.asarray(achieved_goal) - desired_goal) >= 0.05)


class UnseededTask(ToyTask):
    """Draws its start state from a generator that reset's seed does not touch."""

    _global = np.random.default_rng()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._ee = np.array([*self._global.uniform(0.1, 0.9, size=2), 0.0])
        obs = self._obs()
        return obs, {"is_success": self._success(obs)}


def _register(cls, name, **module_changes):
    base = task_spec("modbench/ToyPush-v0")
    modules = base.modules
    if module_changes:
        modules = (dataclasses.replace(modules[0], **module_changes), modules[1])
    spec = dataclasses.replace(base, id=f"modbench-test/{name}-v0", modules=modules)
    register_task(spec, f"{__name__}:{cls.__name__}", {"task": "push", "spec": spec})
    return spec.id


def test_goal_blind_reward_fails_relabel_to_success():
    results = _results(_register(GoalBlindReward, "GoalBlind"))
    assert not results["relabel_to_success"].passed
    assert "computed from the goals" in results["relabel_to_success"].message


def test_unbatched_reward_fails_batched_reward():
    results = _results(_register(RowOnlyReward, "RowOnly"))
    assert not results["batched_reward"].passed
    assert "last axis" in results["batched_reward"].message


def test_unseeded_reset_fails_seeding():
    results = _results(_register(UnseededTask, "Unseeded"))
    assert not results["seeding"].passed
    assert "np_random" in results["seeding"].message


def test_unreachable_handover_fails_module_graph():
    results = _results(_register(ToyTask, "NoHandover", handover_threshold=1e-9))
    assert not results["module_graph"].passed
    assert "never handed over" in results["module_graph"].message
