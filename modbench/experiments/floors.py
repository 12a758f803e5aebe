"""The trivial floor of a task: how often it is already solved before the robot acts.

Some resets put the object at (or the gripper on) its goal: Fetch Push and Pick-and-Place sample
the goal near the object now and then, so a policy that does nothing scores that fraction.
``trivial_floor`` measures it from seeded resets; task success is then shown above the floor with
``modbench.analysis.metrics.floor_adjusted``. Measuring costs one reset per sample (a few ms for
Gymnasium-Robotics and the toy tasks, about 1.3 s for robosuite), so the number of resets depends
on the simulator (``RESETS_BY_SIMULATOR``) and is recorded with the value.

The runner measures the floors of a matrix's target tasks once, while it holds the results
folder's lock and before it trains (``measure_floors``), and keeps them in the folder's
``floors.json``, keyed by task id, resets and seed. The report only reads them
(``recorded_floors``): it starts no simulator, and a folder without a measurement says how to get
one.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from modbench.core.files import read_json, write_json

FLOORS_FILE = "floors.json"
DEFAULT_RESETS = 1000
RESETS_BY_SIMULATOR = {"gymnasium-robotics": 1000, "toy": 1000, "metaworld": 200, "robosuite": 50}
SEED = 0


def trivial_floor(task_id: str, resets: int = DEFAULT_RESETS, seed: int = SEED) -> float:
    """The fraction of ``resets`` resets of ``task_id`` whose ``info["is_success"]`` is already true.

    The first reset is seeded with ``seed``, the others continue its random stream, so the value
    is reproducible for a given ``(task_id, resets, seed)``.
    """
    from modbench.core.registry import make_task
    from modbench.experiments.builtins import load_builtin_tasks

    if resets < 1:
        raise ValueError(f"resets must be >= 1, got {resets}")
    load_builtin_tasks()
    env = make_task(task_id)
    try:
        solved = 0
        for i in range(resets):
            _, info = env.reset(seed=seed if i == 0 else None)
            solved += bool(info["is_success"])
    finally:
        env.close()
    return solved / resets


def default_resets(task_id: str) -> int:
    """The number of resets ``measure_floors`` measures ``task_id`` with: its simulator's default."""
    from modbench.core.registry import task_spec
    from modbench.experiments.builtins import load_builtin_tasks

    load_builtin_tasks()
    return RESETS_BY_SIMULATOR.get(task_spec(task_id).simulator, DEFAULT_RESETS)


@dataclass(frozen=True)
class Floor:
    """A measured floor, or why it could not be measured (``floor`` None, ``error`` the reason)."""

    task: str
    floor: float | None
    resets: int
    seed: int
    seconds: float = 0.0
    error: str = ""

    @property
    def key(self) -> str:
        return floor_key(self.task, self.resets, self.seed)


def floor_key(task_id: str, resets: int, seed: int) -> str:
    """The key of a measurement in ``floors.json``."""
    return f"{task_id}|resets={resets}|seed={seed}"


def read_floors(folder: Path) -> dict[str, Floor]:
    """The floors recorded in ``folder/floors.json`` by key (none if it is missing or unreadable)."""
    data = read_json(folder / FLOORS_FILE)
    if not isinstance(data, dict):
        return {}
    out = {}
    for key, record in data.items():
        try:
            out[key] = Floor(**record)
        except TypeError:
            continue  # an entry this version does not know: measured again
    return out


def recorded_floors(task_ids: list[str], folder: Path, seed: int = SEED) -> dict[str, Floor]:
    """The floor of each task id as ``folder/floors.json`` records it (at ``seed``, whatever the
    resets); one not recorded is a ``Floor`` with ``floor`` None and how to measure it."""
    known = {(f.task, f.seed): f for f in read_floors(folder).values() if f.floor is not None}
    return {
        task_id: known.get((task_id, seed))
        or Floor(task_id, None, 0, seed, error=f"not measured in {folder} (modbench run measures it)")
        for task_id in dict.fromkeys(task_ids)
    }


def measure_floors(task_ids: list[str], folder: Path, seed: int = SEED) -> dict[str, Floor]:
    """The floor of each task id, from ``folder/floors.json`` or measured (and added to it).

    Each task is measured with ``default_resets`` resets. A task that cannot be made (its
    simulator is not installed) gets a ``Floor`` with ``floor`` None and the reason, not cached.
    If the folder cannot be written, the measurements are returned all the same.
    """
    known = read_floors(folder)
    out: dict[str, Floor] = {}
    measured = False
    for task_id in dict.fromkeys(task_ids):
        try:
            resets = default_resets(task_id)
        except Exception as error:  # noqa: BLE001 - an unknown task costs its floor, not the report
            out[task_id] = Floor(task_id, None, 0, seed, error=_reason(error))
            continue
        cached = known.get(floor_key(task_id, resets, seed))
        if cached is not None and cached.floor is not None:
            out[task_id] = cached
            continue
        start = time.perf_counter()
        try:
            value: float | None = trivial_floor(task_id, resets, seed)
            error_text = ""
        except Exception as error:  # noqa: BLE001 - a simulator that is not installed, for one
            value, error_text = None, _reason(error)
        floor = Floor(task_id, value, resets, seed, round(time.perf_counter() - start, 3), error_text)
        out[task_id] = floor
        if value is not None:
            known[floor.key] = floor
            measured = True
    if measured:
        with contextlib.suppress(OSError):  # a read-only results folder: measured again next time
            write_json(folder / FLOORS_FILE, {key: asdict(f) for key, f in sorted(known.items())})
    return out


def _reason(error: Exception) -> str:
    return f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}".rstrip(": ")
