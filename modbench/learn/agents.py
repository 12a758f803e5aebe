"""Agents: what the runner trains. A small protocol, a training budget, and the curve records.

Agents register themselves here by name (``register_agent``); the bundled baselines do so when
``modbench.baselines`` is imported (``modbench.experiments.builtins.load_builtin_agents``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from modbench.core.errors import ModbenchError
from modbench.core.named import Named
from modbench.core.task import batched_reward
from modbench.core.validate import check_dataclass, check_device

if TYPE_CHECKING:
    import gymnasium


#: The largest count a budget field may hold (epochs, cycles, rollouts, updates, test episodes, ...):
#: far beyond any run (the thesis campaign's longest cap is 200 epochs), far below a typo's 1e300.
MAX_BUDGET_COUNT = 100_000


@dataclass(frozen=True)
class Budget:
    """The epoch structure of the thesis protocol (section 5.1) and of baselines HER.

    An epoch is ``cycles`` cycles; a cycle collects ``rollouts_per_cycle * workers_equivalent``
    episodes, then makes ``updates_per_cycle`` updates on batches of
    ``batch_size * workers_equivalent`` samples (the gradient N MPI workers would average), then
    moves the target networks. After every epoch, ``test_episodes`` deterministic episodes are
    evaluated; epoch 0 is an evaluation before any training.
    """

    epochs: int = 50
    cycles: int = 50
    rollouts_per_cycle: int = 2
    updates_per_cycle: int = 40
    test_episodes: int = 10
    workers_equivalent: int = 1
    stop_at_success: float | None = None  # stop once the test success reaches it ...
    stop_window: int = 1  # ... as the mean of this many consecutive evaluations after epoch 0

    def __post_init__(self) -> None:
        check_dataclass(self, "budget")
        if self.stop_at_success is not None and not 0.0 <= self.stop_at_success <= 1.0:
            raise ModbenchError(f"budget: stop_at_success must lie in [0, 1], got {self.stop_at_success}")
        for name, value in asdict(self).items():
            if name == "stop_at_success":
                continue
            minimum = 0 if name == "epochs" else 1  # 0 epochs: the evaluation before training only
            if value < minimum:
                raise ModbenchError(f"budget: {name} must be an integer >= {minimum}, got {value!r}")
            if value > MAX_BUDGET_COUNT:
                shown = value if value < 10**9 else f"{value:.3g}" if value < 2**1023 else "more"
                raise ModbenchError(f"budget: {name} must be an integer <= {MAX_BUDGET_COUNT:,}, got {shown}")
        if self.stop_window != 1 and self.stop_at_success is None:
            raise ModbenchError(
                f"budget: stop_window needs stop_at_success (the rate its mean of {self.stop_window} "
                "evaluations is compared with)"
            )

    def stops_after(self, curve: list[EvalPoint]) -> bool:
        """Whether training ends after the last epoch of ``curve``: the mean test success of its last
        ``stop_window`` evaluations after epoch 0 reached ``stop_at_success`` (the time-to-threshold
        rule of the report, so a stopped run has reached the threshold by the report's reading)."""
        trained = [p.success_rate for p in curve if p.epoch > 0][-self.stop_window :]
        return (
            self.stop_at_success is not None
            and len(trained) == self.stop_window
            and sum(trained) / self.stop_window >= self.stop_at_success
        )

    def record(self) -> dict[str, Any]:
        """The budget as a run records it (and its key hashes). ``stop_window`` came after runs had
        been recorded: it appears only when set, so that those runs keep their keys."""
        out = asdict(self)
        if self.stop_window == 1:
            del out["stop_window"]
        return out

    @property
    def episodes_per_cycle(self) -> int:
        return self.rollouts_per_cycle * self.workers_equivalent


@dataclass(frozen=True)
class EvalPoint:
    """One evaluation of the curve. ``epoch`` 0 is before training; steps and seconds are cumulative."""

    epoch: int
    env_steps: int
    updates: int
    wall_s: float
    success_rate: float
    mean_return: float
    module_success: dict[str, float] = field(default_factory=dict)
    handover_behind: dict[str, float] = field(default_factory=dict)  # see modbench.learn.training.evaluate

    def row(self) -> dict[str, Any]:
        """A flat table row: module success rates as ``success/<module>`` columns, the fraction of
        episodes in which a module handed over from behind the object as ``behind/<module>``."""
        out = {k: v for k, v in asdict(self).items() if k not in ("module_success", "handover_behind")}
        out.update({f"success/{m}": v for m, v in self.module_success.items()})
        out.update({f"behind/{m}": v for m, v in self.handover_behind.items()})
        return out


OnEpoch = Callable[[EvalPoint], None]


@dataclass(frozen=True)
class TargetRun:
    """One training run on the target task, as ``Agent.fit`` receives it."""

    task_id: str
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
                task_id, budget, seed, env, eval_env, self.batch_size(budget), on_epoch, checkpoint
            )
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


def make_agent(name: str, **settings: Any) -> Agent:
    factory = agent_factory(name)
    if "device" in settings:
        settings["device"] = check_device(settings["device"], f"agent {name!r}: device")
    try:
        return factory(**settings)
    except TypeError as error:  # an unknown or misspelt setting
        raise ModbenchError(f"agent {name!r}: bad setting ({error})") from None
