"""Every transfer baseline starts its target phase from what its pre-training produced, not from a
fresh network: the copy (finetune), the meta-initialization (reptile, maml_fo) or the jointly
trained learner itself (mtl_onehot, mtl_multihead), normalizer statistics included."""

import sys

import numpy as np
import pytest

from modbench.baselines import pretraining
from modbench.core.budget import Budget
from modbench.learn.agents import make_agent
from modbench.learn.ddpg import learner_tensors

SMALL = {"hidden": (8, 8), "batch_size": 16}
TINY = Budget(epochs=1, cycles=2, updates_per_cycle=2, test_episodes=2)
SOURCE, TARGET = "modbench/ToyReach-v0", "modbench/ToyPush-v0"


def _snapshot(learner):
    """A copy of the learner's tensors (``learner_tensors`` shares their memory)."""
    return {k: np.array(v, copy=True) for k, v in learner_tensors(learner).items()}


def _start_of_the_target_phase(name, monkeypatch):
    """Pre-train ``name`` on TINY; return (what pre-training handed over, the fresh target learner's
    state, the state the target phase starts from). The target phase itself is not run."""
    agent = make_agent(name, sources=[SOURCE], **SMALL)
    module = sys.modules[type(agent).__module__]
    seen: dict[str, dict[str, np.ndarray]] = {}

    canonical_learner = pretraining.canonical_learner

    def fresh_learner(*args, **kwargs):
        learner = canonical_learner(*args, **kwargs)
        seen.setdefault("fresh", _snapshot(learner))  # the first learner made: the one that
        return learner  # trains on the sources (mtl) or the source network (finetune)

    def start(learner, *args, **kwargs):
        seen["start"] = _snapshot(learner)
        return []

    monkeypatch.setattr(pretraining, "canonical_learner", fresh_learner)  # what the agents call
    monkeypatch.setattr(pretraining, "train_target", start)
    if name == "finetune":
        original = module.learner_tensors

        def handed_over(learner):
            seen["pretrained"] = original(learner)
            return seen["pretrained"]

        monkeypatch.setattr(module, "learner_tensors", handed_over)
    elif name in ("reptile", "maml_fo"):
        meta_train = agent.meta_train

        def meta(*args):
            seen["pretrained"] = meta_train(*args)
            return seen["pretrained"]

        monkeypatch.setattr(agent, "meta_train", meta)
    agent.train(TARGET, TINY, seed=0)
    return seen.get("pretrained"), seen["fresh"], seen["start"]


@pytest.mark.parametrize("name", ["finetune", "reptile", "maml_fo", "mtl_onehot", "mtl_multihead"])
def test_the_target_phase_starts_from_the_pretrained_parameters(name, monkeypatch):
    pretrained, fresh, start = _start_of_the_target_phase(name, monkeypatch)
    if pretrained is not None:  # a copy was handed over: the target starts from exactly it
        assert set(pretrained) <= set(start)
        for key, value in pretrained.items():
            np.testing.assert_array_equal(start[key], value, err_msg=key)
        assert any(k.startswith("obs_norm.") for k in pretrained)  # normalizers travel with the weights
    # and pre-training changed the network: the start is not a freshly initialized one
    moved = [
        k for k in fresh if k.startswith(("actor.", "critic.")) and not np.array_equal(fresh[k], start[k])
    ]
    assert moved, "the target phase starts from untrained weights"
    assert not np.array_equal(fresh["obs_norm.sum"], start["obs_norm.sum"])
