"""``mtl_onehot`` and ``mtl_multihead``: multi-task DDPG+HER on the sources, then the target.

One learner (actor, critic, targets, optimizers, one pair of normalizers) on the canonical 25-dim
input serves every task; each task keeps its own HER buffer (its own batched reward). Task slots
are the sources in order, then the target's own new slot (``target_slot="new"``; or a source task
id: the target reuses that source's slot). The networks are conditioned on the slot:

- ``mtl_onehot``: the slot's one-hot is appended to the normalized input of actor and critic;
- ``mtl_multihead``: a shared trunk (every hidden layer) with one output layer per slot.

Pre-training (the default reading): the sources are trained jointly, each cycle collecting
``episodes_per_cycle`` episodes on every source, then ``updates_per_cycle`` updates, each on one
batch holding ``batch_size`` HER samples of every source (the sum of the tasks' losses). The
target is then trained at the matrix budget in its slot. With ``joint=true`` (the other reading:
sources and target trained together, counting only target steps), every target-phase update also
replays the sources' pre-training data in the same batch; no source env steps are added then.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from modbench.baselines import pretraining
from modbench.core.budget import EvalPoint
from modbench.core.errors import ModbenchError
from modbench.learn.agents import TargetRun
from modbench.learn.base import LearnerAgent
from modbench.learn.ddpg import DDPGLearner, mlp
from modbench.learn.replay import Batch, HERBuffer, RewardFn
from modbench.learn.training import update_learners


class TaskContext:
    """The slot the networks are conditioned on: one slot for acting, or one per row of a batch."""

    def __init__(self) -> None:
        self.slot = 0
        self.rows: torch.Tensor | None = None

    def ids(self, n: int, device: torch.device) -> torch.Tensor:
        if self.rows is not None and self.rows.shape[0] == n:
            return self.rows.to(device)
        return torch.full((n,), self.slot, dtype=torch.long, device=device)


class TaskConditioned(nn.Module):
    """``x (n, d) -> (n, out)`` conditioned on the context's slots: one-hot input or one head each."""

    def __init__(
        self,
        in_dim: int,
        hidden: tuple[int, ...],
        out_dim: int,
        slots: int,
        heads: bool,
        context: TaskContext,
        out_activation: nn.Module | None = None,
    ) -> None:
        super().__init__()
        self.slots, self.heads = slots, heads
        self.context = context
        if heads:
            self.trunk = mlp([in_dim, *hidden], nn.ReLU())
            self.head = nn.ModuleList(mlp([hidden[-1], out_dim]) for _ in range(slots))
        else:
            self.body = mlp([in_dim + slots, *hidden, out_dim])
        self.out = out_activation if out_activation is not None else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        ids = self.context.ids(x.shape[0], x.device)
        if not self.heads:
            onehot = nn.functional.one_hot(ids, self.slots).to(x.dtype)
            return self.out(self.body(torch.cat([x, onehot], dim=1)))
        h = self.trunk(x)
        every = torch.stack([head(h) for head in self.head], dim=1)  # (n, slots, out)
        return self.out(every[torch.arange(x.shape[0], device=x.device), ids])


class MultiTaskLearner(DDPGLearner):
    """The shared learner with task-conditioned networks and one HER buffer per task.

    ``select(task)`` points acting and storing at that task; ``update`` makes one step on a batch
    of ``batch_size`` samples of every task in ``trained``.
    """

    def __init__(self, slots: int, heads: bool, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.context = TaskContext()
        hidden, d = self.config.hidden, pretraining.CANONICAL_DIM + pretraining.GOAL_DIM
        actor = TaskConditioned(d, hidden, pretraining.ACTION_DIM, slots, heads, self.context, nn.Tanh())
        critic = TaskConditioned(d + pretraining.ACTION_DIM, hidden, 1, slots, heads, self.context)
        self.use_networks(actor, critic)
        for net in (self.target_actor, self.target_critic):
            net.context = self.context  # type: ignore[assignment]  # the copies share the context
        self.buffers: dict[str, HERBuffer] = {}
        self.slots: dict[str, int] = {}
        self.trained: list[str] = []

    def add_task(self, task: str, slot: int, buffer: HERBuffer) -> None:
        self.buffers[task], self.slots[task] = buffer, slot

    def select(self, task: str) -> None:
        self.buffer = self.buffers[task]
        self.context.slot = self.slots[task]

    def update(self, batch_size: int | None = None) -> tuple[float, float]:
        n = batch_size or self.config.batch_size
        parts = [(t, self.buffers[t].sample(n, self.rng)) for t in self.trained if self.buffers[t].stored]
        batch = Batch(
            *(np.concatenate([getattr(b, f) for _, b in parts]) for f in Batch.__dataclass_fields__)
        )
        self.context.rows = torch.cat([torch.full((n,), self.slots[t], dtype=torch.long) for t, _ in parts])
        try:
            return self.update_on(batch)
        finally:
            self.context.rows = None


@dataclass(frozen=True)
class MultiTaskSettings(pretraining.PretrainingSettings):
    target_slot: str = "new"  # the target's task slot: a new one, or a source's (its id)
    joint: bool = False  # go on training the sources' slots beside the target's

    def check(self, agent: str) -> None:
        super().check(agent)
        if self.target_slot != "new" and self.target_slot not in self.pretraining.sources:
            raise ModbenchError(
                f"{agent}: target_slot must be 'new' or one of the sources "
                f"{list(self.pretraining.sources)}, got {self.target_slot!r}"
            )


class MultiTaskAgent(LearnerAgent):
    Settings = MultiTaskSettings
    own: MultiTaskSettings
    heads = False
    conditioning = ""

    def _buffer(self, spec_steps: int, reward_fn: RewardFn, transitions: int) -> HERBuffer:
        config = self.config
        capacity = min(config.buffer_size, transitions)
        return HERBuffer(
            pretraining.CANONICAL_DIM,
            pretraining.GOAL_DIM,
            pretraining.ACTION_DIM,
            spec_steps,
            capacity,
            reward_fn,
            config.replay_k,
        )

    def fit(self, run: TargetRun) -> list[EvalPoint]:
        started = time.perf_counter()
        task_id, budget, seed, batch = run.task_id, run.budget, run.seed, run.batch_size
        spec = run.task
        sources = pretraining.open_sources(self.own.pretraining, task_id, seed)
        try:
            cycles = self.own.pretraining.cycles_per_source(self.name, budget)
            names = list(self.own.pretraining.sources)
            slots = len(names) + (1 if self.own.target_slot == "new" else 0)
            learner = pretraining.canonical_learner(
                spec, run.reward, self.config, seed, self.device,
                learner_class=MultiTaskLearner, slots=slots, heads=self.heads,
            )  # fmt: skip
            assert isinstance(learner, MultiTaskLearner)
            target_slot = len(names) if self.own.target_slot == "new" else names.index(self.own.target_slot)
            learner.add_task(task_id, target_slot, learner.buffer)
            for i, source in enumerate(sources):
                steps = source.spec.max_episode_steps
                transitions = cycles * budget.episodes_per_cycle * steps
                learner.add_task(source.id, i, self._buffer(steps, source.reward_fn, transitions))
            controllers = [pretraining.CanonicalController(learner, s.spec) for s in sources]
            rng = pretraining.explore_rng(seed)
            learner.trained = names
            updates = 0
            for _ in range(cycles):
                for source, controller in zip(sources, controllers, strict=True):
                    learner.select(source.id)
                    source.collect(learner, controller, rng, budget.episodes_per_cycle)
                updates += update_learners(
                    [learner], batch, budget.updates_per_cycle, "multi-task pre-training"
                )
            success = {}
            for source, controller in zip(sources, controllers, strict=True):
                learner.select(source.id)
                success[source.id] = source.success(controller, budget.test_episodes)
            done = pretraining.record(self.own.pretraining, budget, sources, updates, started, success)
            self.info = {
                "pretraining": done
                | {
                    "method": f"joint multi-task DDPG+HER ({self.conditioning})",
                    "target_slot": self.own.target_slot,
                    "joint": self.own.joint,
                    "batch_per_update": f"{batch} samples of each of {len(names)} source(s)",
                }
            }
            for source in sources:
                source.close()
            sources = []
            learner.select(task_id)
            learner.trained = [task_id, *names] if self.own.joint else [task_id]
            return pretraining.train_target(learner, run)
        finally:
            for source in sources:
                source.close()


class OneHotAgent(MultiTaskAgent):
    """Multi-task DDPG+HER on the sources with a task one-hot input, then the target."""

    name, heads, conditioning = "mtl_onehot", False, "task one-hot input"


class MultiHeadAgent(MultiTaskAgent):
    """Multi-task DDPG+HER on the sources, a shared trunk and one head per task, then the target."""

    name, heads, conditioning = "mtl_multihead", True, "shared trunk, one head per task"
