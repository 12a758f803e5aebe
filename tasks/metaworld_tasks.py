"""Meta-World v3 (``metaworld`` 3.1) tasks behind the GoalTask interface.

Each adapter wraps one Meta-World environment class (the one ``gymnasium.make("Meta-World/MT1",
env_name=...)`` builds) and maps it onto the canonical features and action:

- **Frame.** The Sawyer faces Meta-World's +y, so canonical x (forward from the robot base) is
  Meta-World's y, canonical y (the robot's left) is Meta-World's -x, z is up; the table point
  (0, 0.65, 0), centre of the object-spawn regions, lands on ``CANONICAL_TABLE_ANCHOR`` (Fetch's).
- **Features** from the 39-dim observation: ``ee_pos`` is the gripper centre (Meta-World's
  ``tcp_center``, which its reach success test uses; 4.5 cm below the ``hand`` body of the
  observation), ``gripper_state`` the opening (observation[3], a fraction of 0.1 m) as two finger
  offsets of ``0.05 * opening`` m each (Fetch's finger joints are 0.05 m when open), the object
  position and its quaternion as Euler angles; every velocity is the difference between the
  current half (observation[0:18]) and the previous-frame half (observation[18:36]) of the
  observation, per control step, as Fetch's are.
- **Action.** x, y, z rotated into Meta-World's axes; 1 moves the mocap target 5 cm a step
  (``ACTION_SCALE``, Fetch's scale; Meta-World's own ``action_scale`` is 1 cm), so one canonical
  action means about the same displacement in every simulator. Meta-World's mocap accumulates the
  deltas and the hand follows it within a few steps: a held unit action moves the gripper centre
  0.4, 1.3, 2.2, 2.9, 3.4-4.9 cm in successive steps (Fetch: 3.0, then 3.3 cm; robosuite 1 = 5 cm
  too). At Meta-World's 1 cm the hand moved 0.1-0.9 cm a step, exploration spread the achieved
  goals by ~2 cm per episode while reach-v3's goals lie 21-35 cm from the start, and DDPG+HER never
  succeeded (0.00 up to 54,000 steps). The gripper sign is flipped (canonical and Fetch: +1 opens;
  Meta-World: +1 closes).
- **Goals.** ``desired_goal`` is Meta-World's target (``_target_pos``, hidden from its own
  partially observable observation); ``achieved_goal`` is the gripper centre (reach) or the
  object; success is Meta-World's own success distance (0.05 m for reach and push, 0.07 m for the
  others), so ``info["is_success"]`` agrees with Meta-World's ``info["success"]``
  (``tests/sim/test_metaworld.py`` checks it along rollouts of Meta-World's scripted policies).
- **Goal distribution.** MT1 draws every episode from 50 goals fixed when the benchmark is built;
  a goal-conditioned benchmark wants the whole distribution, so the adapter samples a fresh
  object/goal vector from the same ``_random_reset_space`` at every reset, with its seeded
  generator.
- **Episode length.** Meta-World's 500 steps are long for HER (gamma = 1 - 1/T, and ten times
  Fetch's 50). T is the smallest multiple of 50 at least 1.2 x the step at which Meta-World's own
  scripted policy (``metaworld.policies``) first succeeded in the slowest of 20 episodes (for
  shelf-place the 19th; its slowest took 262): reach 83 -> 100, push 70 -> 100, pick-place
  61 -> 100, push-wall 93 -> 150, pick-place-wall 102 -> 150, shelf-place 109 -> 150. Those
  policies are written for Meta-World's 1 cm scale (their actions, clipped to [-1, 1], are scaled
  by 0.01 / ``ACTION_SCALE`` to give the same mocap motion here), and so move at most 1 cm a step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from modbench.core.errors import SpecError
from modbench.core.features import CanonicalFrame
from modbench.core.spec import ALL_FEATURES, ARM_FEATURES, TaskSpec
from modbench.core.task import GoalTask, Observation
from modbench.tasks.catalog import catalog_spec

FRAME = CanonicalFrame(((0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)), (0.0, 0.65, 0.0))
#: Meta-World's gripper opening (observation[3]) is the claws' distance over 0.1 m; each canonical
#: finger offset is half of that distance.
FINGER_PER_OPENING = 0.05
#: metres the mocap target moves per unit of action per step: Fetch's 0.05 (Meta-World's own: 0.01)
ACTION_SCALE = 0.05


@dataclass(frozen=True)
class _Variant:
    env_name: str
    episode_steps: int
    threshold: float
    with_object: bool  # False: a reach task
    text: str


_VARIANTS: dict[str, _Variant] = {
    "Reach": _Variant("reach-v3", 100, 0.05, False, "move the gripper centre to a point in the air"),
    "Push": _Variant("push-v3", 100, 0.05, True, "push a puck to a goal on the table"),
    "PickPlace": _Variant(
        "pick-place-v3", 100, 0.07, True, "pick a puck up and place it at a goal in the air"
    ),
    "PushWall": _Variant("push-wall-v3", 150, 0.07, True, "push a puck around a wall to a goal on the table"),
    "PickPlaceWall": _Variant(
        "pick-place-wall-v3", 150, 0.07, True, "pick a puck up and carry it over a wall to a goal"
    ),
    "ShelfPlace": _Variant("shelf-place-v3", 150, 0.07, True, "pick a block up and place it on a shelf"),
}


def _spec(name: str, v: _Variant) -> TaskSpec:
    return catalog_spec(
        f"modbench/MetaWorld{name}-v0", simulator="metaworld", robot="sawyer",
        max_episode_steps=v.episode_steps, distance_threshold=v.threshold,
        features=ALL_FEATURES if v.with_object else ARM_FEATURES,
        description=f"{v.text} (Meta-World {v.env_name})", reference_env="Meta-World/MT1",
        reference_kwargs={"env_name": v.env_name, "max_episode_steps": v.episode_steps},
    )  # fmt: skip


METAWORLD_TASKS: dict[str, TaskSpec] = {name: _spec(name, v) for name, v in _VARIANTS.items()}


# FRAME as plain floats: the per-step feature arithmetic below is on a handful of scalars, where
# Python floats cost a fraction of small NumPy operations (the adapter's overhead budget is 10%)
_R = FRAME.matrix.tolist()
_SHIFT = FRAME.position(np.zeros(3)).tolist()
_EPS4 = float(np.finfo(np.float64).eps * 4.0)


def _vec(x: float, y: float, z: float) -> list[float]:
    """Simulator axes -> canonical axes."""
    return [r[0] * x + r[1] * y + r[2] * z for r in _R]


def _pos(x: float, y: float, z: float) -> list[float]:
    """Simulator position -> canonical position."""
    return [r[0] * x + r[1] * y + r[2] * z + t for r, t in zip(_R, _SHIFT, strict=True)]


def _quat_xyzw_to_mat(x: float, y: float, z: float, w: float) -> list[list[float]]:
    """Quaternion (x, y, z, w), Meta-World's (scipy's) order -> rotation matrix (normalized first)."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]


def _mat2euler(m: list[list[float]]) -> tuple[float, float, float]:
    """Euler angles of a rotation matrix, the convention of Fetch's (gymnasium-robotics) mat2euler."""
    cy = math.sqrt(m[2][2] * m[2][2] + m[1][2] * m[1][2])
    if cy > _EPS4:
        return -math.atan2(m[1][2], m[2][2]), -math.atan2(-m[0][2], cy), -math.atan2(m[0][1], m[0][0])
    return 0.0, -math.atan2(-m[0][2], cy), -math.atan2(-m[1][0], m[1][1])


def _relative_rotation_vector(q: list[float], p: list[float]) -> tuple[float, float, float]:
    """Axis times angle of the rotation from quaternion ``p`` to ``q`` (both x, y, z, w), world axes."""
    qx, qy, qz, qw = q
    px, py, pz, pw = -p[0], -p[1], -p[2], p[3]  # the conjugate of p
    w = qw * pw - qx * px - qy * py - qz * pz
    x = qw * px + qx * pw + qy * pz - qz * py
    y = qw * py - qx * pz + qy * pw + qz * px
    z = qw * pz + qx * py - qy * px + qz * pw
    if w < 0.0:  # the shorter way round
        w, x, y, z = -w, -x, -y, -z
    sin = math.sqrt(x * x + y * y + z * z)
    if sin < 1e-12:
        return 2.0 * x, 2.0 * y, 2.0 * z
    scale = 2.0 * math.atan2(sin, w) / sin
    return scale * x, scale * y, scale * z


def canonical_observation(raw_obs: np.ndarray, tcp: np.ndarray, with_object: bool) -> np.ndarray:
    """Meta-World's 39-dim observation and gripper centre -> the canonical feature vector.

    Without the object: ``ee_pos, gripper_state, ee_velp, gripper_vel`` (10); with it, all 25.
    """
    r = raw_obs.tolist()
    finger, finger_vel = FINGER_PER_OPENING * r[3], FINGER_PER_OPENING * (r[3] - r[21])
    ee = _pos(*tcp.tolist())
    ee_vel = _vec(r[0] - r[18], r[1] - r[19], r[2] - r[20])
    if not with_object:
        return np.array([*ee, finger, finger, *ee_vel, finger_vel, finger_vel])
    obj = _pos(r[4], r[5], r[6])
    obj_vel = _vec(r[4] - r[22], r[5] - r[23], r[6] - r[24])
    velr = _vec(*_relative_rotation_vector(r[7:11], r[25:29]))
    m = _quat_xyzw_to_mat(*r[7:11])
    columns = list(zip(*m, strict=True))
    rotated = [[a * x + b * y + c * z for x, y, z in columns] for a, b, c in _R]
    return np.array(
        [
            *ee, *obj, obj[0] - ee[0], obj[1] - ee[1], obj[2] - ee[2], finger, finger,
            *_mat2euler(rotated), obj_vel[0] - ee_vel[0], obj_vel[1] - ee_vel[1], obj_vel[2] - ee_vel[2],
            *velr, *ee_vel, finger_vel, finger_vel,
        ]
    )  # fmt: skip


def simulator_action(action: np.ndarray) -> np.ndarray:
    """Canonical action -> Meta-World's: x, y, z into its axes, gripper sign flipped, clipped."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    raw = np.empty(4, dtype=np.float32)
    raw[:3] = FRAME.to_simulator(a[:3])
    raw[3] = -a[3]
    return raw


class MetaWorldTask(GoalTask):
    """One Meta-World task; ``task`` is a key of ``METAWORLD_TASKS``; ``spec`` replaces its spec."""

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 80}

    def __init__(self, task: str, render_mode: str | None = None, spec: TaskSpec | None = None) -> None:
        super().__init__(spec or METAWORLD_TASKS[task])
        import mujoco
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS

        variant = _VARIANTS[task]
        if self.task_spec.features != METAWORLD_TASKS[task].features:
            raise SpecError(
                f"{self.task_spec.id}: a Meta-World {task} task provides the features "
                f"{list(METAWORLD_TASKS[task].features)}, not {list(self.task_spec.features)}"
            )
        raw: Any = ALL_V3_ENVIRONMENTS[variant.env_name](render_mode=render_mode)  # type: ignore[arg-type]
        # what MT1's set_task does, minus the frozen goal: sample every reset from the seeded generator
        raw._set_task_called = True
        raw._freeze_rand_vec = False
        raw.seeded_rand_vec = True
        raw.max_path_length = max(raw.max_path_length, self.task_spec.max_episode_steps)
        raw.action_scale = ACTION_SCALE
        self._env = raw
        self._mujoco = mujoco
        # tcp_center (the fingers' midpoint), with the two site ids looked up once
        self._fingers = [
            mujoco.mj_name2id(raw.model, mujoco.mjtObj.mjOBJ_SITE, name)
            for name in ("rightEndEffector", "leftEndEffector")
        ]
        self._achieved = slice(3, 6) if variant.with_object else slice(0, 3)
        self._with_object = variant.with_object
        self._threshold = self.task_spec.distance_threshold
        self.render_mode = render_mode
        #: Meta-World's own 39-dim observation of the latest reset or step (for its scripted policies)
        self.raw_observation = np.zeros(39)

    def _observation(self, raw_obs: np.ndarray) -> tuple[Observation, float]:
        """The GoalTask observation and its sparse reward (0 on success, else -1)."""
        self.raw_observation = raw_obs
        xpos = self._env.data.site_xpos
        tcp = 0.5 * (xpos[self._fingers[0]] + xpos[self._fingers[1]])
        observation = canonical_observation(raw_obs, tcp, self._with_object)
        achieved = observation[self._achieved].copy()
        desired = np.array(_pos(*self._env._target_pos.tolist()))
        obs = {"observation": observation, "achieved_goal": achieved, "desired_goal": desired}
        (ax, ay, az), (dx, dy, dz) = achieved.tolist(), desired.tolist()
        distance = math.sqrt((ax - dx) ** 2 + (ay - dy) ** 2 + (az - dz) ** 2)  # as compute_reward
        return obs, 0.0 if distance < self._threshold else -1.0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        super().reset(seed=seed)
        raw = self._env
        raw.np_random = self.np_random  # Meta-World samples object and goal from it
        # SawyerXYZEnv.reset runs reset_model (50 hand-settling steps) twice: once itself, then again
        # through MujocoEnv.reset after mj_resetData has discarded the first. Once is the same state.
        raw.curr_path_length = 0
        self._mujoco.mj_resetData(raw.model, raw.data)
        raw_obs = raw.reset_model()
        raw._prev_obs = raw_obs[:18].copy()
        raw_obs[18:36] = raw._prev_obs
        if self.render_mode == "human":
            raw.render()
        obs, reward = self._observation(raw_obs)
        return obs, {"is_success": np.float32(reward == 0.0)}

    def step(self, action: np.ndarray) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        raw_obs, _, _, _, info = self._env.step(simulator_action(action))
        obs, reward = self._observation(raw_obs)
        info["is_success"] = np.float32(reward == 0.0)
        # Meta-World never terminates; the episode length is TimeLimit's (task_spec.max_episode_steps)
        return obs, reward, False, False, info

    def render(self) -> Any:
        return self._env.render()

    def close(self) -> None:
        self._env.close()
