"""The GoalTask contract every adapter fulfils.

A GoalTask is a Gymnasium environment with the goal-env contract:

- observations are dicts ``{"observation": (obs_dim,), "achieved_goal": (3,), "desired_goal": (3,)}``,
  where ``observation`` is the task's canonical features (``task_spec.features``) in canonical order;
- the action is the canonical 4-dim action in [-1, 1] (``modbench.core.features``);
- ``compute_reward(achieved_goal, desired_goal, info)`` is vectorized over a leading batch axis
  and gives 0 for success and -1 otherwise;
- ``info["is_success"]`` is reported by every ``step`` and ``reset``;
- ``reward == compute_reward(obs["achieved_goal"], obs["desired_goal"], info)`` at every step.

Episode length is enforced by Gymnasium's ``TimeLimit``, from ``task_spec.max_episode_steps``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium
import numpy as np

from modbench.core.features import ACTION_DIM, ACTION_HIGH, ACTION_LOW, FeatureLayout
from modbench.core.modules import goal_distance, sparse_reward
from modbench.core.spec import TaskSpec

Observation = dict[str, np.ndarray]


def goal_observation_space(obs_dim: int, goal_dim: int = 3) -> gymnasium.spaces.Dict:
    def box(n: int) -> gymnasium.spaces.Box:
        return gymnasium.spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)

    return gymnasium.spaces.Dict(
        {"observation": box(obs_dim), "achieved_goal": box(goal_dim), "desired_goal": box(goal_dim)}
    )


def canonical_action_space() -> gymnasium.spaces.Box:
    return gymnasium.spaces.Box(ACTION_LOW, ACTION_HIGH, shape=(ACTION_DIM,), dtype=np.float32)


def batched_reward(env: gymnasium.Env) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """``env``'s goal reward as ``reward(achieved, desired)`` on batches of goals (HER's relabelling)."""
    goal_env: Any = env.unwrapped
    return lambda achieved, desired: np.asarray(goal_env.compute_reward(achieved, desired, None))


class GoalTask(gymnasium.Env[Observation, np.ndarray]):
    """Base class of adapters: the goal-env contract plus the task's ``TaskSpec``."""

    task_spec: TaskSpec

    def __init__(self, task_spec: TaskSpec) -> None:
        self.task_spec = task_spec
        self.layout = FeatureLayout(task_spec.features)
        self.observation_space = goal_observation_space(self.layout.size)  # type: ignore[assignment]
        self.action_space = canonical_action_space()

    def compute_reward(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any = None
    ) -> np.ndarray:
        """Sparse reward, ``(..., 3), (..., 3) -> (...)`` float32: 0 within the threshold, else -1."""
        return sparse_reward(achieved_goal, desired_goal, self.task_spec.distance_threshold)

    def random_generators(self) -> list[np.random.Generator]:
        """Every generator the task draws from between resets (saved in checkpoints)."""
        return [self.np_random]

    def compute_success(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        """``(..., 3), (..., 3) -> (...)`` bool."""
        return goal_distance(achieved_goal, desired_goal) < self.task_spec.distance_threshold
