"""A dependency-free toy: a point mass on a unit table reaching a point, or pushing a puck.

Thousands of steps per second, for fast unit tests and smoke runs. The table is the square
[0, 1]^2 at z = 0 (z stays 0); the action's x, y move the point mass by up to ``MAX_STEP`` per
step, its z and gripper parts are ignored. When the mass comes closer than ``CONTACT`` to the
puck, the puck is pushed out along the line between them (a kinematic push).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from modbench.core.spec import TaskSpec
from modbench.core.task import GoalTask, Observation
from modbench.tasks.catalog import catalog_spec

MAX_STEP = 0.04
CONTACT = 0.05
TABLE_LOW, TABLE_HIGH = 0.0, 1.0
RENDER_SIZE = 128  # pixels of the rgb_array render

_REACH_FEATURES = ("ee_pos", "ee_velp")
_PUSH_FEATURES = ("ee_pos", "object_pos", "object_rel_pos", "object_velp", "ee_velp")


def _spec(name: str, features: tuple[str, ...], text: str) -> TaskSpec:
    # reach_object's hand-over in decompositions.toml: CONTACT + 0.01
    return catalog_spec(
        f"modbench/Toy{name}-v0", simulator="toy", robot="point", max_episode_steps=50, features=features,
        distance_threshold=0.05, description=text,
    )  # fmt: skip


TOY_TASKS: dict[str, TaskSpec] = {
    "reach": _spec("Reach", _REACH_FEATURES, "point mass reaches a goal on a unit table"),
    "push": _spec("Push", _PUSH_FEATURES, "point mass pushes a puck to a goal on a unit table"),
}


class ToyTask(GoalTask):
    """``task="reach"``: bring the point mass to the goal; ``"push"``: push the puck to it.

    ``spec`` replaces the task's default ``TaskSpec`` (same features, other modules).
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, task: str, render_mode: str | None = None, spec: TaskSpec | None = None) -> None:
        super().__init__(spec or TOY_TASKS[task])
        self.render_mode = render_mode
        self.with_puck = task == "push"
        self._ee = np.zeros(3)
        self._ee_vel = np.zeros(3)
        self._puck = np.zeros(3)
        self._puck_vel = np.zeros(3)
        self._goal = np.zeros(3)

    def _random_point(self, low: float, high: float) -> np.ndarray:
        return np.array([*self.np_random.uniform(low, high, size=2), 0.0])

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        super().reset(seed=seed)
        self._ee = self._random_point(0.1, 0.9)
        self._ee_vel = np.zeros(3)
        self._puck_vel = np.zeros(3)
        if self.with_puck:
            self._puck = self._random_point(0.25, 0.75)
            while np.linalg.norm(self._ee - self._puck) < 2 * CONTACT:
                self._ee = self._random_point(0.1, 0.9)
        achieved = self._achieved()
        self._goal = self._random_point(0.2, 0.8)
        while np.linalg.norm(self._goal - achieved) < 2 * self.task_spec.distance_threshold:
            self._goal = self._random_point(0.2, 0.8)
        obs = self._obs()
        return obs, {"is_success": self._success(obs)}

    def step(self, action: np.ndarray) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        move = np.zeros(3)
        move[:2] = np.clip(np.asarray(action, dtype=np.float64)[:2], -1.0, 1.0) * MAX_STEP
        old_ee, old_puck = self._ee, self._puck
        self._ee = np.clip(old_ee + move, TABLE_LOW, TABLE_HIGH)
        if self.with_puck:
            self._push_puck(move)
            self._puck_vel = self._puck - old_puck
        self._ee_vel = self._ee - old_ee
        obs = self._obs()
        info = {"is_success": self._success(obs)}
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        return obs, reward, False, False, info

    def _push_puck(self, move: np.ndarray) -> None:
        """Push the puck out to ``CONTACT`` from the mass; a wall holding the puck stops the mass."""
        offset = self._puck - self._ee
        distance = float(np.linalg.norm(offset))
        if distance >= CONTACT:
            return
        direction = offset / distance if distance > 1e-9 else move / max(float(np.linalg.norm(move)), 1e-9)
        self._puck = np.clip(self._ee + CONTACT * direction, TABLE_LOW, TABLE_HIGH)
        if np.linalg.norm(self._puck - self._ee) < CONTACT:
            self._ee = np.clip(self._puck - CONTACT * direction, TABLE_LOW, TABLE_HIGH)

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the table from above, ``RENDER_SIZE`` pixels square: the goal (red ring),
        the puck (blue) and the point mass (black)."""
        if self.render_mode != "rgb_array":
            return None
        centres = (np.arange(RENDER_SIZE) + 0.5) / RENDER_SIZE
        x, y = np.meshgrid(centres, 1.0 - centres)  # row 0 is the far edge (y = 1)
        image = np.full((RENDER_SIZE, RENDER_SIZE, 3), 235, dtype=np.uint8)

        def disc(at: np.ndarray, radius: float) -> np.ndarray:
            return (x - at[0]) ** 2 + (y - at[1]) ** 2 <= radius**2

        threshold = self.task_spec.distance_threshold
        image[disc(self._goal, threshold) & ~disc(self._goal, 0.7 * threshold)] = (200, 30, 30)
        if self.with_puck:
            image[disc(self._puck, 0.03)] = (40, 90, 200)
        image[disc(self._ee, 0.02)] = (20, 20, 20)
        return image

    def _achieved(self) -> np.ndarray:
        return self._puck.copy() if self.with_puck else self._ee.copy()

    def _success(self, obs: Observation) -> np.float32:
        return np.float32(self.compute_success(obs["achieved_goal"], obs["desired_goal"]))

    def _obs(self) -> Observation:
        if self.with_puck:
            parts = [self._ee, self._puck, self._puck - self._ee, self._puck_vel - self._ee_vel, self._ee_vel]
        else:
            parts = [self._ee, self._ee_vel]
        return {
            "observation": np.concatenate(parts),
            "achieved_goal": self._achieved(),
            "desired_goal": self._goal.copy(),
        }
