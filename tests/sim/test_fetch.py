"""Fetch adapters: every check passes, third-party clients train on them unchanged."""

import gymnasium
import numpy as np
import pytest
from sb3_check import assert_sb3_checks_pass

from modbench.core.checks import check_task
from modbench.core.registry import make_task, task_ids, task_spec

FETCH = [t for t in task_ids() if task_spec(t).simulator == "gymnasium-robotics"]


def test_all_four_fetch_tasks_are_registered():
    assert len(FETCH) == 4


@pytest.mark.parametrize("task", FETCH)
def test_check_task_passes(task):
    failed = [f"{r.name}: {r.message}" for r in check_task(task) if not r.passed]
    assert failed == []


@pytest.mark.parametrize("task", FETCH)
def test_adapter_observations_equal_the_raw_env(task):
    spec = task_spec(task)
    raw, ours = gymnasium.make(spec.reference_env), make_task(task)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(30, 4)).astype(np.float32)
    a, _ = raw.reset(seed=5)
    b, _ = ours.reset(seed=5)
    for action in actions:
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
        a, ra, *_ = raw.step(action)
        b, rb, *_ = ours.step(action)
        assert ra == rb


@pytest.mark.parametrize("task", FETCH)
def test_sb3_check_env_passes(task):
    assert_sb3_checks_pass(task)


@pytest.mark.slow
def test_sb3_sac_with_her_trains_on_modbench_fetch_reach():
    from stable_baselines3 import SAC, HerReplayBuffer

    env = make_task("modbench/FetchReach-v0")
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
    model.learn(total_timesteps=300)
    buffer = model.replay_buffer
    assert buffer.size() > 0
    # HER relabelled transitions through our batched compute_reward: some are successes
    sample = buffer.sample(256)
    assert set(np.unique(sample.rewards.numpy())) <= {-1.0, 0.0}
    assert (sample.rewards.numpy() == 0.0).any()


def test_perf_adapters_prints_the_side_by_side_table(capsys):
    from modbench.cli import main

    # a functional test of the command (the ratio itself is shown by running it, not asserted here)
    main(
        [
            "perf",
            "adapters",
            "--task",
            "modbench/FetchReach-v0",
            "--steps",
            "200",
            "--chunks",
            "2",
            "--min-ratio",
            "0",
        ]
    )
    out = capsys.readouterr().out
    assert "FetchReach-v4" in out and "ratio" in out
