"""robosuite 1.5 tasks (Panda, OSC_POSITION controller) behind the GoalTask interface.

robosuite's own tasks are not goal-conditioned (Lift: raise the cube; its gym wrapper's
``compute_reward`` ignores the goals it is given, which breaks HER silently), so the adapters add
goals of their own to its scenes and compute rewards from them:

- **Reach** (Lift's scene): the gripper to a point up to 0.15 m from its start along each axis
  (Fetch Reach's ``target_range``).
- **Push** (Lift's scene): the cube, spawned up to 0.15 m from the table centre along x and y
  (Fetch's ``obj_range``; Lift's own is 0.03), to a goal on the table as far out; the gripper is
  held closed whatever the action says, as Fetch Push blocks its gripper.
- **PickAndPlace** (Lift's scene): as Push with a free gripper, the goal in the air (up to 0.3 m
  above the table: the Panda's comfortable workspace; Fetch's 0.45) in half of the episodes.
- **Stack** (robosuite's Stack scene and its own spawn ranges): cube A to the point on top of cube
  B (B's centre plus the two half-sizes); the goal moves if B moves.

The frame: robosuite's world axes are the Panda base's (it faces +x), so the canonical frame is
a translation only, putting the table centre (0, 0, 0.8) on ``CANONICAL_TABLE_ANCHOR``. Features
are read from MuJoCo's data, not from robosuite's observables (all of them are disabled, so a
step computes none): ``ee_pos`` is the gripper's ``grip_site``, ``gripper_state`` the two finger
joints (signs made positive when open, as Fetch's), velocities are MuJoCo's object velocities
times the control period (per control step, as Fetch's), ``object_rot`` Fetch's Euler convention.
The action: OSC_POSITION's delta in the base frame (1 = 5 cm, as Fetch's), the gripper sign
flipped (robosuite: +1 closes; canonical: +1 opens).

Cheap resets and steps: no renderer, no offscreen context (unless ``render_mode="rgb_array"``: the
report's filmstrips, ``render`` draws robosuite's ``sideview`` camera offscreen, under
``MUJOCO_GL=egl`` or ``osmesa``), no camera observations, no observables, ``hard_reset=False``
(robosuite's default reloads the whole model, ~1.3 s; a soft reset here takes milliseconds and
re-samples the same placements).

Episode length: 50 steps for Reach, Push and PickAndPlace, as Fetch's (the arm moves up to
5 cm a step in both); 100 for Stack, which chains grasp, lift, carry and place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

from modbench.core.features import CanonicalFrame
from modbench.core.spec import ALL_FEATURES, ARM_FEATURES, TaskSpec
from modbench.core.task import GoalTask, Observation
from modbench.tasks.catalog import catalog_spec

FRAME = CanonicalFrame(((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)), (0.0, 0.0, 0.8))
TABLE_TOP = 0.8
OBJECT_RANGE = 0.15
TARGET_RANGE = 0.15
AIR_HEIGHT = 0.3
RENDER_SIZE = 256  # pixels (height and width) of an rgb_array frame
RENDER_CAMERA = "sideview"  # robosuite's camera beside the table: the arm, the gripper and the cube in view


@dataclass(frozen=True)
class _Variant:
    scene: str  # the robosuite environment whose scene the task uses
    episode_steps: int
    with_object: bool  # False: a reach task
    text: str


_VARIANTS: dict[str, _Variant] = {
    "Reach": _Variant("Lift", 50, False, "move the gripper to a point in 3D space"),
    "Push": _Variant("Lift", 50, True, "push a cube to a goal on the table (gripper held closed)"),
    "PickAndPlace": _Variant("Lift", 50, True, "pick a cube up and carry it to a goal, possibly in the air"),
    "Stack": _Variant("Stack", 100, True, "pick cube A up and place it on cube B"),
}


def make_robosuite_env(scene: str, horizon: int, offscreen: bool = False) -> Any:
    """robosuite's ``scene`` with the Panda, OSC_POSITION + GRIP, no rendering or cameras (with
    ``offscreen``, an offscreen render context: ``env.sim.render`` draws frames, still no camera
    observations)."""
    import robosuite
    from robosuite.controllers import load_composite_controller_config, load_part_controller_config

    arm = load_part_controller_config(default_controller="OSC_POSITION")
    config = load_composite_controller_config(controller="BASIC", robot="Panda")
    # only the arm, with OSC_POSITION's own limits (changing only the BASIC config's type crashes)
    config["body_parts"] = {"right": dict(arm, gripper={"type": "GRIP"})}
    return robosuite.make(
        scene,
        robots="Panda",
        controller_configs=config,
        has_renderer=False,
        has_offscreen_renderer=offscreen,
        use_camera_obs=False,
        use_object_obs=True,
        reward_shaping=False,
        control_freq=20,
        horizon=horizon,
        ignore_done=True,
        hard_reset=False,
    )


class RawRobosuiteEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """The raw simulator environment the adapters are timed against: robosuite's ``scene`` with
    the same settings and its observables on, as it ships, flattened as robosuite's GymWrapper
    does (``object-state`` then ``robot0_proprio-state``). GymWrapper itself cannot be imported
    here: its package imports h5py, which nothing else needs."""

    def __init__(self, scene: str) -> None:
        self.env = make_robosuite_env(scene, horizon=1_000_000)
        low, high = self.env.action_spec
        self.action_space = gymnasium.spaces.Box(low.astype(np.float32), high.astype(np.float32))
        size = self._flatten(self.env.reset()).size
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float64)

    @staticmethod
    def _flatten(obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([obs["object-state"], obs["robot0_proprio-state"]])

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        return self._flatten(self.env.reset()), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, done, info = self.env.step(action)
        return self._flatten(obs), float(reward), False, False, info

    def close(self) -> None:
        self.env.close()


for _scene in ("Lift", "Stack"):
    gymnasium.register(
        id=f"robosuite-raw/{_scene}-v0", entry_point="modbench.tasks.robosuite_tasks:RawRobosuiteEnv",
        kwargs={"scene": _scene},
    )  # fmt: skip


def _spec(name: str, v: _Variant) -> TaskSpec:
    features = ALL_FEATURES if v.with_object else ARM_FEATURES
    return catalog_spec(
        f"modbench/Robosuite{name}-v0", simulator="robosuite", robot="panda", features=features,
        max_episode_steps=v.episode_steps, distance_threshold=0.05,
        description=f"{v.text} (robosuite {v.scene} scene, Panda, OSC_POSITION)",
        reference_env=f"robosuite-raw/{v.scene}-v0", reference_kwargs={"max_episode_steps": v.episode_steps},
    )  # fmt: skip


ROBOSUITE_TASKS: dict[str, TaskSpec] = {name: _spec(name, v) for name, v in _VARIANTS.items()}


class RobosuiteTask(GoalTask):
    """One robosuite task; ``task`` is a key of ``ROBOSUITE_TASKS``; ``spec`` replaces its spec."""

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, task: str, render_mode: str | None = None, spec: TaskSpec | None = None) -> None:
        super().__init__(spec or ROBOSUITE_TASKS[task])
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: a robosuite task renders 'rgb_array' frames only")
        self.render_mode = render_mode
        import mujoco
        from gymnasium_robotics.utils import rotations

        self._mujoco, self._mat2euler = mujoco, rotations.mat2euler
        self._task = task
        variant = _VARIANTS[task]
        env = make_robosuite_env(
            variant.scene, horizon=self.task_spec.max_episode_steps, offscreen=render_mode == "rgb_array"
        )
        for name in list(env._observables):  # features come from MuJoCo's data directly
            env.modify_observable(name, "enabled", False)
        if task in ("Push", "PickAndPlace"):
            env.placement_initializer.x_range = [-OBJECT_RANGE, OBJECT_RANGE]
            env.placement_initializer.y_range = [-OBJECT_RANGE, OBJECT_RANGE]
        self._env = env
        robot = env.robots[0]
        self._model, self._data = env.sim.model._model, env.sim.data._data
        self._eef = int(robot.eef_site_id["right"])
        self._finger_qpos = np.asarray(robot._ref_gripper_joint_pos_indexes["right"])
        self._finger_qvel = np.asarray(robot._ref_gripper_joint_vel_indexes["right"])
        if variant.scene == "Stack":
            self._object, self._base = int(env.cubeA_body_id), int(env.cubeB_body_id)
            self._stack_height = float(env.cubeA.size[2] + env.cubeB.size[2])
        else:
            self._object, self._base = int(env.cube_body_id), -1
            self._rest_z = TABLE_TOP + float(env.cube.size[2])
        self._dt = float(env.control_timestep)
        self._with_object = variant.with_object
        self._gripper_blocked = task == "Push"
        self._goal = np.zeros(3)
        self._velocity = np.zeros(6)

    # --- features --------------------------------------------------------------------------

    def _object_velocity(self, kind: int, index: int) -> tuple[np.ndarray, np.ndarray]:
        """(linear, angular) velocity of a site or body, world axes, per control step."""
        self._mujoco.mj_objectVelocity(self._model, self._data, kind, index, self._velocity, 0)
        return self._velocity[3:] * self._dt, self._velocity[:3] * self._dt

    def _features(self) -> np.ndarray:
        data, mj = self._data, self._mujoco
        ee = FRAME.position(data.site_xpos[self._eef])
        ee_velp, _ = self._object_velocity(mj.mjtObj.mjOBJ_SITE, self._eef)
        ee_velp = FRAME.vector(ee_velp)
        q = data.qpos[self._finger_qpos]
        fingers = np.array([q[0], -q[1]])  # Panda's right finger joint is negative when open
        v = data.qvel[self._finger_qvel] * self._dt
        finger_vel = np.array([v[0], -v[1]])
        if not self._with_object:
            return np.concatenate([ee, fingers, ee_velp, finger_vel])
        obj = FRAME.position(data.xpos[self._object])
        velp, velr = self._object_velocity(mj.mjtObj.mjOBJ_BODY, self._object)
        rot = self._mat2euler(FRAME.matrix @ data.xmat[self._object].reshape(3, 3))
        return np.concatenate(
            [ee, obj, obj - ee, fingers, rot, FRAME.vector(velp) - ee_velp, FRAME.vector(velr), ee_velp,
             finger_vel]
        )  # fmt: skip

    def _observation(self) -> tuple[Observation, float]:
        observation = self._features()
        if self._base >= 0:  # Stack: on top of cube B, wherever B is now
            self._goal = FRAME.position(self._data.xpos[self._base]) + np.array(
                [0.0, 0.0, self._stack_height]
            )
        achieved = observation[3:6].copy() if self._with_object else observation[0:3].copy()
        obs = {"observation": observation, "achieved_goal": achieved, "desired_goal": self._goal.copy()}
        d = achieved - self._goal
        success = math.sqrt(float(d @ d)) < self.task_spec.distance_threshold
        return obs, 0.0 if success else -1.0

    def _sample_goal(self) -> np.ndarray:
        rng = self._env.rng
        if self._task == "Reach":
            start = FRAME.position(self._data.site_xpos[self._eef])
            return start + rng.uniform(-TARGET_RANGE, TARGET_RANGE, size=3)
        xy = FRAME.position(np.array([0.0, 0.0, self._rest_z]))
        goal = xy + np.array([*rng.uniform(-TARGET_RANGE, TARGET_RANGE, size=2), 0.0])
        if self._task == "PickAndPlace" and rng.uniform() < 0.5:
            goal[2] += rng.uniform(0.0, AIR_HEIGHT)
        return goal

    # --- the Gymnasium API -----------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:  # robosuite draws placements and joint noise from env.rng; so do goals
            self._env.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state
        self._env.reset()
        if self._base < 0:
            self._goal = self._sample_goal()
        obs, reward = self._observation()
        return obs, {"is_success": np.float32(reward == 0.0)}

    def step(self, action: np.ndarray) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        raw = np.empty(4)
        raw[:3] = FRAME.to_simulator(a[:3])
        raw[3] = 1.0 if self._gripper_blocked else -a[3]
        self._env.step(raw)
        obs, reward = self._observation()
        return obs, reward, False, False, {"is_success": np.float32(reward == 0.0)}

    def random_generators(self) -> list[np.random.Generator]:
        return [self.np_random, self._env.rng]

    def render(self) -> np.ndarray | None:
        """With ``render_mode="rgb_array"``, the scene seen by ``RENDER_CAMERA`` (uint8, H x W x 3,
        top row first: MuJoCo's offscreen buffer starts at the bottom row, so it is flipped). The
        adapters' goals are not part of robosuite's scene: no goal marker is drawn."""
        if self.render_mode != "rgb_array":
            return None
        frame = self._env.sim.render(width=RENDER_SIZE, height=RENDER_SIZE, camera_name=RENDER_CAMERA)
        return np.ascontiguousarray(np.flipud(frame))

    def close(self) -> None:
        self._env.close()
