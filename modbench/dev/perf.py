"""Speed measurements printed side by side in one run (this machine is shared and noisy).

``adapter_overhead`` steps each adapter and the raw simulator environment it wraps in
alternating chunks with identical seeds and actions, so that both see the same load;
``runner_speedup`` times a profile with 1 and with N workers. The learner's measurements are in
``modbench.dev.learner_perf``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import gymnasium
import numpy as np

from modbench.core.features import ACTION_DIM
from modbench.core.registry import make_task, task_spec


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
        actions = rng.uniform(-1.0, 1.0, size=(per_chunk, ACTION_DIM)).astype(np.float32)
        order = [("raw", raw), ("adapter", adapter)]
        for name, env in order if chunk % 2 == 0 else order[::-1]:
            times[name] += _time_chunk(env, actions, seed=chunk)
        if progress is not None:
            progress()
    adapter.close()
    raw.close()
    total = per_chunk * chunks
    return OverheadResult(task_id, spec.reference_env, total / times["raw"], total / times["adapter"])


# --- runner ----------------------------------------------------------------------------------


def runner_speedup(profile: str = "ci", workers: tuple[int, ...] = (1, 2)) -> dict[int, float]:
    """Wall seconds of the whole ``profile`` matrix with each number of local workers, each into
    a fresh temporary results folder (so nothing is skipped)."""
    import tempfile
    from pathlib import Path

    from modbench.experiments.matrix import load_matrix
    from modbench.experiments.runner import run_matrix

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
