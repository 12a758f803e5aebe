"""What the transfer baselines share: source tasks, the canonical input, source pre-training.

The baselines ``finetune``, ``mtl_onehot``, ``mtl_multihead``, ``reptile`` and ``maml_fo`` first
train on the scenario's *source* tasks, then on the target task with the ordinary training loop
(``modbench.learn.training.train_loop``) at the matrix budget, so that every agent spends the same
target-task env steps. All of them use the shared DDPG+HER learner.

Canonical input. Tasks observe different features (FetchReach has no object), so every learner
here observes the full 25-dim canonical layout (``modbench.core.features``): a task's observation is
scattered into its canonical columns and the features it lacks are zero. For Fetch Push and
Pick-and-Place this is the identity; a Reach-trained network can initialize a Push one.

Pre-training budget. ``pretrain_epochs`` epochs of the target budget's cycle structure
(``pretrain_cycles`` cycles each, by default the budget's ``cycles``; each cycle collects
``episodes_per_cycle`` episodes and makes ``updates_per_cycle`` updates) are the *total* source
budget, shared equally by the sources: every baseline spends the same source env steps, which
``run_info()["pretraining"]`` records with the updates made and the sources' final test success.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from modbench.core.budget import Budget, EvalPoint
from modbench.core.episodes import Episode, run_episode
from modbench.core.errors import ModbenchError
from modbench.core.features import ACTION_DIM, CANONICAL_LAYOUT, embed_canonical
from modbench.core.modules import Composer
from modbench.core.registry import make_task, task_spec
from modbench.core.spec import TaskSpec
from modbench.core.task import batched_reward
from modbench.learn.agents import TargetRun
from modbench.learn.base import AgentSettings
from modbench.learn.ddpg import DDPGConfig, DDPGLearner
from modbench.learn.replay import RewardFn, Segment
from modbench.learn.training import evaluate, train_loop, update_learners

CANONICAL_DIM = CANONICAL_LAYOUT.size  # 25
GOAL_DIM = 3


def canonical_columns(spec: TaskSpec) -> np.ndarray:
    """The canonical columns of ``spec``'s observation, in its order: ``(obs_dim,)`` indices < 25."""
    return CANONICAL_LAYOUT.indices(spec.features)


class CanonicalController:
    """Acts with one learner on the canonical embedding of a task's observation; stores whole
    episodes (monolithic, as ``ddpg_her``)."""

    observe = "canonical"  # how its policy sees the task (modbench.learn.policies)

    def __init__(self, learner: DDPGLearner, spec: TaskSpec) -> None:
        self.learners = [learner]
        self.columns = canonical_columns(spec)

    def embed(self, observation: np.ndarray) -> np.ndarray:
        """``(..., obs_dim) -> (..., 25)``: the task's features in their canonical columns, else 0."""
        return embed_canonical(observation, self.columns)

    def act(self, obs: dict[str, np.ndarray], active: int, rng: np.random.Generator | None) -> np.ndarray:
        return self.learners[0].policy.act(self.embed(obs["observation"]), obs["desired_goal"], rng)

    def segments(self, episode: Episode) -> list[tuple[int, Segment]]:
        segment = Segment(
            self.embed(episode.observations), episode.achieved_goals, episode.desired_goals[:-1],
            episode.actions,
        )  # fmt: skip
        return [(0, segment)]


@dataclass(frozen=True)
class Pretraining:
    """The source tasks and the total pre-training budget (see the module docstring)."""

    sources: tuple[str, ...]
    epochs: int = 1
    cycles: int | None = None  # cycles per pre-training epoch; None: the target budget's cycles

    @classmethod
    def parse(cls, agent: str, sources: Any, epochs: Any, cycles: Any) -> Pretraining:
        if isinstance(sources, str):
            sources = [sources]
        if (
            not isinstance(sources, list | tuple)
            or not sources
            or not all(isinstance(s, str) for s in sources)
        ):
            raise ModbenchError(
                f"{agent}: sources must be a non-empty list of task ids (e.g. "
                f'["modbench/FetchReach-v0", "modbench/FetchPush-v0"]), got {sources!r}'
            )
        if len(set(sources)) != len(sources):
            raise ModbenchError(f"{agent}: repeated source task in {list(sources)}")
        if not isinstance(epochs, int) or epochs < 1:
            raise ModbenchError(f"{agent}: pretrain_epochs must be an integer >= 1, got {epochs!r}")
        if cycles is not None and (not isinstance(cycles, int) or cycles < 1):
            raise ModbenchError(f"{agent}: pretrain_cycles must be an integer >= 1 or absent, got {cycles!r}")
        return cls(tuple(sources), epochs, cycles)

    def total_cycles(self, budget: Budget) -> int:
        return self.epochs * (self.cycles if self.cycles is not None else budget.cycles)

    def cycles_per_source(self, agent: str, budget: Budget) -> int:
        total = self.total_cycles(budget)
        if total < len(self.sources):
            raise ModbenchError(
                f"{agent}: {total} pre-training cycle(s) cannot be shared by {len(self.sources)} sources; "
                "raise pretrain_epochs or pretrain_cycles"
            )
        return total // len(self.sources)


@dataclass(frozen=True)
class PretrainingSettings(AgentSettings):
    """The settings every transfer baseline takes: its source tasks and their pre-training budget."""

    sources: list[str] | str | None = None  # a source task id or a list of them (required)
    pretrain_epochs: int = 1  # pre-training epochs of the target budget's cycle structure, in total
    pretrain_cycles: int | None = None  # cycles per pre-training epoch (default: the budget's cycles)

    def check(self, agent: str) -> None:
        parsed = Pretraining.parse(agent, self.sources, self.pretrain_epochs, self.pretrain_cycles)
        object.__setattr__(self, "sources", list(parsed.sources))
        super().check(agent)

    @property
    def pretraining(self) -> Pretraining:
        return Pretraining(tuple(self.sources or ()), self.pretrain_epochs, self.pretrain_cycles)


class SourceTask:
    """A source task's training and evaluation environments, composer and batched reward."""

    def __init__(self, task_id: str, target: str, seed: int, index: int) -> None:
        if task_id == target:
            raise ModbenchError(f"source task {task_id!r} is the target task itself")
        self.id = task_id
        self.spec = task_spec(task_id)
        self.env, self.eval_env = make_task(task_id), make_task(task_id)
        shape = self.env.observation_space["desired_goal"].shape  # type: ignore[index]
        if shape != (GOAL_DIM,):
            raise ModbenchError(f"source task {task_id}: goal of shape {shape}, not ({GOAL_DIM},)")
        self.composer = Composer(self.spec)
        env_seed = int(np.random.SeedSequence([seed, 7, index]).generate_state(1)[0])
        self.env.reset(seed=env_seed)
        self.env.action_space.seed(env_seed)
        self.eval_env.reset(seed=env_seed + 1)
        self.reward_fn = batched_reward(self.env)
        self.env_steps = 0

    def collect(
        self, learner: DDPGLearner, controller: CanonicalController, rng: np.random.Generator, episodes: int
    ) -> None:
        """Roll out ``episodes`` exploring episodes and store them in ``learner``."""
        segments: list[Segment] = []
        for _ in range(episodes):
            episode = run_episode(self.env, self.composer, controller, rng)
            self.env_steps += len(episode)
            segments.extend(s for _, s in controller.segments(episode))
        learner.store(segments)

    def success(self, controller: CanonicalController, episodes: int) -> float:
        return evaluate(self.eval_env, self.composer, controller, episodes).success_rate

    def close(self) -> None:
        self.env.close()
        self.eval_env.close()


def open_sources(pretraining: Pretraining, target: str, seed: int) -> list[SourceTask]:
    opened: list[SourceTask] = []
    try:
        for i, task_id in enumerate(pretraining.sources):
            opened.append(SourceTask(task_id, target, seed, i))
    except BaseException:
        for source in opened:
            source.close()
        raise
    return opened


def explore_rng(seed: int) -> np.random.Generator:
    """Exploration noise of pre-training (apart from the target run's own generator)."""
    return np.random.default_rng(np.random.SeedSequence([seed, 2]))


def canonical_learner(
    spec: TaskSpec,
    reward_fn: RewardFn,
    config: DDPGConfig,
    seed: int,
    device: str,
    transitions: int | None = None,
    learner_class: type[DDPGLearner] = DDPGLearner,
    **extra: Any,
) -> DDPGLearner:
    """A learner on the canonical input; ``transitions`` caps its buffer (a source learner never
    stores more than its pre-training collects, so the cap changes nothing but memory)."""
    if transitions is not None:
        config = dataclasses.replace(config, buffer_size=min(config.buffer_size, transitions))
    return learner_class(
        obs_dim=CANONICAL_DIM, goal_dim=GOAL_DIM, action_dim=ACTION_DIM, max_length=spec.max_episode_steps,
        reward_fn=reward_fn, config=config, seed=seed, device=device, **extra,
    )  # fmt: skip


def train_cycle(
    source: SourceTask,
    learner: DDPGLearner,
    controller: CanonicalController,
    rng: np.random.Generator,
    budget: Budget,
    batch_size: int,
) -> int:
    """One cycle of the target budget's structure on a source task; returns the updates made."""
    source.collect(learner, controller, rng, budget.episodes_per_cycle)
    return update_learners([learner], batch_size, budget.updates_per_cycle, f"pre-training on {source.id}")


def train_target(learner: DDPGLearner, run: TargetRun) -> list[EvalPoint]:
    """The target phase: the ordinary training loop at the matrix budget (same env steps as
    ``ddpg_her``), checkpointed and resumable like every run."""
    spec = run.task
    controller = CanonicalController(learner, spec)
    return train_loop(run, Composer(spec), controller)


def record(
    pretraining: Pretraining,
    budget: Budget,
    sources: list[SourceTask],
    updates: int,
    started: float,
    success: dict[str, float],
) -> dict[str, Any]:
    """What ``run_info()["pretraining"]`` records (the budget the report states); each agent adds
    what its method did."""
    return {
        "sources": list(pretraining.sources),
        "pretrain_epochs": pretraining.epochs,
        "pretrain_cycles": pretraining.total_cycles(budget),
        "env_steps": {s.id: s.env_steps for s in sources},
        "env_steps_total": sum(s.env_steps for s in sources),
        "updates": updates,
        "wall_s": round(time.perf_counter() - started, 3),
        "source_success": success,
    }
