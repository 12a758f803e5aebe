"""Gymnasium-Robotics Fetch tasks (``-v4``, MuJoCo bindings) behind the GoalTask interface.

Fetch's observation is the reference of the canonical layout: its 25-dim vector (10-dim for
Reach) is already the canonical features in canonical order, and its 4-dim action is the
canonical action, so the adapter passes both through untouched and adds only the task's
modules (thesis section 5.2: reach the object, then manipulate it; declared in
``decompositions.toml``), ``is_success`` at reset and
a Python ``float`` reward.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from modbench.core.spec import ALL_FEATURES, ARM_FEATURES, TaskSpec
from modbench.core.task import GoalTask, Observation
from modbench.tasks.catalog import catalog_spec


def _spec(name: str, raw_id: str, with_object: bool, text: str) -> TaskSpec:
    return catalog_spec(
        f"modbench/Fetch{name}-v0", simulator="gymnasium-robotics", robot="fetch", max_episode_steps=50,
        features=ALL_FEATURES if with_object else ARM_FEATURES, distance_threshold=0.05,
        description=text, reference_env=raw_id,
    )  # fmt: skip


FETCH_TASKS: dict[str, TaskSpec] = {
    "reach": _spec("Reach", "FetchReach-v4", False, "move the gripper to a point in 3D space"),
    "push": _spec("Push", "FetchPush-v4", True, "push a box to a goal on the table (gripper blocked)"),
    "pick_and_place": _spec(
        "PickAndPlace",
        "FetchPickAndPlace-v4",
        True,
        "pick a box up and carry it to a goal, possibly in the air",
    ),
    "slide": _spec(
        "Slide",
        "FetchSlide-v4",
        True,
        "hit a puck so that it slides to a goal out of reach (gripper blocked)",
    ),
}


class _FastObservations:
    """Fetch's ``generate_mujoco_observations`` with MuJoCo ids looked up once, not per call.

    gymnasium-robotics looks every site and joint up by name at every step (about a third of a
    step's time) and gathers all 15 robot joints to keep the last two (the fingers). This
    computes the same values with the same MuJoCo calls, in the same order, so observations are
    bit-identical (``tests/sim/test_fetch.py`` checks it against the raw environment).
    """

    def __init__(self, env: Any) -> None:
        import mujoco

        self._mujoco = mujoco
        self.env = env
        model = env.model
        site = mujoco.mjtObj.mjOBJ_SITE
        self.grip = mujoco.mj_name2id(model, site, "robot0:grip")
        self.obj = mujoco.mj_name2id(model, site, "object0") if env.has_object else -1
        robot = [n for n in env._model_names.joint_names if n.startswith("robot")]
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in robot[-2:]]
        self.finger_qpos = np.array([model.jnt_qposadr[i] for i in ids])
        self.finger_qvel = np.array([model.jnt_dofadr[i] for i in ids])

    def _jac(self, site_id: int, rotational: bool) -> np.ndarray:
        jac = np.zeros((3, self.env.model.nv))
        if rotational:
            self._mujoco.mj_jacSite(self.env.model, self.env.data, None, jac, site_id)
        else:
            self._mujoco.mj_jacSite(self.env.model, self.env.data, jac, None, site_id)
        return jac

    def __call__(self) -> tuple[np.ndarray, ...]:
        from gymnasium_robotics.utils import rotations

        env, data = self.env, self.env.data
        dt = env.n_substeps * env.model.opt.timestep
        grip_pos = data.site_xpos[self.grip]
        grip_velp = (self._jac(self.grip, False) @ data.qvel) * dt
        if self.obj >= 0:
            object_pos = data.site_xpos[self.obj]
            object_rot = rotations.mat2euler(data.site_xmat[self.obj].reshape(3, 3))
            object_velp = (self._jac(self.obj, False) @ data.qvel) * dt
            object_velr = (self._jac(self.obj, True) @ data.qvel) * dt
            object_rel_pos = object_pos - grip_pos
            object_velp -= grip_velp
        else:
            object_pos = object_rot = object_velp = object_velr = object_rel_pos = np.zeros(0)
        gripper_state = data.qpos[self.finger_qpos]
        gripper_vel = data.qvel[self.finger_qvel] * dt
        return (
            grip_pos, object_pos, object_rel_pos, gripper_state, object_rot,
            object_velp, object_velr, grip_velp, gripper_vel,
        )  # fmt: skip


class FetchTask(GoalTask):
    """One Fetch task; ``task`` is a key of ``FETCH_TASKS``; ``spec`` replaces its default spec."""

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 25}

    def __init__(self, task: str, render_mode: str | None = None, spec: TaskSpec | None = None) -> None:
        super().__init__(spec or FETCH_TASKS[task])
        import gymnasium_robotics  # noqa: F401  (registers the Fetch environments)

        reference = self.task_spec.reference_env
        assert reference is not None
        raw: Any = gymnasium.make(reference, render_mode=render_mode).unwrapped
        raw.generate_mujoco_observations = _FastObservations(raw)
        self._env = raw
        self.render_mode = render_mode
        self.observation_space = self._env.observation_space
        self.action_space = self._env.action_space

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        super().reset(seed=seed)
        obs, info = self._env.reset(seed=seed, options=options)
        info["is_success"] = self._env._is_success(obs["achieved_goal"], obs["desired_goal"])
        return obs, info

    def step(self, action: np.ndarray) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self._env.step(action)
        # Fetch returns a numpy float32 reward; the Gymnasium contract (and SB3's checker) wants a float
        return obs, float(reward), bool(terminated), bool(truncated), info

    def compute_reward(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any = None
    ) -> np.ndarray:
        return self._env.compute_reward(achieved_goal, desired_goal, info)

    def random_generators(self) -> list[np.random.Generator]:
        return [self._env.np_random]

    def render(self) -> Any:
        return self._env.render()

    def close(self) -> None:
        self._env.close()
