"""The base of every agent built on the shared DDPG+HER learner (all bundled agents but SB3's).

An agent declares its own settings as a frozen dataclass (``Settings``, an ``AgentSettings``:
typed fields with their defaults, checked by ``check``) and implements ``fit``: what makes it
different. The base splits the keyword settings between that dataclass and ``DDPGConfig`` (every
other key), holds the device and the run info, and gives ``settings()`` (the agent's own settings,
then the device and the DDPG ones) and the batch size; ``Agent`` builds the environments.
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass
from typing import Any, ClassVar

from modbench.core.budget import Budget
from modbench.core.validate import check_dataclass, refuse_unknown_keys
from modbench.learn.agents import Agent
from modbench.learn.ddpg import DDPGConfig


@dataclass(frozen=True)
class AgentSettings:
    """An agent's own settings; ``check`` validates (and coerces) them, naming the agent."""

    def check(self, agent: str) -> None:
        check_dataclass(self, agent)

    def record(self) -> dict[str, Any]:
        """The settings as a run records them (``settings()``)."""
        return asdict(self)


class LearnerAgent(Agent):
    name: ClassVar[str]
    Settings: ClassVar[type[AgentSettings]] = AgentSettings

    def __init__(self, device: str = "cpu", **settings: Any) -> None:
        own = {f.name for f in dataclasses.fields(self.Settings)}
        valid = own | {f.name for f in dataclasses.fields(DDPGConfig)} | {"device"}
        refuse_unknown_keys(settings, valid, f"agent {self.name!r}: bad setting")  # one line naming the key
        self.own = self.Settings(**{k: v for k, v in settings.items() if k in own})
        self.own.check(self.name)
        self.device = device
        self.config = DDPGConfig(**{k: v for k, v in settings.items() if k not in own})
        self.info: dict[str, Any] = {}

    def settings(self) -> dict[str, Any]:
        return {**self.own.record(), "device": self.device, **asdict(self.config)}

    def batch_size(self, budget: Budget) -> int:
        return self.config.batch_size * budget.workers_equivalent
