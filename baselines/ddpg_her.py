"""``ddpg_her``: monolithic DDPG+HER from scratch, the thesis' baseline.

One learner on the whole task: the task's observation and goal, the task's batched reward.
The module graph is still followed during rollouts, only to report per-module success (of the
``decomposition`` setting's modules).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from modbench.core.budget import EvalPoint
from modbench.core.decompose import DEFAULT
from modbench.core.episodes import Episode
from modbench.core.modules import Composer
from modbench.learn.agents import TargetRun
from modbench.learn.base import AgentSettings, LearnerAgent
from modbench.learn.ddpg import DDPGLearner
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


@dataclass(frozen=True)
class DDPGHerSettings(AgentSettings):
    decomposition: str = DEFAULT  # whose modules the per-module success follows


class DDPGHerAgent(LearnerAgent):
    """Monolithic DDPG+HER from scratch: the thesis' baseline."""

    name, Settings = "ddpg_her", DDPGHerSettings
    own: DDPGHerSettings

    def decomposition(self) -> str:
        return self.own.decomposition

    def fit(self, run: TargetRun) -> list[EvalPoint]:
        spec = run.task
        obs_space: Any = run.env.observation_space
        learner = DDPGLearner(
            obs_dim=obs_space["observation"].shape[0],
            goal_dim=obs_space["desired_goal"].shape[0],
            action_dim=run.env.action_space.shape[0],  # type: ignore[index]
            max_length=spec.max_episode_steps,
            reward_fn=run.reward,
            config=self.config,
            seed=run.seed,
            device=self.device,
        )
        return train_loop(run, Composer(spec), MonolithicController(learner))
