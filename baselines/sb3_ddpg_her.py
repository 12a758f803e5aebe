"""``sb3_ddpg_her``: Stable-Baselines3 DDPG + HerReplayBuffer, the independent reference.

It exists to show that modbench's own learner is faithful, so it is set as close to baselines
HER as SB3 allows and evaluated with the same protocol (deterministic test episodes after every
epoch of ``cycles`` x ``rollouts_per_cycle`` episodes; success at the last step).

Matched: 3x256 actor and critic, lr 1e-3, buffer 1e6, batch 256 (x workers-equivalent),
gamma 1 - 1/T, HER 'future' with 4 sampled goals, Gaussian noise 0.2, training after every
``rollouts_per_cycle`` episodes with ``updates_per_cycle`` gradient steps, first updates after
the first cycle's episodes.
Not matched (SB3 has no such option): no observation/goal normalizer (VecNormalize would also
normalize the goals HER relabels), no 30% random actions, no action L2 penalty, no clipping of
the target to [-1/(1-gamma), 0]; target networks move after every update with ``tau`` (0.05,
i.e. polyak 0.95) instead of once per cycle. No checkpoints: an interrupted run starts over.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from modbench.core.budget import Budget, EvalPoint
from modbench.core.features import ACTION_DIM
from modbench.core.modules import Composer
from modbench.learn.agents import Agent, TargetRun
from modbench.learn.training import eval_seed, evaluate


class _SB3Controller:
    """The ``Controller`` of an SB3 model: lets the shared evaluation drive it."""

    def __init__(self, model: Any) -> None:
        self.model = model

    def act(self, obs: dict[str, np.ndarray], active: int, rng: np.random.Generator | None) -> np.ndarray:
        action, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(action, dtype=np.float32)


class SB3DDPGHerAgent(Agent):
    """Stable-Baselines3's DDPG+HER: the reference implementation for fidelity."""

    def __init__(
        self, device: str = "cpu", tau: float = 0.05, noise_std: float = 0.2, hidden: int = 256
    ) -> None:
        self.device = device
        self.tau = tau
        self.noise_std = noise_std
        self.hidden = hidden

    def settings(self) -> dict[str, Any]:
        return {"device": self.device, "tau": self.tau, "noise_std": self.noise_std, "hidden": self.hidden}

    def batch_size(self, budget: Budget) -> int:
        return 256 * budget.workers_equivalent  # baselines HER's batch per worker

    def fit(self, run: TargetRun) -> list[EvalPoint]:
        import time

        from stable_baselines3 import DDPG, HerReplayBuffer
        from stable_baselines3.common.noise import NormalActionNoise

        budget, seed, on_epoch = run.budget, run.seed, run.on_epoch
        env, eval_env = run.env, run.eval_env
        spec = run.task
        horizon = spec.max_episode_steps
        episodes_per_cycle = budget.episodes_per_cycle
        model = DDPG(
            "MultiInputPolicy", env,
            replay_buffer_class=HerReplayBuffer,
            replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
            learning_rate=1e-3, buffer_size=1_000_000, batch_size=run.batch_size,
            tau=self.tau, gamma=1.0 - 1.0 / horizon,
            train_freq=(episodes_per_cycle, "episode"), gradient_steps=budget.updates_per_cycle,
            # SB3 trains once num_timesteps > learning_starts: this makes the first updates follow
            # the first cycle's episodes, as in baselines
            learning_starts=episodes_per_cycle * horizon - 1,
            action_noise=NormalActionNoise(np.zeros(ACTION_DIM), self.noise_std * np.ones(ACTION_DIM)),
            policy_kwargs={"net_arch": {"pi": [self.hidden] * 3, "qf": [self.hidden] * 3}},
            seed=seed, device=self.device, verbose=0,
        )  # fmt: skip
        composer = Composer(spec)
        controller = _SB3Controller(model)
        eval_env.reset(seed=eval_seed(seed))
        start = time.perf_counter()
        curve: list[EvalPoint] = []

        def record(epoch: int) -> None:
            result = evaluate(eval_env, composer, controller, budget.test_episodes)
            steps = int(model.num_timesteps)
            updates = int(getattr(model, "_n_updates", 0))
            point = EvalPoint(
                epoch, steps, updates, time.perf_counter() - start, result.success_rate, result.mean_return,
                result.module_success, result.handover_behind,
            )  # fmt: skip
            curve.append(point)
            if on_epoch is not None:
                on_epoch(point)

        record(0)
        steps_per_epoch = budget.cycles * episodes_per_cycle * horizon
        for epoch in range(1, budget.epochs + 1):
            model.learn(total_timesteps=steps_per_epoch, reset_num_timesteps=epoch == 1, progress_bar=False)
            record(epoch)
            if budget.stops_after(curve):
                break
        return curve
