"""What a run's files must hold, checked without reading them (the store reads them):
``check_curve`` (a curve's rows on their own), ``run_problem`` (a curve against the config of its
run: budget, stop rule, env steps, key), ``column_problems`` (the runs of one arm against each
other) and ``config_digest`` (the hash part of a run key, ``modbench.experiments.matrix.RunSpec.key``).
Here, below the learner and the store, so that a checkpoint (``modbench.learn.checkpoint``) and a
finished run (``modbench.experiments.store``) are checked by one set of rules.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Mapping
from typing import Any, TypeVar

from modbench.core.budget import Budget
from modbench.core.errors import ModbenchError

K = TypeVar("K")  # what names a run (its folder name, its path)

STOP_RULE = "stop_at_success"  # the budget key of the stop rule (``modbench.core.budget.Budget``)
#: The fields of a run's config.json that its key hashes (``modbench.experiments.matrix.RunSpec.key``)
KEY_FIELDS = ("scenario", "arm", "agent", "task", "seed", "budget", "settings", "files", "plugins")


def stopped_early(budget: Budget, rows: list[dict[str, Any]]) -> bool:
    """Whether ``budget``'s stop rule ended a run before its last epoch (``rows``: its curve)."""
    return budget.stop_at_success is not None and rows[-1]["epoch"] < budget.epochs


def config_digest(config: dict[str, Any]) -> str:
    """The hash part of a run key: sha256 of the config's ``KEY_FIELDS``, its first 10 hex digits."""
    keyed = {k: config[k] for k in KEY_FIELDS if k in config}
    return hashlib.sha256(json.dumps(keyed, sort_keys=True).encode()).hexdigest()[:10]


#: Columns every curve has (``EvalPoint.row``); rates are ``success_rate`` and ``success/`` / ``behind/``.
CURVE_COLUMNS = ("epoch", "env_steps", "updates", "wall_s", "success_rate", "mean_return")


def check_curve(rows: list[dict[str, Any]]) -> str | None:
    """What is wrong with a curve read from ``curve.csv`` (None: sound): a short or long row, a
    missing column, a value that is not a finite number, a rate outside [0, 1], epochs that do not
    count 0, 1, 2, ... or env steps that go down."""
    if not rows:
        return "curve.csv has no rows"
    missing = [c for c in CURVE_COLUMNS if c not in rows[0]]
    if missing:
        return f"curve.csv lacks the column(s) {missing}"
    for i, row in enumerate(rows):
        if None in row or any(v is None for v in row.values()):
            return f"curve.csv row {i + 1} has a different number of fields than its header"
        for column, value in row.items():
            if not isinstance(value, float) or not math.isfinite(value):
                return f"curve.csv row {i + 1}: {column} = {value!r} is not a finite number"
            rate = column == "success_rate" or column.startswith(("success/", "behind/"))
            if rate and not 0.0 <= value <= 1.0:
                return f"curve.csv row {i + 1}: {column} = {value} is not a rate in [0, 1]"
        if row["epoch"] != i:
            return f"curve.csv row {i + 1}: epoch {row['epoch']:g}, expected {i}"
        if i and row["env_steps"] < rows[i - 1]["env_steps"]:
            return f"curve.csv row {i + 1}: env_steps go down"
    return None


#: A folder named like a run key (``RunSpec.key``: ``scenario.arm.seedS.<10 hex digits>``);
#: other names (``modbench train --out`` folders) have no key to check.
RUN_KEY = re.compile(r".+\.seed\d+\.[0-9a-f]{10}", re.DOTALL)


def run_problem(
    rows: list[dict[str, Any]], config: dict[str, Any], name: str | None = None, finished: bool = True
) -> str | None:
    """What makes a curve (sound by ``check_curve``) not the curve of the run ``config`` describes
    (None: nothing). ``finished``: the curve of a finished run, else one so far (a checkpoint's).

    - its epochs: no curve goes past its budget's epochs; a finished run ends at its budget's last
      epoch, or before it only where its stop rule (``stop_at_success`` over ``stop_window``
      evaluations) was met at its last epoch;
    - its env steps: epoch ``e`` took ``e * cycles * episodes per cycle`` episodes, each at least
      one step and, for a task registered here, at most its ``max_episode_steps``;
    - its key: a folder ``name`` that looks like a run key (``RUN_KEY``) must be the key its
      config's ``KEY_FIELDS`` hash to (``config_digest``).

    Its module columns are checked against the other runs of its arm (``column_problems``)."""
    try:
        budget = Budget.from_record(config.get("budget"), "config.json: budget")
    except ModbenchError as error:
        return str(error)
    epochs, level, window = budget.epochs, budget.stop_at_success, budget.stop_window
    last = int(rows[-1]["epoch"])
    if last > epochs:
        return f"curve.csv goes on to epoch {last}, past its budget's {epochs} epochs"
    if finished and last < epochs:
        if level is None:
            return f"curve.csv ends at epoch {last} of its budget's {epochs} with no stop rule: cut short"
        if not budget.stop_rule_met([(row["epoch"], row["success_rate"]) for row in rows]):
            return (
                f"curve.csv ends at epoch {last} of its budget's {epochs}, but its stop rule "
                f"({STOP_RULE} = {level:g} over {window} evaluation(s)) was not met there: cut short"
            )
    episodes = budget.cycles * budget.episodes_per_cycle
    longest = _episode_steps(config.get("task"))
    for i, row in enumerate(rows):
        least = int(row["epoch"]) * episodes
        most = least * longest if longest is not None else math.inf
        if not least <= row["env_steps"] <= most:
            bound = f"[{least}, {most}]" if longest is not None else f"at least {least}"
            return (
                f"curve.csv row {i + 1}: env_steps = {row['env_steps']:g} at epoch {int(row['epoch'])}, "
                f"not the {bound} its budget gives ({episodes} episodes an epoch"
                + (f" of at most {longest} steps)" if longest is not None else ")")
            )
    if name is not None and RUN_KEY.fullmatch(name):
        expected = f"{config.get('scenario')}.{config.get('arm')}.seed{config.get('seed')}."
        expected += config_digest(config)
        if name != expected:
            return f"its folder is the run key {name}, but its config.json hashes to the key {expected}"
    return None


def _episode_steps(task: Any) -> int | None:
    """The most steps an episode of ``task`` takes, if the task is registered in this process."""
    from modbench.core.registry import task_spec

    try:
        return int(task_spec(str(task)).max_episode_steps)
    except ModbenchError:
        return None


def column_problems(curves: Mapping[K, list[dict[str, Any]]]) -> dict[K, str]:
    """The finished runs of one arm of one scenario (name -> curve rows) whose curve lacks a
    ``success/<module>`` column that another of them has, with what it lacks: every run of an arm
    evaluates the same modules, and a run without some would silently drop the arm's per-module
    metrics. (Where every run lacks the same column, nothing here can tell.)"""
    columns = {name: {c for c in rows[0] if c.startswith("success/")} for name, rows in curves.items()}
    every = set().union(*columns.values())
    return {
        name: f"curve.csv lacks the column(s) {sorted(every - own)} that the other runs of its arm have"
        for name, own in columns.items()
        if every - own
    }
