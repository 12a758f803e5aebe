"""``reptile`` and ``maml_fo``: MAML-style initializations over the source tasks, then the target.

Meta-parameters theta are an actor and a critic (the shared learner's networks, on the canonical
25-dim input). Each meta-iteration visits every source task: its learner (own replay buffer,
target networks and Adam moments, kept across iterations) is set to theta — actor, critic and
their targets — and makes ``inner_cycles`` ordinary DDPG+HER cycles on that task (collect
``episodes_per_cycle`` episodes, ``updates_per_cycle`` updates, move targets): the adapted
parameters phi_i. Then the outer loop:

- Reptile (Nichol et al. 2018): ``theta <- theta + meta_step * mean_i(phi_i - theta)``, applied as
  the meta-gradient ``mean_i(theta - phi_i)`` to plain SGD with learning rate ``meta_step``;
- first-order MAML (Finn et al. 2017, the first-order approximation): the meta-gradient is the
  mean over tasks of the query-set gradient of the DDPG losses (critic loss for the critic,
  actor loss for the actor) at phi_i, the query set being a fresh HER batch from task i's replay;
  it goes to ``meta_optimizer`` (``adam``, default, or ``sgd``) with learning rate ``meta_lr``.

The sources share one pair of observation/goal normalizers (statistics of every source's data).
The initialization handed to the target's learner is theta plus those normalizer statistics.
The pre-training budget is split equally among the sources (``modbench.baselines.pretraining``):
``cycles_per_source // inner_cycles`` meta-iterations.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from modbench.baselines import pretraining
from modbench.core.budget import Budget, EvalPoint
from modbench.core.errors import ModbenchError
from modbench.core.registry import task_spec
from modbench.learn.agents import TargetRun
from modbench.learn.base import LearnerAgent
from modbench.learn.ddpg import DDPGLearner, learner_tensors, load_learner_tensors
from modbench.learn.replay import Batch

META_OPTIMIZERS = ("adam", "sgd")
NORMALIZERS = ("obs_norm.", "goal_norm.")


# --- the meta-update arithmetic (unit-tested on problems with known answers) --------------------


def reptile_gradient(meta: list[torch.Tensor], adapted: list[list[torch.Tensor]]) -> list[torch.Tensor]:
    """``mean_i(theta - phi_i)`` per parameter: an SGD step of size eps on it gives
    ``theta + eps * mean_i(phi_i - theta)``."""
    return [
        torch.stack([theta.detach() - phi[k].detach() for phi in adapted]).mean(0)
        for k, theta in enumerate(meta)
    ]


def query_gradient(learner: DDPGLearner, batch: Batch) -> list[torch.Tensor]:
    """Gradient of the DDPG losses on the query ``batch`` at the learner's current (adapted)
    parameters: actor loss w.r.t. the actor's parameters, then critic loss w.r.t. the critic's
    (the order of ``meta_parameters``)."""
    critic_loss, actor_loss = learner.losses(batch)
    actor = list(learner.policy.actor.parameters())
    critic = list(learner.critic.parameters())
    return [*torch.autograd.grad(actor_loss, actor), *torch.autograd.grad(critic_loss, critic)]


def mean_gradients(per_task: list[list[torch.Tensor]]) -> list[torch.Tensor]:
    return [torch.stack(parts).mean(0) for parts in zip(*per_task, strict=True)]


def apply_meta_gradient(
    params: Iterable[torch.Tensor], gradient: list[torch.Tensor], optimizer: torch.optim.Optimizer
) -> None:
    """One outer step: ``gradient`` as the parameters' gradient, then the optimizer's step."""
    for p, g in zip(params, gradient, strict=True):
        p.grad = g.detach().clone()
    optimizer.step()
    optimizer.zero_grad(set_to_none=True)


class MetaParameters(nn.Module):
    """theta: an actor and a critic of the learner's shapes (started from a fresh learner's)."""

    def __init__(self, learner: DDPGLearner) -> None:
        super().__init__()
        import copy

        self.actor = copy.deepcopy(learner.policy.actor)
        self.critic = copy.deepcopy(learner.critic)
        for p in self.parameters():
            p.requires_grad_(True)

    def load_into(self, learner: DDPGLearner) -> None:
        """Set the learner's actor, critic and both targets to theta."""
        actor, critic = self.actor.state_dict(), self.critic.state_dict()
        learner.policy.actor.load_state_dict(actor)
        learner.target_actor.load_state_dict(actor)
        learner.critic.load_state_dict(critic)
        learner.target_critic.load_state_dict(critic)

    def tensors(self) -> dict[str, np.ndarray]:
        out = {f"actor.{k}": v.detach().cpu().numpy() for k, v in self.actor.state_dict().items()}
        out.update({f"critic.{k}": v.detach().cpu().numpy() for k, v in self.critic.state_dict().items()})
        return out


def learner_parameters(learner: DDPGLearner) -> list[torch.Tensor]:
    """The learner's actor then critic parameters (the order of ``MetaParameters.parameters()``)."""
    return [*learner.policy.actor.parameters(), *learner.critic.parameters()]


# --- the agents ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class MetaSettings(pretraining.PretrainingSettings):
    """The settings of a meta-initialization: pre-training, inner cycles and the meta step."""

    inner_cycles: int = 1  # cycles of ordinary training per source in each meta-iteration

    @property
    def meta_lr(self) -> float:
        raise NotImplementedError

    @property
    def meta_optimizer(self) -> str:
        raise NotImplementedError

    def meta_step_settings(self) -> dict[str, Any]:
        """The settings of the meta step alone (the subclass's own fields)."""
        common = {f.name for f in dataclasses.fields(MetaSettings)}
        return {k: v for k, v in self.record().items() if k not in common}

    def check(self, agent: str) -> None:
        super().check(agent)
        if self.inner_cycles < 1:
            raise ModbenchError(f"{agent}: inner_cycles must be an integer >= 1, got {self.inner_cycles!r}")
        if self.meta_lr <= 0:
            raise ModbenchError(f"{agent}: the meta step size must be > 0, got {self.meta_lr!r}")
        if self.meta_optimizer not in META_OPTIMIZERS:
            raise ModbenchError(
                f"{agent}: unknown meta_optimizer {self.meta_optimizer!r}; "
                f"choose one of {', '.join(META_OPTIMIZERS)}"
            )


@dataclass(frozen=True)
class ReptileSettings(MetaSettings):
    meta_step: float = 0.5  # theta <- theta + meta_step * mean(phi - theta), plain SGD

    @property
    def meta_lr(self) -> float:
        return self.meta_step

    @property
    def meta_optimizer(self) -> str:
        return "sgd"


@dataclass(frozen=True)
class FOMAMLSettings(MetaSettings):
    meta_lr: float = 1e-3  # the step of the meta optimizer
    meta_optimizer: str = "adam"  # sgd | adam (META_OPTIMIZERS)


class _MetaInitAgent(LearnerAgent):
    own: MetaSettings
    method = ""

    def meta_train(self, task_id: str, budget: Budget, seed: int, batch: int) -> dict[str, np.ndarray]:
        """The meta-initialization (actor, critic, normalizer statistics) over the sources, with
        updates on ``batch`` samples."""
        started = time.perf_counter()
        sources = pretraining.open_sources(self.own.pretraining, task_id, seed)
        try:
            iterations = self._iterations(budget)
            learners = self._source_learners(sources, iterations, budget, seed)
            controllers = [
                pretraining.CanonicalController(lr, s.spec) for lr, s in zip(learners, sources, strict=True)
            ]
            init = pretraining.canonical_learner(
                task_spec(task_id), learners[0].buffer.reward_fn, self.config, seed, self.device, 1
            )
            meta = MetaParameters(init)
            updates = self._meta_iterations(
                meta, sources, learners, controllers, iterations, budget, seed, batch
            )
            for learner in learners:  # the sources' success at theta itself
                meta.load_into(learner)
            success = {
                s.id: s.success(c, budget.test_episodes) for s, c in zip(sources, controllers, strict=True)
            }
            done = pretraining.record(self.own.pretraining, budget, sources, updates, started, success)
            method = {"method": self.method, "meta_iterations": iterations}
            steps = {"inner_cycles": self.own.inner_cycles, **self.own.meta_step_settings()}
            self.info = {"pretraining": done | method | steps}
            norms = {k: v for k, v in learner_tensors(learners[0]).items() if k.startswith(NORMALIZERS)}
            return {**meta.tensors(), **norms}
        finally:
            for source in sources:
                source.close()

    def _iterations(self, budget: Budget) -> int:
        """The meta-iterations the pre-training budget affords: its cycles per source over
        ``inner_cycles`` (refused below 1)."""
        cycles = self.own.pretraining.cycles_per_source(self.name, budget)
        iterations = cycles // self.own.inner_cycles
        if iterations < 1:
            raise ModbenchError(
                f"{self.name}: {cycles} pre-training cycle(s) per source is less than inner_cycles "
                f"= {self.own.inner_cycles}; raise pretrain_epochs or lower inner_cycles"
            )
        return iterations

    def _source_learners(
        self, sources: list[pretraining.SourceTask], iterations: int, budget: Budget, seed: int
    ) -> list[DDPGLearner]:
        """One learner per source, its replay sized for its share of the budget, every one
        normalizing with the first's pair of normalizers (statistics of every source's data)."""
        learners = [
            pretraining.canonical_learner(
                s.spec,
                s.reward_fn,
                self.config,
                seed * 1000 + 100 + i,
                self.device,
                transitions=iterations
                * self.own.inner_cycles
                * budget.episodes_per_cycle
                * s.spec.max_episode_steps,
            )  # fmt: skip
            for i, s in enumerate(sources)
        ]
        shared = learners[0].policy
        for learner in learners[1:]:  # one pair of normalizers for every source
            learner.policy.obs_norm, learner.policy.goal_norm = shared.obs_norm, shared.goal_norm
        return learners

    def _meta_iterations(
        self,
        meta: MetaParameters,
        sources: list[pretraining.SourceTask],
        learners: list[DDPGLearner],
        controllers: list[pretraining.CanonicalController],
        iterations: int,
        budget: Budget,
        seed: int,
        batch: int,
    ) -> int:
        """The meta-iterations (the module docstring): each source's learner set to theta and
        trained ``inner_cycles`` cycles, then the outer step on the mean meta-gradient. Returns the
        updates made."""
        optimizer = (
            torch.optim.SGD(meta.parameters(), lr=self.own.meta_lr)
            if self.own.meta_optimizer == "sgd"
            else torch.optim.Adam(meta.parameters(), lr=self.own.meta_lr)
        )
        rng = pretraining.explore_rng(seed)
        updates = 0
        for _ in range(iterations):
            per_task = []
            for source, learner, controller in zip(sources, learners, controllers, strict=True):
                meta.load_into(learner)
                for _ in range(self.own.inner_cycles):
                    updates += pretraining.train_cycle(source, learner, controller, rng, budget, batch)
                per_task.append(self._meta_gradient(meta, learner, batch))
            apply_meta_gradient(meta.parameters(), mean_gradients(per_task), optimizer)
        return updates

    def _meta_gradient(self, meta: MetaParameters, learner: DDPGLearner, batch: int) -> list[torch.Tensor]:
        raise NotImplementedError

    def fit(self, run: TargetRun) -> list[EvalPoint]:
        tensors = self.meta_train(run.task_id, run.budget, run.seed, run.batch_size)
        target = pretraining.canonical_learner(run.task, run.reward, self.config, run.seed, self.device)
        load_learner_tensors(target, tensors)
        return pretraining.train_target(target, run)


class ReptileAgent(_MetaInitAgent):
    """A Reptile meta-initialization over the sources, then the target."""

    Settings = ReptileSettings
    name, method = "reptile", "Reptile: theta <- theta + meta_step * mean(phi - theta)"

    def _meta_gradient(self, meta: MetaParameters, learner: DDPGLearner, batch: int) -> list[torch.Tensor]:
        return reptile_gradient(list(meta.parameters()), [learner_parameters(learner)])


class FOMAMLAgent(_MetaInitAgent):
    """A first-order MAML meta-initialization over the sources, then the target."""

    Settings = FOMAMLSettings
    name, method = "maml_fo", "first-order MAML: theta <- opt(theta, mean query gradient at phi)"

    def _meta_gradient(self, meta: MetaParameters, learner: DDPGLearner, batch: int) -> list[torch.Tensor]:
        return query_gradient(learner, learner.sample(batch))
