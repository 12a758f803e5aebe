"""The training loop shared by every agent built on the DDPG+HER learner.

A ``LearningController`` decides the action at each step and turns each finished episode into segments
for its learners: the monolithic DDPG+HER agent has one learner fed whole episodes; M-DDPG one
learner per module, each fed the segments in which its module acted. The loop itself — collect,
store, update, move targets, evaluate — is written once, here.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import gymnasium
import numpy as np

from modbench.core.budget import EvalPoint
from modbench.core.episodes import Controller, Episode, module_successes, run_episode
from modbench.core.errors import ModbenchError
from modbench.core.modules import Composer
from modbench.learn.agents import TargetRun
from modbench.learn.ddpg import DDPGLearner, Policy
from modbench.learn.replay import Segment


class LearningController(Controller, Protocol):
    """What trains: a ``Controller`` whose acting parts are the ``learners``' policies, seen the way
    ``observe`` names (a key of ``modbench.learn.policies.OBSERVERS``, so that the run's final policy can
    be kept), and that turns each finished episode into segments for its learners."""

    learners: list[DDPGLearner]
    observe: str

    def segments(self, episode: Episode) -> list[tuple[int, Segment]]:
        """(learner index, segment) pairs to store from a finished episode."""
        ...


def eval_seed(seed: int) -> int:
    """The seed of a run's evaluation environment (kept apart from its training environment's)."""
    return seed + 1_000_003


@dataclass(frozen=True)
class Evaluation:
    """What deterministic test episodes measured."""

    success_rate: float
    mean_return: float
    module_success: dict[str, float]  # module name -> fraction of episodes it succeeded in
    handover_behind: dict[
        str, float
    ]  # module name -> fraction of episodes it handed over from behind the object


def handover_behind(episode: Episode, composer: Composer) -> dict[str, bool]:
    """For each module that handed control on in ``episode``, whether the gripper was then behind the
    object (on the side away from the goal, in the horizontal plane: the side a push must come from).
    Empty for tasks without an object."""
    layout = composer.layout
    if "object_pos" not in layout.features:
        return {}
    out = {}
    for i, name in enumerate(composer.task.module_names[:-1]):
        after = np.flatnonzero(episode.active > i)
        if after.size == 0:
            continue
        obs, goal = episode.observations[after[0]], episode.desired_goals[after[0]]
        obj = layout.get(obs, "object_pos")
        side = np.dot((layout.get(obs, "ee_pos") - obj)[:2], (obj - goal)[:2])
        out[name] = bool(side > 0)
    return out


def evaluate(env: gymnasium.Env, composer: Composer, controller: Controller, episodes: int) -> Evaluation:
    """Deterministic test episodes: success rate, mean return, per-module success and hand-over side
    (of the episodes, the fraction in which the module handed over from behind the object: at most
    its success rate, the fraction in which it handed over at all)."""
    names = composer.task.module_names
    results = [run_episode(env, composer, controller, rng=None) for _ in range(episodes)]
    successes = [module_successes(e, names) for e in results]
    sides = [handover_behind(e, composer) for e in results]
    with_object = "object_pos" in composer.layout.features
    behind = {n: float(np.mean([s.get(n, False) for s in sides])) for n in names[:-1]} if with_object else {}
    return Evaluation(
        float(np.mean([e.success for e in results])),
        float(np.mean([e.rewards.sum() for e in results])),
        {n: float(np.mean([s[n] for s in successes])) for n in names},
        behind,
    )


def check_finite(learner_losses: list[tuple[float, float]], where: str) -> None:
    for critic, actor in learner_losses:
        if not (np.isfinite(critic) and np.isfinite(actor)):
            raise ModbenchError(
                f"training diverged in {where}: critic loss {critic}, actor loss {actor} "
                "(lower the learning rates or check the task's rewards)"
            )


def update_learners(learners: list[DDPGLearner], batch_size: int, updates: int, where: str) -> int:
    """The learning half of a cycle: ``updates`` rounds of one update of every learner that holds
    samples, the last round checked for divergence (``where`` names the phase in the message),
    then every learner's target networks moved. Returns the rounds made."""
    losses = []
    for _ in range(updates):
        for learner in learners:
            if learner.buffer.stored:
                losses.append(learner.update(batch_size))
    check_finite(losses[-len(learners) :], where)
    for learner in learners:
        learner.update_targets()
    return updates


@dataclass(frozen=True)
class _Recorder:
    """What ends an epoch of ``train_loop``: the evaluation on ``run.eval_env``, its point on the
    curve and, with ``run.checkpoint``, the run's state and the policy of the epoch saved there."""

    run: TargetRun
    composer: Composer
    controller: LearningController
    explore_rng: np.random.Generator
    envs: dict[str, gymnasium.Env]
    policies: list[Policy]
    policies_savable: bool
    start: float  # ``time.perf_counter()`` at the run's wall second 0
    curve: list[EvalPoint]

    def __call__(self, epoch: int, env_steps: int, updates: int) -> EvalPoint:
        from modbench.learn.checkpoint import POLICY, save_checkpoint
        from modbench.learn.policies import save_policy

        run, controller, checkpoint = self.run, self.controller, self.run.checkpoint
        result = evaluate(self.envs["eval"], self.composer, controller, run.budget.test_episodes)
        point = EvalPoint(
            epoch, env_steps, updates, time.perf_counter() - self.start, result.success_rate,
            result.mean_return, result.module_success, result.handover_behind,
        )  # fmt: skip
        if run.on_epoch is not None:
            run.on_epoch(point)
        self.curve.append(point)
        if checkpoint is not None:
            state = {"epoch": epoch, "env_steps": env_steps, "updates": updates, "wall_s": point.wall_s}
            save_checkpoint(checkpoint, controller.learners, self.explore_rng, self.envs, state, self.curve)
            # the policy of the last epoch: the run's final policy, kept by the runner
            if self.policies_savable:
                save_policy(checkpoint / POLICY, self.composer.task, controller.observe, self.policies)
        return point


def _train_cycle(
    run: TargetRun,
    composer: Composer,
    controller: LearningController,
    explore_rng: np.random.Generator,
    epoch: int,
) -> tuple[int, int]:
    """One cycle of ``train_loop``: the budget's episodes per cycle collected on ``run.env``, their
    segments stored in the controller's learners, then its updates (``update_learners``). Returns
    the env steps and the update rounds it made."""
    budget = run.budget
    episodes = [
        run_episode(run.env, composer, controller, explore_rng) for _ in range(budget.episodes_per_cycle)
    ]
    stored: list[list[Segment]] = [[] for _ in controller.learners]
    for episode in episodes:
        for index, segment in controller.segments(episode):
            stored[index].append(segment)
    for learner, segments in zip(controller.learners, stored, strict=True):
        learner.store(segments)
    updates = update_learners(controller.learners, run.batch_size, budget.updates_per_cycle, f"epoch {epoch}")
    return sum(len(e) for e in episodes), updates


def train_loop(run: TargetRun, composer: Composer, controller: LearningController) -> list[EvalPoint]:
    """Epochs of (collect, store, update, move targets) cycles on ``run.env``, each followed by an
    evaluation on ``run.eval_env``.

    With ``run.checkpoint`` (a folder), the run's whole state is saved there after every epoch and,
    if a checkpoint is already there, the run resumes from it and gives the same curve as an
    uninterrupted run (wall seconds aside); the policy of the last epoch is saved there too
    (``modbench.learn.checkpoint.POLICY``), unless an actor is not the plain network a policy file holds.
    """
    from modbench.learn.checkpoint import load_checkpoint
    from modbench.learn.policies import savable

    env, eval_env, budget, seed, checkpoint = run.env, run.eval_env, run.budget, run.seed, run.checkpoint
    policies = [learner.policy for learner in controller.learners]
    policies_savable = savable(policies)
    explore_rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
    env.reset(seed=seed)
    env.action_space.seed(seed)
    eval_env.reset(seed=eval_seed(seed))
    envs = {"train": env, "eval": eval_env}
    counters = {"epoch": 0, "env_steps": 0, "updates": 0, "wall_s": 0.0}
    curve: list[EvalPoint] = []
    restored = load_checkpoint(checkpoint, controller.learners, explore_rng, envs) if checkpoint else None
    if restored is not None:
        counters, curve = restored
        if run.on_epoch is not None:
            for point in curve:
                run.on_epoch(point)
    start = time.perf_counter() - float(counters["wall_s"])
    env_steps, updates = int(counters["env_steps"]), int(counters["updates"])
    record = _Recorder(run, composer, controller, explore_rng, envs, policies, policies_savable, start, curve)
    if not curve:
        record(0, env_steps, updates)
    if budget.stops_after(curve):  # resumed after the stopping epoch
        return curve
    for epoch in range(int(counters["epoch"]) + 1, budget.epochs + 1):
        for _ in range(budget.cycles):
            steps, made = _train_cycle(run, composer, controller, explore_rng, epoch)
            env_steps, updates = env_steps + steps, updates + made
        record(epoch, env_steps, updates)
        if budget.stops_after(curve):
            break
    return curve
