"""Run directories: the one writer and the one reader of a run's files.

``write_finished_run`` writes config, provenance, curve and run info, DONE last; every file goes to
a temporary name in the same directory, then is renamed, so a reader never sees half a file and an
interrupted write leaves the previous version intact. ``read_run`` reads a finished run back,
checked, as one ``RunRecord``; ``read_runs`` every finished run of a folder, ``load_results`` the
same as one pandas table.

A results folder has one writer at a time (``modbench.experiments.lock``).
"""

from __future__ import annotations

import csv
import errno
import io
import json
import logging
import os
import shutil
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from modbench.core.budget import Budget
from modbench.core.errors import ModbenchError
from modbench.core.files import atomic_write_text, read_json, read_regular, read_regular_text, write_json
from modbench.core.records import (  # what a run's files must hold; here for the store's readers
    check_curve,
    column_problems,
    config_digest,
    run_problem,
    stopped_early,
)

if TYPE_CHECKING:
    from modbench.core.spec import TaskSpec

log = logging.getLogger(__name__)

CONFIG_FILE = "config.json"
PROVENANCE_FILE = "provenance.json"
CURVE_FILE = "curve.csv"


def rows_csv(rows: list[dict[str, Any]]) -> str:
    columns = list(rows[0]) if rows else []
    for row in rows:
        columns += [c for c in row if c not in columns]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def read_curve(run_dir: Path) -> list[dict[str, float]]:
    """The rows of ``curve.csv`` as numbers; ``ValueError`` naming the problem if it is malformed."""
    rows = _parse_curve(run_dir)
    problem = check_curve(rows)
    if problem is not None:
        raise ValueError(f"{run_dir}: {problem}")
    return rows


# --- the results store of a matrix: one directory per run, DONE written last ---------------------

DONE_FILE = "DONE"
ERROR_FILE = "error.txt"
LOG_FILE = "log.txt"
RUN_INFO_FILE = "run_info.json"
POLICY_FILE = (
    "policy.safetensors"  # the run's final policy (modbench.learn.policies), where the agent keeps one
)
MATRIX_FILE = "matrix.json"  # at the root of a results folder: the runs it was meant to hold
CORRUPT_DIR = ".corrupt"  # corrupted runs and checkpoints, moved aside by the runner


class CorruptRunError(Exception):
    """A run directory claims to be done but its files cannot be read."""


def write_finished_run(
    run_dir: Path,
    config: dict[str, Any],
    provenance: dict[str, Any],
    rows: list[dict[str, Any]],
    run_info: dict[str, Any],
    log: str = "",
    policy: Path | None = None,
) -> None:
    """Write a finished run: config, provenance, curve, run info, log and (copied from ``policy``,
    where that file exists) its final policy, then DONE last."""
    (run_dir / DONE_FILE).unlink(missing_ok=True)
    (run_dir / ERROR_FILE).unlink(missing_ok=True)
    (run_dir / POLICY_FILE).unlink(missing_ok=True)
    write_json(run_dir / CONFIG_FILE, config)
    write_json(run_dir / PROVENANCE_FILE, provenance)
    atomic_write_text(run_dir / CURVE_FILE, rows_csv(rows))
    if run_info:
        write_json(run_dir / RUN_INFO_FILE, run_info)
    atomic_write_text(run_dir / LOG_FILE, log)
    if policy is not None and policy.is_file():
        partial = run_dir / f".{POLICY_FILE}.partial"
        shutil.copyfile(policy, partial)
        partial.replace(run_dir / POLICY_FILE)
    atomic_write_text(run_dir / DONE_FILE, "done\n")


def write_failed_run(run_dir: Path, config: dict[str, Any], error: str, log: str = "") -> bool:
    """Record a failed run (config, log, ``error.txt``; no DONE) and return True, unless the run
    is finished (DONE there and its files sound): a finished run is never turned into a failed
    one, it is left untouched and False is returned. A corrupted finished run is recorded failed."""
    if is_finished(run_dir):
        try:
            read_run(run_dir)
        except CorruptRunError:
            pass
        else:
            logging.getLogger(__name__).warning(  # "log" is the run's log here
                "%s: finished already; not recording the failure of another attempt (%s)",
                run_dir,
                error.splitlines()[0] if error else "no message",
            )
            return False
    (run_dir / DONE_FILE).unlink(missing_ok=True)
    write_json(run_dir / CONFIG_FILE, config)
    atomic_write_text(run_dir / LOG_FILE, log)
    atomic_write_text(run_dir / ERROR_FILE, error)
    return True


def _parse_curve(run_dir: Path) -> list[dict[str, Any]]:
    rows = list(csv.DictReader(io.StringIO(read_regular_text(run_dir / CURVE_FILE), newline="")))
    parsed: list[dict[str, Any]] = []
    for row in rows:
        out: dict[str, Any] = {}
        for key, value in row.items():
            try:
                out[key] = float(value) if isinstance(value, str) else value
            except ValueError:
                out[key] = value
        parsed.append(out)
    return parsed


def is_results_folder(path: Path) -> bool:
    """A folder ``modbench run`` wrote: it holds a ``matrix.json`` or at least one finished run."""
    return (path / MATRIX_FILE).is_file() or any(path.glob(f"*/{DONE_FILE}"))


@dataclass(frozen=True)
class RunRecord:
    """A finished run as its folder holds it, read and checked once (``read_run``): the one form in
    which the report, the replay, the fidelity summary, the filmstrips and ``load_results`` see a
    run. ``config`` is config.json as written (its ``KEY_FIELDS`` make the run key), ``budget`` its
    budget typed, ``rows`` the curve (one row an evaluation, epoch 0 first), ``run_info`` what
    training decided on its own ({}: nothing recorded), ``provenance`` the versions it ran with."""

    run_dir: Path
    config: dict[str, Any]
    budget: Budget
    rows: list[dict[str, float]]
    run_info: dict[str, Any]
    provenance: dict[str, Any]

    @property
    def key(self) -> str:
        return self.run_dir.name

    @property
    def scenario(self) -> str:
        return str(self.config.get("scenario") or "-")

    @property
    def arm(self) -> str:
        return str(self.config.get("arm") or self.agent)

    @property
    def agent(self) -> str:
        return str(self.config.get("agent", "?"))

    @property
    def task(self) -> str:
        return str(self.config.get("task", "?"))

    @property
    def seed(self) -> int:
        seed = self.config.get("seed", 0)
        return seed if type(seed) is int else 0

    @property
    def decomposition(self) -> str:
        """The decomposition its modules came from, as training recorded it (its run info, else its
        resolved settings; "": the task's default, for a run that records none)."""
        resolved = self.config.get("resolved_settings") or {}
        return str(self.run_info.get("decomposition") or resolved.get("decomposition") or "")

    def task_spec(self) -> TaskSpec:
        """Its task as it was decomposed (``decomposition``; the task's registered one where it
        records none), as the task is registered in this process; ``ModbenchError`` if it is not,
        or if the decomposition cannot be found."""
        from modbench.core.decompose import decomposed
        from modbench.core.registry import task_spec

        return decomposed(task_spec(self.task), self.decomposition or None)

    @property
    def pretraining_steps(self) -> int:
        """Env steps spent on source tasks before the target (0: none)."""
        return int((self.run_info.get("pretraining") or {}).get("env_steps_total", 0))

    @property
    def stopped_early(self) -> bool:
        """Whether its budget's stop rule ended it before the budget's last epoch."""
        return stopped_early(self.budget, self.rows)


def read_run(run_dir: Path) -> RunRecord:
    """The finished run in ``run_dir``; ``CorruptRunError`` if DONE is there but the files are not
    sound: a file that is not a regular file (a FIFO is refused, never opened), an unreadable or
    malformed curve (``check_curve``), a config, run info or provenance that is not a JSON object,
    a budget that is not one, or a curve that does not match its config (``run_problem``: cut
    short, longer than its budget, env steps its budget cannot give, or a folder named as a run
    key that its config does not hash to)."""
    try:
        rows = _parse_curve(run_dir)
        config = json.loads(read_regular_text(run_dir / CONFIG_FILE))
        info, provenance = (json.loads(read_regular_text(p)) if p.exists() else {}
                            for p in (run_dir / RUN_INFO_FILE, run_dir / PROVENANCE_FILE))  # fmt: skip
    except (OSError, ValueError, csv.Error, RecursionError) as error:
        raise CorruptRunError(f"{run_dir}: unreadable run files ({error})") from None
    problem = check_curve(rows)
    if problem is None and not all(isinstance(d, dict) for d in (config, info, provenance)):
        problem = "config.json, run_info.json or provenance.json is not a JSON object"
    if problem is None:
        problem = run_problem(rows, config, run_dir.name)
    if problem is not None:
        raise CorruptRunError(f"{run_dir}: {problem}")
    return RunRecord(run_dir, config, Budget.from_record(config["budget"]), rows, info, provenance)


def recorded_config(run_dir: Path) -> Any:
    """The config.json of a run that is not finished (a failed or interrupted one), as written
    (None: missing or unreadable); a finished run is read with ``read_run``."""
    return read_json(run_dir / CONFIG_FILE)


def failure_of(run_dir: Path) -> str | None:
    """The first line of a failed run's ``error.txt`` (None: the run has not failed)."""
    if not (run_dir / ERROR_FILE).exists():
        return None
    try:
        text = read_regular(run_dir / ERROR_FILE).decode("utf-8", errors="replace")
    except OSError as error:  # a FIFO or a folder is refused, never opened
        return f"its {ERROR_FILE} cannot be read ({error})"
    lines = text.strip().splitlines()
    return lines[0] if lines else "no message"


def read_runs(root: Path) -> tuple[dict[str, RunRecord], dict[str, str]]:
    """Every finished run directly under ``root`` (folder name -> record), and those left out
    (folder name -> why): corrupted (``read_run``), or without module columns the other runs of
    its arm have (``column_problems``)."""
    found: dict[str, RunRecord] = {}
    skipped: dict[str, str] = {}
    for done in sorted(root.glob(f"*/{DONE_FILE}")):
        try:
            found[done.parent.name] = read_run(done.parent)
        except CorruptRunError as error:
            skipped[done.parent.name] = str(error)
    for name, problem in arm_column_problems(list(found.values())).items():
        skipped[name.name] = f"{name}: {problem}"
        del found[name.name]
    return found, skipped


def arm_column_problems(records: list[RunRecord]) -> dict[Path, str]:
    """``column_problems`` over the runs of each scenario's arm among ``records`` (folder -> what
    its curve lacks)."""
    arms: dict[tuple[str, str], dict[Path, list[dict[str, float]]]] = {}
    for record in records:
        arms.setdefault((record.scenario, record.arm), {})[record.run_dir] = record.rows
    return {path: problem for curves in arms.values() for path, problem in column_problems(curves).items()}


def move_aside(path: Path, results: Path) -> Path:
    """Move a corrupted run folder or checkpoint out of the way, into ``results/.corrupt/``, never
    deleting it (someone may want to look at it); returns where it went."""
    aside = results / CORRUPT_DIR
    aside.mkdir(parents=True, exist_ok=True)
    n = 1
    while (target := aside / f"{path.name}.{n}").exists():
        n += 1
    path.rename(target)
    return target


def is_finished(run_dir: Path) -> bool:
    return (run_dir / DONE_FILE).exists()


def stand_in(results: Path, key: str, cap: int) -> Path | None:
    """A finished run in ``results`` that stands for the run ``key`` (epoch cap ``cap``) when that
    run has no finished folder of its own: one whose config is the same but for a lower cap (its
    key with ``cap`` put in is ``key``), and which the stop rule ended before that lower cap.
    Training never reads the cap (it only ends the loop), so the run would have stopped at the
    same epoch with the same curve: raising a cap leaves the runs that stopped before it valid.
    None: no such run."""
    prefix = key.rsplit(".", 1)[0] + "."  # scenario.arm.seedS.
    for candidate in sorted(results.glob(f"{prefix}*")):
        if candidate.name == key or not is_finished(candidate):
            continue
        try:
            record = read_run(candidate)
        except CorruptRunError:
            continue
        raised = {**record.config, "budget": {**record.config["budget"], "epochs": cap}}
        if record.stopped_early and record.budget.epochs < cap and prefix + config_digest(raised) == key:
            return candidate
    return None


def results_folder_problem(root: Path) -> str | None:
    """Why ``root`` is not a folder to read runs from (None: it is one): missing, a file, a loop
    of symbolic links, unreadable."""
    try:
        mode = os.stat(root).st_mode
    except FileNotFoundError:
        return f"{root}: no such results folder"
    except OSError as error:
        if error.errno == errno.ELOOP:
            return f"{root}: a loop of symbolic links, not a results folder"
        return f"{root}: cannot be read ({error.strerror or error})"
    if not stat.S_ISDIR(mode):
        return f"{root}: not a folder (a results folder holds one folder per run)"
    return None


def load_results(root: Path) -> Any:
    """Every finished run under ``root`` as one long pandas DataFrame (one row per run and epoch).

    ``ModbenchError`` (one line) if ``root`` is missing, not a folder or a loop of symbolic links.
    A finished run whose files are corrupted (``read_run``: unreadable, not regular files,
    malformed, or not matching its config; ``column_problems``: without module columns the other
    runs of its arm have) is left out with a warning; ``frame.attrs["skipped"]`` maps the folder
    name of each run left out to why (empty: none)."""
    import pandas as pd

    from modbench.experiments.builtins import load_builtin_tasks

    problem = results_folder_problem(root)
    if problem is not None:
        raise ModbenchError(problem)
    load_builtin_tasks()  # the runs' env steps are checked against their task's episode length
    found, skipped = read_runs(root)
    for reason in skipped.values():
        log.warning("%s; left out of the results", reason)
    frames = []
    for record in found.values():
        frame = pd.DataFrame(record.rows)
        for key in ("scenario", "arm", "agent", "task", "seed"):
            frame.insert(0, key, record.config.get(key))
        frame.insert(0, "run", record.key)
        frames.append(frame)
    result = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    result.attrs["skipped"] = skipped
    return result
