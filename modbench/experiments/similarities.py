"""The module similarity a results folder's M-DDPG runs saw: what the report's heatmap draws.

Before it trains, the runner scores every module of each scenario's target task against every
module stored in the repository its M-DDPG arms use (``modbench.mddpg.similarity``: descriptors
only, no probe, no environment built) and writes the table into the results folder's
``similarity.json``; the report only reads it. A matrix without an M-DDPG arm writes none.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

from modbench.core.errors import ModbenchError
from modbench.core.files import read_json, write_json
from modbench.core.registry import task_spec
from modbench.mddpg.repository import SHIPPED, ModuleRepository
from modbench.mddpg.similarity import SCORING_VERSION, descriptor_similarity

SIMILARITY_FILE = "similarity.json"


def similarity_table(targets: list[str], repository: Path) -> dict[str, Any] | None:
    """Each module of ``targets`` (task ids) against each module stored in ``repository``: rows
    ``TASK:MODULE`` of the targets, columns of the stored modules, scores in [0, 1]; None when the
    repository is missing or empty."""
    try:
        stored = ModuleRepository(repository).descriptors()
    except ModbenchError:
        return None
    if not stored:
        return None
    specs = {t: task_spec(t) for t in dict.fromkeys(targets)}
    rows = [(f"{t.split('/')[-1]}:{m.name}", spec, m) for t, spec in specs.items() for m in spec.modules]
    return {
        "repository": str(repository),
        "scoring_version": SCORING_VERSION,
        "targets": [name for name, _, _ in rows],
        "stored": [f"{d.task.split('/')[-1]}:{d.module}" for d in stored],
        "scores": [[round(descriptor_similarity(spec, m, d), 6) for d in stored] for _, spec, m in rows],
    }


def measure_similarity(targets: list[str], repository: str | None, folder: Path) -> None:
    """Write ``folder/similarity.json`` for ``targets`` against ``repository`` (None: the shipped
    one) unless it holds that table already; a read-only folder is left as it is."""
    table = similarity_table(targets, Path(repository) if repository else SHIPPED)
    if table is None or read_json(folder / SIMILARITY_FILE) == table:
        return
    with contextlib.suppress(OSError):
        write_json(folder / SIMILARITY_FILE, table)


def read_similarity(folder: Path) -> dict[str, Any] | None:
    """The table ``measure_similarity`` wrote into ``folder`` (None: none, or not of that shape)."""
    table = read_json(folder / SIMILARITY_FILE)
    keys = ("targets", "stored", "scores")
    if not isinstance(table, dict) or not all(isinstance(table.get(k), list) for k in keys):
        return None
    return table
