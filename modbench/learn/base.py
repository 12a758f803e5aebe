"""The base of every agent built on the shared DDPG+HER learner (all bundled agents but SB3's).

It holds what they share beyond ``Agent``'s environments: the device and the DDPG settings
(``DDPGConfig``, from the keyword settings the agent does not take itself), the run info,
``settings()`` (the agent's own settings, then the device and the DDPG ones) and the batch size. A
subclass holds only what makes it different: its own settings (``own_settings``) and ``fit``.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from modbench.learn.agents import Agent, Budget
from modbench.learn.ddpg import DDPGConfig


class LearnerAgent(Agent):
    def __init__(self, device: str = "cpu", **config: Any) -> None:
        self.device = device
        self.config = DDPGConfig(**config)
        self.info: dict[str, Any] = {}

    def own_settings(self) -> dict[str, Any]:
        """The agent's own resolved settings (recorded before the device and the DDPG settings)."""
        return {}

    def settings(self) -> dict[str, Any]:
        return {**self.own_settings(), "device": self.device, **asdict(self.config)}

    def batch_size(self, budget: Budget) -> int:
        return self.config.batch_size * budget.workers_equivalent
