"""Multi-task baselines: task-conditioned networks, combined batches, the agents on toy tasks."""

import dataclasses

import numpy as np
import pytest
import torch

from modbench.baselines.mtl import MultiTaskLearner, TaskConditioned, TaskContext
from modbench.core.budget import Budget
from modbench.core.errors import ModbenchError
from modbench.core.modules import sparse_reward
from modbench.learn.agents import make_agent
from modbench.learn.ddpg import DDPGConfig
from modbench.learn.replay import HERBuffer, Segment

SMALL = {"hidden": (8, 8), "batch_size": 16}
TINY = Budget(epochs=1, cycles=2, updates_per_cycle=2, test_episodes=2)


def test_multihead_rows_use_their_own_head_and_onehot_rows_their_own_code():
    context = TaskContext()
    net = TaskConditioned(5, (4, 4), 2, slots=3, heads=True, context=context)
    x = torch.randn(6, 5)
    context.rows = torch.tensor([0, 1, 2, 0, 1, 2])
    mixed = net(x)
    for slot in range(3):
        context.rows, context.slot = None, slot
        alone = net(x)
        torch.testing.assert_close(mixed[slot::3], alone[slot::3])
        torch.testing.assert_close(alone, net.head[slot](net.trunk(x)))
    onehot = TaskConditioned(5, (4,), 2, slots=2, heads=False, context=context)
    context.slot = 0
    first = onehot(x)
    context.slot = 1
    assert not torch.allclose(first, onehot(x))


def _learner(heads):
    config = DDPGConfig(**SMALL)
    reward = lambda a, d: sparse_reward(a, d, 0.05)  # noqa: E731
    learner = MultiTaskLearner(
        slots=2, heads=heads, obs_dim=25, goal_dim=3, action_dim=4, max_length=10, reward_fn=reward,
        config=config, seed=0,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    for slot, task in enumerate(("a", "b")):
        learner.add_task(task, slot, HERBuffer(25, 3, 4, 10, 1000, reward))
        learner.select(task)
        learner.store(
            [
                Segment(
                    rng.normal(size=(11, 25)).astype(np.float32),
                    rng.normal(size=(11, 3)).astype(np.float32),
                    rng.normal(size=(10, 3)).astype(np.float32),
                    rng.uniform(-1, 1, (10, 4)).astype(np.float32),
                )  # fmt: skip
            ]
        )
    return learner


def test_an_update_trains_only_the_heads_of_the_tasks_in_its_batch():
    learner = _learner(heads=True)
    before = {k: v.clone() for k, v in learner.policy.actor.state_dict().items()}
    learner.trained = ["a"]
    learner.update()
    after = learner.policy.actor.state_dict()
    assert not torch.equal(before["head.0.0.weight"], after["head.0.0.weight"])
    assert torch.equal(before["head.1.0.weight"], after["head.1.0.weight"])  # task b's head untouched
    assert not torch.equal(before["trunk.0.weight"], after["trunk.0.weight"])
    assert learner.context.rows is None  # acting is conditioned on the selected task again
    learner.trained = ["a", "b"]
    learner.update()
    assert not torch.equal(before["head.1.0.weight"], learner.policy.actor.state_dict()["head.1.0.weight"])


@pytest.mark.parametrize("name", ["mtl_onehot", "mtl_multihead"])
def test_multitask_agents_pretrain_jointly_then_train_the_target(name):
    sources = ["modbench/ToyReach-v0"]
    agent = make_agent(name, sources=sources, pretrain_epochs=2, **SMALL)
    curve = agent.train("modbench/ToyPush-v0", TINY, seed=0)
    assert [p.env_steps for p in curve] == [0, 200]
    info = agent.run_info()["pretraining"]
    assert info["env_steps"] == {sources[0]: 400} and info["updates"] == 8
    assert info["target_slot"] == "new" and info["joint"] is False


@pytest.mark.parametrize("settings", [{}, {"joint": True, "target_slot": "modbench/ToyPush-v0"}])
def test_a_resumed_multitask_run_ends_with_the_same_curve(tmp_path, settings):
    kwargs = {"sources": ["modbench/ToyPush-v0"], **SMALL, **settings}
    full = dataclasses.replace(TINY, epochs=2)

    def rows(curve):
        return [p.row() | {"wall_s": 0.0} for p in curve]

    uninterrupted = rows(make_agent("mtl_multihead", **kwargs).train("modbench/ToyReach-v0", full, 3))
    checkpoint = tmp_path / "checkpoint"
    make_agent("mtl_multihead", **kwargs).train("modbench/ToyReach-v0", TINY, 3, checkpoint=checkpoint)
    resumed = make_agent("mtl_multihead", **kwargs).train(
        "modbench/ToyReach-v0", full, 3, checkpoint=checkpoint
    )
    assert rows(resumed) == uninterrupted


def test_multitask_settings_are_checked():
    with pytest.raises(ModbenchError, match="target_slot must be 'new' or one of the sources"):
        make_agent("mtl_onehot", sources=["modbench/ToyReach-v0"], target_slot="modbench/FetchPush-v0")
    with pytest.raises(ModbenchError, match="joint: expected true or false"):
        make_agent("mtl_multihead", sources=["modbench/ToyReach-v0"], joint="yes")
