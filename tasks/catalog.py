"""The shipped decompositions of the tasks (``decompositions.toml`` beside this file).

Every adapter takes its tasks' default modules (the ``centre`` decomposition) from that file, so
a task's modules are declared once, as data; ``modbench.core.decompose`` reads and checks it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from modbench.core.decompose import DEFAULT, register_decompositions, shipped
from modbench.core.spec import ModuleSpec, TaskSpec

DECOMPOSITIONS = Path(__file__).resolve().with_name("decompositions.toml")


def default_modules(task_id: str) -> tuple[tuple[ModuleSpec, ...], tuple[tuple[str, str], ...]]:
    """The modules and edges of ``task_id``'s default decomposition."""
    register_decompositions(DECOMPOSITIONS)
    chosen = shipped().get(task_id, DEFAULT)
    return chosen.modules, chosen.edges


def catalog_spec(task_id: str, **fields: Any) -> TaskSpec:
    """``task_id``'s ``TaskSpec``: the adapter's ``fields`` with the modules and edges of the task's
    default decomposition."""
    modules, edges = default_modules(task_id)
    return TaskSpec(id=task_id, modules=modules, edges=edges, **fields)
