"""Reptile and first-order MAML: the meta-update arithmetic on problems with known answers, and
the agents on the toy tasks."""

import numpy as np
import pytest
import torch

from modbench.baselines.meta import (
    MetaParameters,
    apply_meta_gradient,
    learner_parameters,
    mean_gradients,
    query_gradient,
    reptile_gradient,
)
from modbench.core.budget import Budget
from modbench.core.errors import ModbenchError
from modbench.core.modules import sparse_reward
from modbench.learn.agents import make_agent
from modbench.learn.ddpg import DDPGConfig, DDPGLearner
from modbench.learn.replay import Segment

SMALL = {"hidden": (8, 8), "batch_size": 16}
TINY = Budget(epochs=1, cycles=2, updates_per_cycle=2, test_episodes=2)


def _quadratic_inner_loop(theta, centre, lr, steps):
    """SGD on L(w) = 0.5 * |w - c|^2 from theta: w_k = c + (1 - lr)^k (theta - c)."""
    w = theta.clone().requires_grad_(True)
    for _ in range(steps):
        loss = 0.5 * (w - centre).pow(2).sum()
        (grad,) = torch.autograd.grad(loss, w)
        w = (w - lr * grad).detach().requires_grad_(True)
    return w.detach()


def test_reptile_moves_the_meta_parameters_toward_the_adapted_ones_by_the_step_size():
    theta = torch.nn.Parameter(torch.tensor([1.0, -2.0, 0.5]))
    centres = [torch.tensor([3.0, 0.0, 0.5]), torch.tensor([-1.0, 2.0, 4.5])]
    adapted = [_quadratic_inner_loop(theta.detach(), c, lr=0.5, steps=1) for c in centres]
    # one SGD step of 0.5 from theta towards c is the midpoint of theta and c
    expected_phi = [(theta.detach() + c) / 2 for c in centres]
    for phi, want in zip(adapted, expected_phi, strict=True):
        torch.testing.assert_close(phi, want)
    step = 0.25
    before = theta.detach().clone()
    apply_meta_gradient(
        [theta], reptile_gradient([theta], [[phi] for phi in adapted]), torch.optim.SGD([theta], lr=step)
    )
    mean_phi = (adapted[0] + adapted[1]) / 2
    torch.testing.assert_close(theta.detach(), before + step * (mean_phi - before))
    # by hand: mean c = [1, 1, 2.5], mean phi = (theta + mean c) / 2 = [1, -0.5, 1.5]
    torch.testing.assert_close(theta.detach(), torch.tensor([1.0, -1.625, 0.75]))


def test_first_order_maml_update_is_the_query_gradient_at_the_adapted_parameters():
    theta = torch.nn.Parameter(torch.tensor([1.0, -2.0]))
    centre, query_centre = torch.tensor([3.0, 0.0]), torch.tensor([0.0, 4.0])
    phi = _quadratic_inner_loop(theta.detach(), centre, lr=0.5, steps=1)  # [2, -1]
    w = phi.clone().requires_grad_(True)
    (query,) = torch.autograd.grad(0.5 * (w - query_centre).pow(2).sum(), w)  # phi - c_query
    torch.testing.assert_close(query, torch.tensor([2.0, -5.0]))
    beta = 0.1
    apply_meta_gradient([theta], mean_gradients([[query]]), torch.optim.SGD([theta], lr=beta))
    # not the gradient at theta ([1, -6]): the gradient at phi
    torch.testing.assert_close(theta.detach(), torch.tensor([1.0 - 0.2, -2.0 + 0.5]))


def _toy_learner(seed=0):
    learner = DDPGLearner(6, 3, 4, 10, lambda a, d: sparse_reward(a, d, 0.05), DDPGConfig(**SMALL), seed=seed)
    rng = np.random.default_rng(seed)
    segments = [
        Segment(
            rng.normal(size=(11, 6)).astype(np.float32),
            rng.normal(size=(11, 3)).astype(np.float32),
            rng.normal(size=(10, 3)).astype(np.float32),
            rng.uniform(-1, 1, (10, 4)).astype(np.float32),
        )  # fmt: skip
        for _ in range(4)
    ]
    learner.store(segments)
    return learner


def test_maml_query_gradient_on_the_learner_is_the_gradient_of_its_losses_at_phi():
    learner = _toy_learner()
    meta = MetaParameters(learner)
    for _ in range(3):  # adapt: phi != theta
        learner.update()
    batch = learner.sample()
    grads = query_gradient(learner, batch)
    params = learner_parameters(learner)
    assert len(grads) == len(params) == len(list(meta.parameters()))
    # finite differences of the learner's own losses at phi, on one weight of each network
    critic_loss, actor_loss = (float(v.detach()) for v in learner.losses(batch))
    n_actor = len(list(learner.policy.actor.parameters()))
    for index, which in ((0, 1), (n_actor, 0)):  # actor's first weight (actor loss), critic's (critic loss)
        p = params[index]
        eps = 1e-2
        with torch.no_grad():
            p[0, 0] += eps
        moved = float(learner.losses(batch)[which].detach())
        with torch.no_grad():
            p[0, 0] -= eps
        base = actor_loss if which == 1 else critic_loss
        assert (moved - base) / eps == pytest.approx(float(grads[index][0, 0]), rel=0.1, abs=1e-3)
    # the outer SGD step moves theta by exactly -beta * (query gradient at phi)
    before = [p.detach().clone() for p in meta.parameters()]
    apply_meta_gradient(meta.parameters(), grads, torch.optim.SGD(meta.parameters(), lr=0.3))
    for b, a, g in zip(before, meta.parameters(), grads, strict=True):
        torch.testing.assert_close(a.detach(), b - 0.3 * g)


def test_reptile_on_the_learner_moves_theta_toward_phi():
    learner = _toy_learner()
    meta = MetaParameters(learner)
    meta.load_into(learner)
    for _ in range(3):
        learner.update()
    phi = [p.detach().clone() for p in learner_parameters(learner)]
    before = [p.detach().clone() for p in meta.parameters()]
    gradient = reptile_gradient(list(meta.parameters()), [phi])
    apply_meta_gradient(meta.parameters(), gradient, torch.optim.SGD(meta.parameters(), lr=0.5))
    moved = 0.0
    for b, a, f in zip(before, meta.parameters(), phi, strict=True):
        torch.testing.assert_close(a.detach(), b + 0.5 * (f - b))
        moved += float((f - b).abs().sum())
    assert moved > 0


@pytest.mark.parametrize("name", ["reptile", "maml_fo"])
def test_meta_agents_train_on_the_toy_target_after_meta_training(name):
    agent = make_agent(name, sources=["modbench/ToyReach-v0"], **SMALL)
    curve = agent.train("modbench/ToyPush-v0", TINY, seed=0)
    assert [p.epoch for p in curve] == [0, 1] and curve[-1].env_steps == 2 * 2 * 50
    info = agent.run_info()["pretraining"]
    assert info["env_steps"] == {"modbench/ToyReach-v0": 2 * 2 * 50}  # one epoch of TINY's cycles
    assert info["meta_iterations"] == 2 and info["updates"] == 4
    assert set(info["source_success"]) == {"modbench/ToyReach-v0"}


def test_meta_agents_refuse_bad_settings_in_one_line():
    with pytest.raises(ModbenchError, match="sources must be a non-empty list"):
        make_agent("reptile")
    with pytest.raises(ModbenchError, match="unknown meta_optimizer 'rmsprop'"):
        make_agent("maml_fo", sources=["modbench/ToyReach-v0"], meta_optimizer="rmsprop")
    with pytest.raises(ModbenchError, match="bad setting"):
        make_agent("reptile", sources=["modbench/ToyReach-v0"], meta_lr=0.1)  # reptile's is meta_step
    agent = make_agent("reptile", sources=["modbench/ToyReach-v0"], inner_cycles=3, **SMALL)
    with pytest.raises(ModbenchError, match="less than inner_cycles"):
        agent.train("modbench/ToyPush-v0", TINY, seed=0)
    with pytest.raises(ModbenchError, match="is the target task itself"):
        make_agent("maml_fo", sources=["modbench/ToyPush-v0"], **SMALL).train("modbench/ToyPush-v0", TINY, 0)
