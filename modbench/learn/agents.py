"""Agents: what the runner trains. A small protocol and the target run it trains on (its budget and
curve records are ``modbench.core.budget``'s).

Agents register themselves here by name (``register_agent``); the bundled baselines do so when
``modbench.baselines`` is imported (``modbench.experiments.builtins.load_builtin_agents``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from modbench.core.budget import Budget, EvalPoint
from modbench.core.errors import ModbenchError
from modbench.core.named import Named
from modbench.core.task import batched_reward
from modbench.core.validate import check_device

if TYPE_CHECKING:
    import gymnasium

    from modbench.core.spec import TaskSpec


OnEpoch = Callable[[EvalPoint], None]


@dataclass(frozen=True)
class TargetRun:
    """One training run on the target task, as ``Agent.fit`` receives it: ``task`` is the target
    task decomposed as the agent's settings say (``Agent.target``), resolved once for the run."""

    task_id: str
    task: TaskSpec
    budget: Budget
    seed: int
    env: gymnasium.Env
    eval_env: gymnasium.Env
    batch_size: int  # samples per update: the agent's batch size times the budget's workers_equivalent
    on_epoch: OnEpoch | None
    checkpoint: Path | None

    @functools.cached_property
    def reward(self) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """The task's batched reward: ``reward(achieved, desired)``."""
        return batched_reward(self.env)


class Agent:
    """Trains on one task from its own initialization and reports an ``EvalPoint`` per epoch.

    ``train`` builds the target task's training and evaluation environments, closes them however
    training ends, and hands them to ``fit`` (what each agent implements) with the batch size. With
    ``checkpoint`` (a folder), an agent that supports it saves its state there after every epoch and
    resumes from a checkpoint it finds there. ``info`` is what the last training decided on its own
    (e.g. transfer sources), recorded with the run (``run_info``).
    """

    info: dict[str, Any]

    def settings(self) -> dict[str, Any]:
        """The agent's resolved settings, recorded with every run."""
        raise NotImplementedError

    def run_info(self) -> dict[str, Any]:
        return getattr(self, "info", {})

    @classmethod
    def untransferred(cls, settings: dict[str, Any]) -> dict[str, Any]:
        """``settings`` (as a matrix arm writes them) changed to learn from scratch, transferring
        nothing: the regression gate's control (``modbench regress --without-transfer``). An agent
        that transfers nothing keeps them."""
        return settings

    def decomposition(self) -> str | None:
        """The decomposition of the target task this agent's settings name (``modbench.core.decompose``:
        a shipped name or ``FILE.toml[:NAME]``); None: the task's default."""
        return None

    def target(self, task_id: str) -> TaskSpec:
        """``task_id`` decomposed as this agent learns it (``decomposition``): the one place an agent
        resolves its decomposition (``TargetRun.task``, the dry run's checks)."""
        from modbench.core.decompose import decomposed
        from modbench.core.registry import task_spec

        return decomposed(task_spec(task_id), self.decomposition())

    def batch_size(self, budget: Budget) -> int:
        """Samples per update under ``budget``."""
        raise NotImplementedError

    def check_sources(self, task_id: str) -> None:
        """Refuse (``ModbenchError``, one line) the transfer sources or module repository this agent's
        settings name that training on ``task_id`` could not load, before anything trains
        (``modbench run --dry-run``). An agent that loads none has nothing to check."""

    def plan_notes(self, task_id: str) -> list[str]:
        """Lines ``modbench run --dry-run`` prints of this agent's run on ``task_id`` beyond its
        settings: what a default it was not given decides (M-DDPG: the module a transfer it was not
        told copies). Cheap: nothing is built or trained."""
        return []

    def train(
        self,
        task_id: str,
        budget: Budget,
        seed: int,
        on_epoch: OnEpoch | None = None,
        checkpoint: Path | None = None,
    ) -> list[EvalPoint]:
        from modbench.core.registry import make_task

        env, eval_env = make_task(task_id), make_task(task_id)
        try:
            run = TargetRun(
                task_id, self.target(task_id), budget, seed, env, eval_env, self.batch_size(budget),
                on_epoch, checkpoint,
            )  # fmt: skip
            return self.fit(run)
        finally:
            env.close()
            eval_env.close()

    def fit(self, run: TargetRun) -> list[EvalPoint]:
        """Train on ``run.task_id``: the curve, one point an epoch (epoch 0 before training)."""
        raise NotImplementedError


AgentFactory = Callable[..., Agent]
_AGENTS: Named[AgentFactory] = Named("agent")


def register_agent(name: str, factory: AgentFactory) -> None:
    _AGENTS.add(name, factory)


def agent_names() -> list[str]:
    return _AGENTS.names()


def agent_factory(name: str) -> AgentFactory:
    """What ``make_agent(name, ...)`` calls (a class, for the bundled agents)."""
    return _AGENTS.get(name)


def untransferred_settings(name: str, settings: dict[str, Any]) -> dict[str, Any]:
    """``settings`` of agent ``name`` changed to transfer nothing (``Agent.untransferred``; a
    factory that is not an ``Agent`` class keeps them)."""
    factory = agent_factory(name)
    return (
        factory.untransferred(settings)
        if isinstance(factory, type) and issubclass(factory, Agent)
        else settings
    )


def make_agent(name: str, **settings: Any) -> Agent:
    factory = agent_factory(name)
    if "device" in settings:
        settings["device"] = check_device(settings["device"], f"agent {name!r}: device")
    try:
        return factory(**settings)
    except TypeError as error:  # an unknown or misspelt setting
        raise ModbenchError(f"agent {name!r}: bad setting ({error})") from None
