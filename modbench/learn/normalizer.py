"""Running mean/std normalizer of observations and goals, as in OpenAI baselines HER.

Statistics are sums in float64; ``std = sqrt(max(eps^2, E[x^2] - E[x]^2))`` and normalized
values are clipped to ``[-clip, clip]``. Statistics change only when ``recompute`` is called
(baselines recomputes them once per stored batch of episodes).

As in baselines (``baselines/her/normalizer.py``: ``count`` is created with ``tf.ones_initializer``,
``sum`` and ``sumsq`` with zeros), the count starts at 1: one phantom zero sample, so
``E[x] = sum / (n + 1)`` and ``E[x^2] = sumsq / (n + 1)`` after n real samples. Early in training
this shrinks the mean towards 0 and widens the std by about ``|mean| / sqrt(n)`` (for Fetch
positions near 1 m, several times the true std over the first cycles).
"""

from __future__ import annotations

import numpy as np


class Normalizer:
    INITIAL_COUNT = 1.0  # baselines' count variable starts at one, its sums at zero

    def __init__(self, size: int, eps: float = 0.01, clip: float = 5.0) -> None:
        self.size = size
        self.eps = eps
        self.clip = clip
        self.sum = np.zeros(size)
        self.sumsq = np.zeros(size)
        self.count = self.INITIAL_COUNT
        self.mean = np.zeros(size)
        self.std = np.ones(size)

    def update(self, x: np.ndarray) -> None:
        """Add rows ``x`` of shape ``(n, size)`` to the running sums."""
        x = np.asarray(x, dtype=np.float64).reshape(-1, self.size)
        self.sum += x.sum(axis=0)
        self.sumsq += np.square(x).sum(axis=0)
        self.count += x.shape[0]

    def recompute(self) -> None:
        if self.count <= self.INITIAL_COUNT:  # nothing added yet: mean 0 and std 1, as baselines starts
            return
        self.mean = self.sum / self.count
        self.std = np.sqrt(np.maximum(self.eps**2, self.sumsq / self.count - np.square(self.mean)))

    def normalize(self, x: np.ndarray) -> np.ndarray:
        """``(..., size) -> (..., size)`` float32, clipped to ``[-clip, clip]``."""
        out = (np.asarray(x) - self.mean) / self.std
        return np.clip(out, -self.clip, self.clip).astype(np.float32)

    def state(self) -> dict[str, np.ndarray]:
        return {"sum": self.sum.copy(), "sumsq": self.sumsq.copy(), "count": np.array([self.count])}

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        if state["sum"].shape != (self.size,):
            raise ValueError(f"normalizer state has size {state['sum'].shape}, expected ({self.size},)")
        self.sum = np.array(state["sum"], dtype=np.float64)
        self.sumsq = np.array(state["sumsq"], dtype=np.float64)
        self.count = float(np.asarray(state["count"]).reshape(-1)[0])
        self.recompute()
