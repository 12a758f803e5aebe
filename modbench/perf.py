"""Speed measurements printed side by side in one run (this machine is shared and noisy).

``adapter_overhead`` steps each adapter and the raw simulator environment it wraps in
alternating chunks with identical seeds and actions, so that both see the same load.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

from modbench.registry import make_task, task_spec


@dataclass(frozen=True)
class OverheadResult:
    task_id: str
    reference_env: str
    raw_steps_per_s: float
    adapter_steps_per_s: float

    @property
    def ratio(self) -> float:
        return self.adapter_steps_per_s / self.raw_steps_per_s


def _time_chunk(env: gymnasium.Env, actions: np.ndarray, seed: int) -> float:
    env.reset(seed=seed)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return time.perf_counter() - start


def adapter_overhead(
    task_id: str, steps: int = 2000, chunks: int = 10, progress: Callable[[], None] | None = None
) -> OverheadResult:
    """Steps/s of ``task_id`` and of its ``reference_env``, in ``chunks`` alternating chunks."""
    spec = task_spec(task_id)
    if spec.reference_env is None:
        raise ValueError(f"{task_id} wraps no simulator environment")
    adapter = make_task(task_id)
    raw = gymnasium.make(spec.reference_env, **spec.reference_kwargs)
    rng = np.random.default_rng(0)
    per_chunk = max(1, steps // chunks)
    times = {"raw": 0.0, "adapter": 0.0}
    for chunk in range(chunks):
        actions = rng.uniform(-1.0, 1.0, size=(per_chunk, 4)).astype(np.float32)
        order = [("raw", raw), ("adapter", adapter)]
        for name, env in order if chunk % 2 == 0 else order[::-1]:
            times[name] += _time_chunk(env, actions, seed=chunk)
        if progress is not None:
            progress()
    adapter.close()
    raw.close()
    total = per_chunk * chunks
    return OverheadResult(task_id, spec.reference_env, total / times["raw"], total / times["adapter"])


# --- learner ---------------------------------------------------------------------------------


def _fetch_push_like_learner(buffer_size: int, seed: int = 0) -> Any:
    """A learner of FetchPush's shapes (25-dim obs, 3-dim goal, 4-dim action, T=50), buffer filled."""
    from modbench.ddpg import DDPGConfig, DDPGLearner
    from modbench.modules import sparse_reward
    from modbench.replay import Segment

    learner = DDPGLearner(
        25, 3, 4, 50, lambda a, d: sparse_reward(a, d, 0.05), DDPGConfig(buffer_size=buffer_size), seed
    )
    rng = np.random.default_rng(seed)
    segments = [
        Segment(
            rng.normal(size=(51, 25)),
            rng.normal(size=(51, 3)),
            rng.normal(size=(50, 3)),
            rng.uniform(-1, 1, (50, 4)),
        )
        for _ in range(100)
    ]
    learner.store(segments)
    return learner


class BareUpdate:
    """The compute floor: one DDPG update of the same 3x256 networks and batch, in plain PyTorch.

    Written as the usual single-file implementations do (CleanRL style): pre-made tensors, no
    sampling, no normalization; critic step, then actor step; Adam with PyTorch's defaults.
    """

    def __init__(self, obs_dim: int = 25, goal_dim: int = 3, action_dim: int = 4, batch: int = 256) -> None:
        import torch

        from modbench.ddpg import mlp

        self.torch = torch
        d = obs_dim + goal_dim
        self.actor, self.critic = (
            mlp([d, 256, 256, 256, action_dim], torch.nn.Tanh()),
            mlp([d + action_dim, 256, 256, 256, 1]),
        )
        self.target_actor, self.target_critic = (
            mlp([d, 256, 256, 256, action_dim], torch.nn.Tanh()),
            mlp([d + action_dim, 256, 256, 256, 1]),
        )
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=1e-3)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=1e-3)
        self.x, self.x_next = torch.randn(batch, d), torch.randn(batch, d)
        self.u, self.r = torch.rand(batch, action_dim) * 2 - 1, -torch.ones(batch, 1)

    def __call__(self) -> None:
        torch = self.torch
        with torch.no_grad():
            q_next = self.target_critic(torch.cat([self.x_next, self.target_actor(self.x_next)], 1))
            target = (self.r + 0.98 * q_next).clamp(-50.0, 0.0)
        critic_loss = (self.critic(torch.cat([self.x, self.u], 1)) - target).pow(2).mean()
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        pi = self.actor(self.x)
        actor_loss = -self.critic(torch.cat([self.x, pi], 1)).mean() + pi.pow(2).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()


def interleaved_ms(candidates: dict[str, Callable[[], Any]], calls: int, chunks: int) -> dict[str, float]:
    """Milliseconds per call of each candidate, timed in alternating chunks (same load for all)."""
    totals = dict.fromkeys(candidates, 0.0)
    per_chunk = max(1, calls // chunks)
    names = list(candidates)
    for fn in candidates.values():  # warm-up
        for _ in range(5):
            fn()
    for chunk in range(chunks):
        for name in names if chunk % 2 == 0 else names[::-1]:
            fn = candidates[name]
            start = time.perf_counter()
            for _ in range(per_chunk):
                fn()
            totals[name] += time.perf_counter() - start
    return {name: 1e3 * total / (per_chunk * chunks) for name, total in totals.items()}


def update_cost(calls: int = 400, chunks: int = 8) -> dict[str, float]:
    """ms per update: modbench's learner (HER sampling + normalization + update) vs the bare floor."""
    learner = _fetch_push_like_learner(buffer_size=100_000)
    return interleaved_ms(
        {"modbench learner.update": learner.update, "bare PyTorch update": BareUpdate()}, calls, chunks
    )


def training_throughput(task_id: str, cycles: int, rounds: int) -> dict[str, float]:
    """Env steps/s of the whole training loop (thesis ratio: 100 steps, 40 updates per cycle):
    modbench ``ddpg_her`` vs SB3 ``sb3_ddpg_her``, alternating rounds of one short epoch each."""
    from modbench.agents import Budget, make_agent

    budget = Budget(epochs=1, cycles=cycles, test_episodes=1)
    steps = dict.fromkeys(("ddpg_her", "sb3_ddpg_her"), 0.0)
    seconds = dict.fromkeys(steps, 0.0)
    for round_ in range(rounds):
        for name in list(steps) if round_ % 2 == 0 else list(steps)[::-1]:
            curve = make_agent(name).train(task_id, budget, seed=round_)
            steps[name] += curve[-1].env_steps
            seconds[name] += curve[-1].wall_s - curve[0].wall_s
    return {name: steps[name] / seconds[name] for name in steps}


def peak_memory_mb(task_id: str, buffer_size: int = 1_000_000, cycles: int = 2) -> dict[str, float]:
    """Peak resident memory (MB) of a child process training ``ddpg_her`` with a full-size buffer."""
    import json
    import subprocess
    import sys

    code = (
        "import json, resource, torch; torch.set_num_threads(1)\n"
        "import modbench.tasks, modbench.baselines\n"
        "from modbench.agents import Budget, make_agent\n"
        f"agent = make_agent('ddpg_her', buffer_size={buffer_size})\n"
        f"agent.train({task_id!r}, Budget(epochs=1, cycles={cycles}, test_episodes=1), seed=0)\n"
        "print(json.dumps({'peak_rss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    result: dict[str, float] = json.loads(out.strip().splitlines()[-1])
    # the buffer's arrays are allocated in full but only touched as episodes arrive
    obs, goal, act, horizon = 25, 3, 4, 50
    episodes = buffer_size // horizon
    result["buffer_allocated_mb"] = (
        4 * episodes * ((horizon + 1) * (obs + goal) + horizon * (goal + act)) / 2**20
    )
    return result


# --- runner ----------------------------------------------------------------------------------


def runner_speedup(profile: str = "ci", workers: tuple[int, ...] = (1, 2)) -> dict[int, float]:
    """Wall seconds of the whole ``profile`` matrix with each number of local workers, each into
    a fresh temporary results folder (so nothing is skipped)."""
    import tempfile
    from pathlib import Path

    from modbench.matrix import load_matrix
    from modbench.runner import run_matrix

    matrix = load_matrix(profile)
    seconds = {}
    for n in workers:
        with tempfile.TemporaryDirectory() as results:
            start = time.perf_counter()
            report = run_matrix(matrix, Path(results), workers=n)
            seconds[n] = time.perf_counter() - start
            if report.failed:
                raise RuntimeError(f"runs failed while timing the runner: {report.failed}")
    return seconds
