"""One episode of a task, collected once for every caller: training, evaluation, probes, replays of
a kept policy and the adapter checks. A ``Controller`` chooses each action; the ``Composer`` follows
the module graph (which module is active); the ``Episode`` holds the arrays the learners and the
metrics read.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import gymnasium
import numpy as np

from modbench.core.modules import Composer


@dataclass(frozen=True)
class Episode:
    """One rollout of T steps: observations[t] precede actions[t]; active[t] is the module acting on it."""

    observations: np.ndarray  # (T+1, obs_dim), the task's canonical observation
    achieved_goals: np.ndarray  # (T+1, 3)
    desired_goals: np.ndarray  # (T+1, 3)
    actions: np.ndarray  # (T, ACTION_DIM)
    active: np.ndarray  # (T+1,) int, composer's active module after each observation
    rewards: np.ndarray  # (T,)
    success: bool  # info["is_success"] at the last step

    def __len__(self) -> int:
        return int(self.actions.shape[0])


class Controller(Protocol):
    """What acts in an episode: all that evaluation, probes and replays need."""

    def act(self, obs: dict[str, np.ndarray], active: int, rng: np.random.Generator | None) -> np.ndarray:
        """The action for ``obs`` while module ``active`` is in control; explore when ``rng`` is given."""
        ...


def run_episode(
    env: gymnasium.Env,
    composer: Composer,
    controller: Controller,
    rng: np.random.Generator | None,
    seed: int | None = None,
    infos: list[dict[str, Any]] | None = None,
) -> Episode:
    """One episode of ``env`` with ``controller`` in control (exploring with ``rng`` where given), the
    composer following the module graph; with ``infos`` (a list), the reset's info and every
    step's are appended to it."""
    obs, info = env.reset(seed=seed)
    if infos is not None:
        infos.append(info)
    observations, achieved, desired = [obs["observation"]], [obs["achieved_goal"]], [obs["desired_goal"]]
    active = [composer.reset(obs["observation"], obs["desired_goal"])]
    actions, rewards = [], []
    while True:
        action = controller.act(obs, active[-1], rng)
        obs, reward, terminated, truncated, info = env.step(action)
        if infos is not None:
            infos.append(info)
        actions.append(action)
        rewards.append(reward)
        observations.append(obs["observation"])
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        active.append(composer.step(obs["observation"], obs["desired_goal"]))
        if terminated or truncated:
            break
    return Episode(
        np.asarray(observations), np.asarray(achieved), np.asarray(desired), np.asarray(actions),
        np.asarray(active), np.asarray(rewards, dtype=np.float64), bool(info.get("is_success", False)),
    )  # fmt: skip


def module_successes(episode: Episode, module_names: tuple[str, ...]) -> dict[str, bool]:
    """A module succeeded if it handed control on; the last module if the task succeeded."""
    reached = int(episode.active.max())
    out = {name: reached > i for i, name in enumerate(module_names[:-1])}
    out[module_names[-1]] = episode.success
    return out
