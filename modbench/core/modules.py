"""Module views and composition: what each module's learner sees, and which module acts now.

All functions are vectorized over leading batch axes: ``observation`` has shape
``(..., obs_dim)`` and goals ``(..., 3)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from modbench.core.conditions import Features
from modbench.core.errors import SpecError
from modbench.core.features import FeatureLayout
from modbench.core.spec import ModuleSpec, TaskSpec

#: Distance behind the object of the ``behind_object`` sub-goal (metres).
BEHIND_OBJECT_OFFSET = 0.06


def goal_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distance over the last axis: ``(..., 3), (..., 3) -> (...)``."""
    return np.asarray(np.linalg.norm(a - b, axis=-1))


def sparse_reward(achieved: np.ndarray, desired: np.ndarray, threshold: float) -> np.ndarray:
    """0 where within ``threshold``, else -1, as float32: ``(..., 3), (..., 3) -> (...)``."""
    return -(goal_distance(achieved, desired) >= threshold).astype(np.float32)


def _behind_object(object_pos: np.ndarray, task_goal: np.ndarray) -> np.ndarray:
    away = object_pos - task_goal
    away[..., 2] = 0.0
    norm = np.linalg.norm(away, axis=-1, keepdims=True)
    direction = np.divide(away, norm, out=np.zeros_like(away), where=norm > 1e-9)
    return object_pos + BEHIND_OBJECT_OFFSET * direction


@dataclass(frozen=True)
class ModuleStep:
    """What a module's learner sees at one (or a batch of) time step(s)."""

    observation: np.ndarray  # (..., module obs_dim)
    achieved_goal: np.ndarray  # (..., 3)
    desired_goal: np.ndarray  # (..., 3)


class ModuleView:
    """The per-module observation, achieved goal and sub-goal of a task's observation."""

    def __init__(self, task: TaskSpec, module: ModuleSpec) -> None:
        self.task = task
        self.spec = module
        self._layout = FeatureLayout(task.features)
        self._obs_idx = self._layout.indices(module.features)
        self._achieved = self._layout.slice(module.achieved)
        self.obs_dim = int(self._obs_idx.size)
        self.goal_dim = module.goal_dim
        # None for the original built-ins (computed below), else a function (modbench.core.conditions)
        self._subgoal_fn = module.subgoal_function()
        self._handover_fn = module.handover_function()

    def subgoal(self, observation: np.ndarray, task_goal: np.ndarray) -> np.ndarray:
        source = self.spec.subgoal
        if self._subgoal_fn is not None:
            features = Features(self._layout, observation, task_goal)
            goal = np.array(self._subgoal_fn.function(features, self.spec), dtype=np.float64)
            if goal.shape != (*observation.shape[:-1], 3):
                raise SpecError(
                    f"module {self.spec.name!r}: subgoal {source!r} returned shape {goal.shape}, "
                    f"expected {(*observation.shape[:-1], 3)}"
                )
            return goal
        if source == "task_goal":
            return np.array(task_goal, dtype=np.float64, copy=True)
        object_pos = np.array(self._layout.get(observation, "object_pos"), dtype=np.float64)
        if source == "object_pos":
            return object_pos
        return _behind_object(object_pos, np.asarray(task_goal, dtype=np.float64))

    def achieved_goal(self, observation: np.ndarray) -> np.ndarray:
        return np.array(observation[..., self._achieved], dtype=np.float64)

    def observe(self, observation: np.ndarray, task_goal: np.ndarray) -> ModuleStep:
        return ModuleStep(
            observation=np.asarray(observation[..., self._obs_idx], dtype=np.float64),
            achieved_goal=self.achieved_goal(observation),
            desired_goal=self.subgoal(observation, task_goal),
        )

    def compute_reward(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        return sparse_reward(achieved, desired, self.spec.success_threshold)

    def is_success(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        return goal_distance(achieved, desired) < self.spec.success_threshold

    def hands_over(self, observation: np.ndarray, task_goal: np.ndarray) -> np.ndarray:
        """Whether the module's ``handover`` condition holds (``modbench.core.spec.HANDOVER_CONDITIONS``,
        or a function: ``modbench.core.conditions``)."""
        if self._handover_fn is not None:
            features = Features(self._layout, observation, task_goal)
            held = np.asarray(self._handover_fn.function(features, self.spec))
            if held.shape != observation.shape[:-1]:
                raise SpecError(
                    f"module {self.spec.name!r}: handover {self.spec.handover!r} returned shape "
                    f"{held.shape}, expected {observation.shape[:-1]}"
                )
            return held.astype(bool)
        if self.spec.handover == "object_between_fingers":
            return object_between_fingers(self._layout, observation, self.spec.handover_threshold)
        distance = goal_distance(self.achieved_goal(observation), self.subgoal(observation, task_goal))
        return distance < self.spec.handover_threshold

    def lost_object(self, observation: np.ndarray) -> np.ndarray:
        """Whether the object is farther than ``handback_threshold`` from the gripper (False without one)."""
        if self.spec.handback_threshold is None:
            return np.zeros(observation.shape[:-1], dtype=bool)
        gap = np.linalg.norm(self._layout.get(observation, "object_rel_pos"), axis=-1)
        return np.asarray(gap > self.spec.handback_threshold)


def object_between_fingers(layout: FeatureLayout, observation: np.ndarray, vertical: float) -> np.ndarray:
    """The object is horizontally within half the finger span of the gripper centre and within
    ``vertical`` of it in height: ``(..., obs_dim) -> (...)`` bool. The span is the sum of the two
    finger offsets (``gripper_state``), so a closed gripper holds nothing between its fingers."""
    rel = layout.get(observation, "object_rel_pos")
    half_span = layout.get(observation, "gripper_state").sum(axis=-1) / 2
    horizontal = np.linalg.norm(rel[..., :2], axis=-1)
    return np.asarray((horizontal < half_span) & (np.abs(rel[..., 2]) < vertical))


class Composer:
    """Follows the module graph along one episode: which module acts at each step.

    Control starts at the graph's first module and moves along an edge when the active module's
    hand-over condition holds. It moves backwards only through a hand-back: a module with a
    ``handback_threshold`` returns control to its predecessor once it has lost the object for
    ``handback_steps`` consecutive steps (the thesis' graph has none: control never returns).
    """

    def __init__(self, task: TaskSpec) -> None:
        self.task = task
        self.layout = FeatureLayout(task.features)
        self.views = [ModuleView(task, m) for m in task.modules]
        self._index = {m.name: i for i, m in enumerate(task.modules)}
        self._next = [
            self._index[s] if (s := task.successor(m.name)) is not None else None for m in task.modules
        ]
        self._previous = [
            self._index[p] if m.handback_threshold is not None and (p := task.predecessor(m.name)) else None
            for m in task.modules
        ]
        self.active = 0
        self._lost_for = 0

    def reset(self, observation: np.ndarray, task_goal: np.ndarray) -> int:
        self.active = 0
        self._lost_for = 0
        return self.step(observation, task_goal)

    def step(self, observation: np.ndarray, task_goal: np.ndarray) -> int:
        """Hand back if the active module lost the object long enough, else advance along the graph
        while the active module hands over; return the active index."""
        back = self._previous[self.active]
        if back is not None:
            lost = bool(self.views[self.active].lost_object(observation))
            self._lost_for = self._lost_for + 1 if lost else 0
            if self._lost_for >= self.task.modules[self.active].handback_steps:
                self.active, self._lost_for = back, 0
                return self.active
        while (nxt := self._next[self.active]) is not None and bool(
            self.views[self.active].hands_over(observation, task_goal)
        ):
            self.active, self._lost_for = nxt, 0
        return self.active

    @property
    def active_name(self) -> str:
        return self.task.modules[self.active].name
