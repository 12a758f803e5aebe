"""Episode replay buffer with vectorized hindsight relabelling (HER, 'future' strategy).

HER is a replay buffer, not an algorithm: it stores whole episodes (or, for a module, the
segments in which it was active), replaces the desired goal of a fraction
``future_p = 1 - 1/(1 + replay_k)`` of sampled transitions by an achieved goal from later in the
same episode, and computes rewards once per batch with the task's (or module's) batched
``reward_fn(achieved_goal, desired_goal)``.

Storage is ``(capacity, T, ...)`` arrays with a length per episode; transitions are sampled
uniformly among the stored ones (episode lengths may differ). When full, the oldest episodes
are overwritten first.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from modbench.core.errors import ModbenchError

RewardFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Segment:
    """One episode, or the part of one in which a module acted (length L >= 1).

    observations: (L+1, obs_dim); achieved_goals: (L+1, 3); desired_goals: (L, 3); actions: (L, act_dim).
    """

    observations: np.ndarray
    achieved_goals: np.ndarray
    desired_goals: np.ndarray
    actions: np.ndarray

    def __len__(self) -> int:
        return int(self.actions.shape[0])


@dataclass(frozen=True)
class Batch:
    """Sampled transitions, each array with leading axis n."""

    obs: np.ndarray
    next_obs: np.ndarray
    goals: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray


def physical_memory() -> int | None:
    """This machine's memory in bytes (None where the OS does not say)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


class HERBuffer:
    """Whole episodes (or segments) of at most ``max_length`` steps, up to ``capacity_transitions``
    transitions, oldest overwritten first; batches are relabelled with the future strategy, a
    goal replaced with probability ``1 - 1/(1 + replay_k)``, and rewarded by ``reward_fn``."""

    def __init__(
        self, obs_dim: int, goal_dim: int, action_dim: int, max_length: int, capacity_transitions: int,
        reward_fn: RewardFn, replay_k: int = 4,
    ) -> None:  # fmt: skip
        self.max_length = max_length
        self.capacity = max(1, capacity_transitions // max_length)
        self.reward_fn = reward_fn
        self.future_p = 1.0 - 1.0 / (1.0 + replay_k)
        step_bytes = 4 * ((obs_dim + goal_dim) * (max_length + 1) + (goal_dim + action_dim) * max_length)
        needed, memory = self.capacity * step_bytes, physical_memory()
        if memory is not None and needed > memory:
            raise ModbenchError(
                f"replay buffer: {capacity_transitions:,} transitions need {needed / 2**30:,.1f} GiB, more "
                f"than this machine's {memory / 2**30:,.1f} GiB; lower buffer_size"
            )
        self.obs = np.zeros((self.capacity, max_length + 1, obs_dim), dtype=np.float32)
        self.ag = np.zeros((self.capacity, max_length + 1, goal_dim), dtype=np.float32)
        self.g = np.zeros((self.capacity, max_length, goal_dim), dtype=np.float32)
        self.actions = np.zeros((self.capacity, max_length, action_dim), dtype=np.float32)
        self.lengths = np.zeros(self.capacity, dtype=np.int64)
        self.stored = 0  # episodes stored so far (the next one goes to stored % capacity)

    @property
    def n_episodes(self) -> int:
        return min(self.stored, self.capacity)

    def store(self, segment: Segment) -> None:
        length = len(segment)
        if not 1 <= length <= self.max_length:
            raise ValueError(f"segment length {length} outside [1, {self.max_length}]")
        i = self.stored % self.capacity
        self.obs[i, : length + 1] = segment.observations
        self.ag[i, : length + 1] = segment.achieved_goals
        self.g[i, :length] = segment.desired_goals
        self.actions[i, :length] = segment.actions
        self.lengths[i] = length
        self.stored += 1

    def _sample_indices(
        self, n: int, rng: np.random.Generator, rows: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Uniform over the transitions of episodes ``rows``: uniform (episode, t) pairs,
        rejecting t >= length."""
        lengths = self.lengths[rows]
        if lengths.min() == self.max_length:  # every episode full: no rejection needed
            return rows[rng.integers(0, rows.size, n)], rng.integers(0, self.max_length, n)
        episodes, steps = [], []
        need = n
        while need > 0:
            e = rng.integers(0, rows.size, 2 * need)
            t = rng.integers(0, self.max_length, 2 * need)
            keep = t < lengths[e]
            episodes.append(rows[e[keep][:need]])
            steps.append(t[keep][:need])
            need -= len(episodes[-1])
        return np.concatenate(episodes), np.concatenate(steps)

    def sample(self, n: int, rng: np.random.Generator, recent: int | None = None) -> Batch:
        """``n`` HER-relabelled transitions from every stored episode, or from the ``recent`` last
        stored ones only (as baselines draws its normalizer samples from each new batch)."""
        if self.stored == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        if recent is None:
            rows = np.arange(self.n_episodes)
        else:
            rows = np.arange(self.stored - min(recent, self.n_episodes), self.stored) % self.capacity
        e, t = self._sample_indices(n, rng, rows)
        goals = self.g[e, t].copy()
        her = rng.random(n) < self.future_p
        # a future achieved goal of the same episode: index in [t + 1, length]
        future = t + 1 + (rng.random(n) * (self.lengths[e] - t)).astype(np.int64)
        goals[her] = self.ag[e[her], future[her]]
        next_ag = self.ag[e, t + 1]
        rewards = np.asarray(self.reward_fn(next_ag, goals), dtype=np.float32).reshape(n)
        return Batch(self.obs[e, t], self.obs[e, t + 1], goals, self.actions[e, t], rewards)
