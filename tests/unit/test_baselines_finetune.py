"""The canonical input and source budget the transfer baselines share, and ``finetune``."""

import numpy as np
import pytest

from modbench.baselines.pretraining import CANONICAL_DIM, CanonicalController, Pretraining
from modbench.core.budget import Budget
from modbench.core.errors import ModbenchError
from modbench.core.registry import task_spec
from modbench.learn.agents import make_agent
from modbench.learn.ddpg import DDPGConfig, DDPGLearner

SMALL = {"hidden": (8, 8), "batch_size": 16}
TINY = Budget(epochs=1, cycles=2, updates_per_cycle=2, test_episodes=2)


def test_observations_are_scattered_into_the_canonical_columns():
    spec = task_spec("modbench/ToyReach-v0")  # ee_pos, ee_velp
    learner = DDPGLearner(CANONICAL_DIM, 3, 4, 50, lambda a, d: a[..., 0], DDPGConfig(**SMALL), seed=0)
    embedded = CanonicalController(learner, spec).embed(np.arange(12.0).reshape(2, 6))
    assert embedded.shape == (2, 25)
    np.testing.assert_array_equal(embedded[0, 0:3], [0, 1, 2])  # ee_pos: canonical columns 0-2
    np.testing.assert_array_equal(embedded[0, 20:23], [3, 4, 5])  # ee_velp: columns 20-22
    assert np.count_nonzero(embedded[:, 3:20]) == 0 and np.count_nonzero(embedded[:, 23:]) == 0
    push = task_spec("modbench/ToyPush-v0")
    assert CanonicalController(learner, push).columns.size == len(
        np.unique(CanonicalController(learner, push).columns)
    )


def test_the_source_budget_is_shared_equally_by_the_sources():
    two = Pretraining.parse("x", ["a", "b"], 2, 5)
    assert two.total_cycles(TINY) == 10 and two.cycles_per_source("x", TINY) == 5
    assert Pretraining.parse("x", "a", 1, None).total_cycles(TINY) == TINY.cycles
    with pytest.raises(ModbenchError, match="cannot be shared by 3 sources"):
        Pretraining.parse("x", ["a", "b", "c"], 1, None).cycles_per_source("x", TINY)
    for sources, epochs, cycles, message in (
        ([], 1, None, "non-empty list"),
        (["a", "a"], 1, None, "repeated source"),
        (["a"], 0, None, "pretrain_epochs must be an integer >= 1"),
        (["a"], 1, 0, "pretrain_cycles must be an integer >= 1"),
    ):
        with pytest.raises(ModbenchError, match=message):
            Pretraining.parse("x", sources, epochs, cycles)


def test_finetune_pretrains_its_source_for_the_stated_budget_and_trains_the_target():
    agent = make_agent("finetune", sources=["modbench/ToyReach-v0"], pretrain_epochs=2, **SMALL)
    curve = agent.train("modbench/ToyPush-v0", TINY, seed=0)
    assert [p.env_steps for p in curve] == [0, 200]  # the target's budget, as ddpg_her's
    info = agent.run_info()["pretraining"]
    assert info["env_steps"] == {"modbench/ToyReach-v0": 2 * 2 * 2 * 50} and info["updates"] == 8
    assert agent.settings()["pretrain_epochs"] == 2 and agent.settings()["sources"] == [
        "modbench/ToyReach-v0"
    ]


def test_finetune_copies_one_network():
    with pytest.raises(ModbenchError, match="copies one source network"):
        make_agent("finetune", sources=["modbench/ToyReach-v0", "modbench/FetchReach-v0"])


@pytest.mark.parametrize("agent", ["finetune", "mtl_onehot", "reptile"])
def test_a_diverging_pre_training_stops_with_one_line(agent):
    # learning rates this large turn the weights to inf in the first updates: the losses are NaN
    diverging = {**SMALL, "lr_actor": 1e38, "lr_critic": 1e38}
    trainer = make_agent(agent, sources=["modbench/ToyReach-v0"], **diverging)
    with pytest.raises(
        ModbenchError,
        match="training diverged in (pre-training on modbench/ToyReach-v0|multi-task pre-training)",
    ):
        trainer.train("modbench/ToyPush-v0", TINY, seed=0)
