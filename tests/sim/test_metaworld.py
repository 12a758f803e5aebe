"""Meta-World v3 adapters: every check passes, Meta-World's own success agrees with ours."""

import itertools

import metaworld  # noqa: F401  (a missing install fails these tests; it does not skip them)
import numpy as np
import pytest
from sb3_check import assert_sb3_checks_pass

from modbench.core.checks import check_task
from modbench.core.registry import make_task, task_ids, task_spec

#: Meta-World's own action scale (SawyerXYZEnv's default), which its scripted policies assume
METAWORLD_ACTION_SCALE = 0.01
METAWORLD = [t for t in task_ids() if task_spec(t).simulator == "metaworld"]


def _expert(task):
    import metaworld.policies as p

    env_name = task_spec(task).reference_kwargs["env_name"]
    name = "Sawyer" + "".join(w.capitalize() for w in env_name.split("-")[:-1]) + "V3Policy"
    return getattr(p, name)()


def _expert_action(env, policy):
    """Meta-World's scripted policy on its full observation (goal included), as a canonical action.

    The policies are written for Meta-World's own action scale (1 = 1 cm of mocap motion per step);
    the adapter's is Fetch's (1 = 5 cm), so their actions, clipped to [-1, 1] as Meta-World clips
    them, are scaled by 0.01 / ACTION_SCALE: the mocap then moves as under Meta-World's own scale.
    """
    from modbench.tasks.metaworld_tasks import ACTION_SCALE, FRAME

    inner = env.unwrapped
    raw = inner.raw_observation.copy()
    raw[-3:] = inner._env._target_pos  # the partially observable observation hides the goal
    a = np.clip(policy.get_action(raw), -1.0, 1.0)  # what Meta-World does, before scaling
    move = FRAME.vector(np.asarray(a[:3], dtype=np.float64)) * (METAWORLD_ACTION_SCALE / ACTION_SCALE)
    return np.array([*move, -a[3]], dtype=np.float32)


def test_six_metaworld_tasks_are_registered():
    assert len(METAWORLD) == 6
    assert {task_spec(t).reference_kwargs["env_name"] for t in METAWORLD} >= {
        "reach-v3", "push-v3", "pick-place-v3"
    }  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("task", METAWORLD)
def test_check_task_passes(task):
    failed = [f"{r.name}: {r.message}" for r in check_task(task) if not r.passed]
    assert failed == []


@pytest.mark.parametrize("task", METAWORLD)
def test_metaworld_success_agrees_with_ours_along_expert_rollouts(task):
    env, policy = make_task(task), _expert(task)
    steps = successes = 0
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        for _ in range(task_spec(task).max_episode_steps):
            obs, reward, terminated, truncated, info = env.step(_expert_action(env, policy))
            assert bool(info["success"]) == bool(info["is_success"]), (task, seed, info)
            assert (reward == 0.0) == bool(info["is_success"])
            steps += 1
            successes += int(info["is_success"])
            if terminated or truncated:
                break
    # Meta-World's own expert, acting through the canonical action, succeeds within our episode length
    assert 0 < successes < steps


@pytest.mark.parametrize("task", METAWORLD)
def test_features_are_consistent_with_one_another(task):
    env = make_task(task)
    layout = env.unwrapped.layout
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    previous = obs["observation"]
    for _ in range(30):
        obs, *_ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        o = obs["observation"]
        # the hand body's displacement (the velocity) equals the gripper centre's, orientation fixed
        moved = layout.get(o, "ee_pos") - layout.get(previous, "ee_pos")
        np.testing.assert_allclose(layout.get(o, "ee_velp"), moved, atol=2e-3)
        if "object_pos" in layout.features:
            rel = layout.get(o, "object_pos") - layout.get(o, "ee_pos")
            np.testing.assert_allclose(layout.get(o, "object_rel_pos"), rel, atol=1e-12)
            np.testing.assert_array_equal(obs["achieved_goal"], layout.get(o, "object_pos"))
        else:
            np.testing.assert_array_equal(obs["achieved_goal"], layout.get(o, "ee_pos"))
        previous = o


def test_canonical_axes_are_the_robot_base_axes():
    """+x moves the hand away from the Sawyer's base (Meta-World +y), +z up, gripper +1 opens.

    At Fetch's scale: five steps of a unit action move the gripper centre 9-12 cm along the axis
    (Fetch: 16 cm; Meta-World's mocap leads its hand, which needs ~5 steps to reach 3.5-5 cm a step),
    where Meta-World's own scale (1 cm) moved it about 2 cm.
    """
    env = make_task("modbench/MetaWorldReach-v0")
    layout = env.unwrapped.layout
    for axis, sign in itertools.product(range(3), (1.0, -1.0)):
        obs, _ = env.reset(seed=0)
        start = layout.get(obs["observation"], "ee_pos")
        action = np.zeros(4, dtype=np.float32)
        action[axis] = sign
        for _ in range(5):
            obs, *_ = env.step(action)
        move = layout.get(obs["observation"], "ee_pos") - start
        assert sign * move[axis] > 0.08 and np.all(np.abs(np.delete(move, axis)) < 0.02), (axis, move)
        raw = env.unwrapped.raw_observation
        if axis == 0:
            assert sign * (raw[1] - raw[19]) > 0  # Meta-World's hand moved along +y
    obs, _ = env.reset(seed=0)
    for _ in range(15):
        obs, *_ = env.step(np.array([0, 0, 0, -1], dtype=np.float32))
    closed = layout.get(obs["observation"], "gripper_state")
    for _ in range(15):
        obs, *_ = env.step(np.array([0, 0, 0, 1], dtype=np.float32))
    assert np.all(layout.get(obs["observation"], "gripper_state") > closed + 0.01)


@pytest.mark.parametrize("task", METAWORLD)
def test_sb3_check_env_passes(task):
    assert_sb3_checks_pass(task)


@pytest.mark.slow
def test_sb3_sac_with_her_trains_on_modbench_metaworld_reach():
    from stable_baselines3 import SAC, HerReplayBuffer

    env = make_task("modbench/MetaWorldReach-v0")
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        learning_starts=150,
        batch_size=64,
        policy_kwargs={"net_arch": [64, 64]},
        seed=0,
        verbose=0,
    )
    model.learn(total_timesteps=300)
    sample = model.replay_buffer.sample(256)
    assert set(np.unique(sample.rewards.numpy())) <= {-1.0, 0.0}
    assert (sample.rewards.numpy() == 0.0).any()  # relabelled through our batched compute_reward


def test_perf_adapters_covers_metaworld(capsys):
    from modbench.cli import main

    main(["perf", "adapters", "--task", "modbench/MetaWorldReach-v0", "--steps", "200", "--chunks", "2",
          "--min-ratio", "0"])  # fmt: skip
    out = capsys.readouterr().out
    assert "Meta-World/MT1" in out and "ratio" in out
