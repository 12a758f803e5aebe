"""robosuite adapters (Panda, OSC_POSITION): every check passes, HER clients train on them."""

import numpy as np
import pytest
import robosuite  # noqa: F401  (a missing install fails these tests; it does not skip them)
from sb3_check import assert_sb3_checks_pass

from modbench.core.checks import check_task
from modbench.core.registry import make_task, task_ids, task_spec

ROBOSUITE = [t for t in task_ids() if task_spec(t).simulator == "robosuite"]


def test_four_robosuite_tasks_are_registered():
    assert {t.split("/")[1] for t in ROBOSUITE} == {
        "RobosuiteReach-v0", "RobosuitePush-v0", "RobosuitePickAndPlace-v0", "RobosuiteStack-v0"
    }  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("task", ROBOSUITE)
def test_check_task_passes(task):
    failed = [f"{r.name}: {r.message}" for r in check_task(task) if not r.passed]
    assert failed == []


def test_canonical_axes_and_gripper_sign():
    """+x, +y, +z of the action move the gripper along +x, +y, +z; gripper +1 opens the fingers."""
    env = make_task("modbench/RobosuitePickAndPlace-v0")
    layout = env.unwrapped.layout
    obs, _ = env.reset(seed=0)
    for axis in range(3):
        start = layout.get(obs["observation"], "ee_pos")
        action = np.zeros(4, dtype=np.float32)
        action[axis] = 1.0
        for _ in range(5):
            obs, *_ = env.step(action)
        move = layout.get(obs["observation"], "ee_pos") - start
        assert move[axis] > 0.03 and np.all(np.abs(np.delete(move, axis)) < 0.02), (axis, move)
        # the velocity feature is the displacement per control step, in the same axes
        assert layout.get(obs["observation"], "ee_velp")[axis] > 0.005
    for _ in range(5):
        obs, *_ = env.step(np.array([0, 0, 0, -1], dtype=np.float32))
    closed = layout.get(obs["observation"], "gripper_state")
    for _ in range(5):
        obs, *_ = env.step(np.array([0, 0, 0, 1], dtype=np.float32))
    opened = layout.get(obs["observation"], "gripper_state")
    assert np.all(opened > closed + 0.005) and np.all(opened > 0)


def test_goals_drive_the_reward_not_robosuite():
    env = make_task("modbench/RobosuitePush-v0")
    obs, _ = env.reset(seed=4)
    compute = env.unwrapped.compute_reward
    assert compute(obs["achieved_goal"], obs["achieved_goal"], None) == 0.0
    assert compute(obs["achieved_goal"], obs["achieved_goal"] + 0.1, None) == -1.0
    # the stack goal is cube B's top, and follows it
    stack = make_task("modbench/RobosuiteStack-v0")
    obs, _ = stack.reset(seed=0)
    assert obs["desired_goal"][2] > obs["achieved_goal"][2] + 0.04


@pytest.mark.parametrize("task", ROBOSUITE)
def test_sb3_check_env_passes(task):
    assert_sb3_checks_pass(task)


@pytest.mark.slow
def test_sb3_sac_with_her_trains_on_modbench_robosuite_reach():
    from stable_baselines3 import SAC, HerReplayBuffer

    env = make_task("modbench/RobosuiteReach-v0")
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        learning_starts=100,
        batch_size=64,
        policy_kwargs={"net_arch": [64, 64]},
        seed=0,
        verbose=0,
    )
    model.learn(total_timesteps=150)
    sample = model.replay_buffer.sample(256)
    assert set(np.unique(sample.rewards.numpy())) <= {-1.0, 0.0}
    assert (sample.rewards.numpy() == 0.0).any()  # relabelled through our batched compute_reward


def test_perf_adapters_covers_robosuite(capsys):
    from modbench.cli import main

    main(["perf", "adapters", "--task", "modbench/RobosuiteReach-v0", "--steps", "20", "--chunks", "2",
          "--min-ratio", "0"])  # fmt: skip
    out = capsys.readouterr().out
    assert "robosuite-raw/Lift-v0" in out and "ratio" in out


def _place(robosuite_env, cube, position) -> None:
    """Teleport a free cube (upright) and recompute the simulator's derived quantities."""
    robosuite_env.sim.data.set_joint_qpos(cube.joints[0], np.concatenate([position, [1.0, 0.0, 0.0, 0.0]]))
    robosuite_env.sim.forward()


@pytest.mark.parametrize(
    ("where", "steps", "stacked"),
    [("on top of B", 3, True), ("beside B on the table", 3, False), ("10 cm above B, falling", 1, False)],
)
def test_stack_success_agrees_with_robosuites_own_check(where, steps, stacked):
    """The adapter's goal (cube A within 5 cm of B's top) and robosuite's ``Stack._check_success``
    (A lifted, touching B, not grasped) say the same thing in the states that decide the task."""
    env = make_task("modbench/RobosuiteStack-v0")
    simulator = env.unwrapped._env
    env.reset(seed=0)
    b = simulator.sim.data.body_xpos[simulator.cubeB_body_id].copy()
    top = float(simulator.cubeA.size[2] + simulator.cubeB.size[2])
    offset = {"on top of B": [0, 0, top + 0.002], "beside B on the table": [0.1, 0, 0],
              "10 cm above B, falling": [0, 0, top + 0.1]}[where]  # fmt: skip
    _place(simulator, simulator.cubeA, b + np.array(offset))
    for _ in range(steps):
        *_, info = env.step(np.zeros(4, dtype=np.float32))
    assert bool(simulator._check_success()) is stacked
    assert bool(info["is_success"]) is stacked


def test_pick_and_place_air_goal_implies_robosuites_lift_success():
    """With the goal in the air (more than Lift's 4 cm margin plus the threshold above the table),
    the adapter's success means the cube is lifted by robosuite's own ``Lift._check_success``; with
    the cube back on the table neither reports success."""
    env = make_task("modbench/RobosuitePickAndPlace-v0")
    task, simulator = env.unwrapped, env.unwrapped._env
    threshold = task.task_spec.distance_threshold
    for seed in range(50):
        obs, _ = env.reset(seed=seed)
        goal = obs["desired_goal"]
        if goal[2] - obs["achieved_goal"][2] > 0.04 + 2 * threshold:
            break
    else:
        raise AssertionError("no air goal high enough in 50 seeds")
    rest = simulator.sim.data.body_xpos[simulator.cube_body_id].copy()
    _place(simulator, simulator.cube, rest + (goal - obs["achieved_goal"]))  # the cube at the goal
    *_, info = env.step(np.zeros(4, dtype=np.float32))
    assert info["is_success"] == 1.0 and simulator._check_success()
    _place(simulator, simulator.cube, rest)
    *_, info = env.step(np.zeros(4, dtype=np.float32))
    assert info["is_success"] == 0.0 and not simulator._check_success()


@pytest.mark.parametrize("task", ["RobosuitePush-v0", "RobosuitePickAndPlace-v0", "RobosuiteStack-v0"])
def test_the_achieved_goal_is_the_cubes_position_not_the_grippers(task):
    """The object tasks' ``achieved_goal`` is the cube's position (cube A's in Stack) as the
    simulator holds it, in the canonical frame (a translation of robosuite's world axes), after
    random actions that take the gripper up and away from it."""
    from modbench.tasks.robosuite_tasks import FRAME

    env = make_task(f"modbench/{task}")
    simulator = env.unwrapped._env
    cube = simulator.cubeA_body_id if task == "RobosuiteStack-v0" else simulator.cube_body_id
    grip = simulator.robots[0].eef_site_id["right"]
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(8):
        action = rng.uniform(-1, 1, size=4).astype(np.float32)
        action[2] = 1.0  # up: away from the cube on the table
        obs, *_ = env.step(action)
    cube_pos = FRAME.position(simulator.sim.data.body_xpos[cube])
    grip_pos = FRAME.position(simulator.sim.data.site_xpos[grip])
    assert np.linalg.norm(cube_pos - grip_pos) > 0.1  # the gripper is away from the cube
    np.testing.assert_allclose(obs["achieved_goal"], cube_pos, atol=1e-9)
    # frame-free: the goal's offset from the gripper feature is the simulator's cube-to-gripper one
    ee = env.unwrapped.layout.get(obs["observation"], "ee_pos")
    raw = simulator.sim.data.body_xpos[cube] - simulator.sim.data.site_xpos[grip]
    np.testing.assert_allclose(obs["achieved_goal"] - ee, raw, atol=1e-9)
