"""``ddpg_her``: monolithic DDPG+HER from scratch, the thesis' baseline.

One learner on the whole task: the task's observation and goal, the task's batched reward.
The module graph is still followed during rollouts, only to report per-module success (of the
``decomposition`` setting's modules).
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from modbench.core.decompose import DEFAULT, decomposed
from modbench.core.episodes import Episode
from modbench.core.modules import Composer
from modbench.core.registry import make_task, task_spec
from modbench.core.validate import checked
from modbench.learn.agents import Budget, EvalPoint, OnEpoch
from modbench.learn.ddpg import DDPGConfig, DDPGLearner
from modbench.learn.replay import Segment
from modbench.learn.training import train_loop


class MonolithicController:
    observe = "task"  # how its policy sees the task (modbench.learn.policies)

    def __init__(self, learner: DDPGLearner) -> None:
        self.learners = [learner]

    def act(self, obs: dict[str, np.ndarray], active: int, rng: np.random.Generator | None) -> np.ndarray:
        return self.learners[0].policy.act(obs["observation"], obs["desired_goal"], rng)

    def segments(self, episode: Episode) -> list[tuple[int, Segment]]:
        segment = Segment(
            episode.observations, episode.achieved_goals, episode.desired_goals[:-1], episode.actions
        )
        return [(0, segment)]


class DDPGHerAgent:
    def __init__(self, device: str = "cpu", decomposition: str = DEFAULT, **config: Any) -> None:
        self.device = device
        self.decomposition = checked(decomposition, str, "ddpg_her: decomposition")
        self.config = DDPGConfig(**config)

    def settings(self) -> dict[str, Any]:
        return {"device": self.device, "decomposition": self.decomposition, **asdict(self.config)}

    def run_info(self) -> dict[str, Any]:
        return {}

    def train(
        self,
        task_id: str,
        budget: Budget,
        seed: int,
        on_epoch: OnEpoch | None = None,
        checkpoint: Path | None = None,
    ) -> list[EvalPoint]:
        spec = decomposed(task_spec(task_id), self.decomposition)
        env, eval_env = make_task(task_id), make_task(task_id)
        goal_env: Any = env.unwrapped
        obs_space: Any = env.observation_space
        learner = DDPGLearner(
            obs_dim=obs_space["observation"].shape[0],
            goal_dim=obs_space["desired_goal"].shape[0],
            action_dim=env.action_space.shape[0],  # type: ignore[index]
            max_length=spec.max_episode_steps,
            reward_fn=lambda achieved, desired: goal_env.compute_reward(achieved, desired, None),
            config=self.config,
            seed=seed,
            device=self.device,
        )
        batch = self.config.batch_size * budget.workers_equivalent
        try:
            return train_loop(
                env, eval_env, Composer(spec), MonolithicController(learner), budget, seed, batch, on_epoch,
                checkpoint,
            )  # fmt: skip
        finally:
            env.close()
            eval_env.close()
