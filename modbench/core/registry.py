"""The one registry of tasks: modbench's own specs, also registered with Gymnasium.

``gymnasium.make("modbench/FetchPush-v0")`` works once ``modbench.tasks`` has been imported
(``import modbench.tasks``). The registry imports no task and no agent: ``modbench.experiments.builtins``
imports the bundled ones, which register themselves.
"""

from __future__ import annotations

from typing import Any

import gymnasium

from modbench.core.decompose import unknown_skill
from modbench.core.errors import ModbenchError, SpecError
from modbench.core.modules import Composer
from modbench.core.named import LOADING_PLUGIN, Named
from modbench.core.spec import TaskSpec

_TASKS: Named[TaskSpec] = Named("task")


def register_task(spec: TaskSpec, entry_point: str, kwargs: dict[str, Any] | None = None) -> None:
    """Register ``spec`` under ``spec.id`` here and with Gymnasium (idempotent for equal specs). A
    plugin (``modbench.experiments.plugins``) may not take the id of a task modbench or another
    plugin registered, nor of another Gymnasium environment."""
    if not isinstance(spec, TaskSpec):
        raise ModbenchError(f"register_task: spec must be a modbench.core.spec.TaskSpec, got {spec!r}")
    _TASKS.refuse_taken(spec.id)  # before Gymnasium's registry is touched
    if LOADING_PLUGIN.get() is not None and spec.id in gymnasium.registry and spec.id not in task_ids():
        raise ModbenchError(f"task {spec.id!r} is already a Gymnasium environment; give yours another id")
    for i, module in enumerate(spec.modules):  # a misspelt skill would silently match no stored module
        problem = unknown_skill(module.skill)
        if problem is not None:
            raise SpecError(f"register_task: task {spec.id!r}: modules[{i}] ({module.name}).skill: {problem}")
    Composer(spec)  # builds every module view: fails early on an inconsistent spec
    gymnasium.register(
        id=spec.id,
        entry_point=entry_point,
        max_episode_steps=spec.max_episode_steps,
        kwargs=dict(kwargs or {}),
    )
    _TASKS.add(spec.id, spec)


def task_ids() -> list[str]:
    return _TASKS.names()


def task_spec(task_id: str) -> TaskSpec:
    return _TASKS.get(task_id)


def make_task(task_id: str, **kwargs: Any) -> gymnasium.Env:
    """``gymnasium.make`` of a registered modbench task (with its TimeLimit)."""
    task_spec(task_id)
    return gymnasium.make(task_id, **kwargs)
