"""Run directories: resolved config, provenance, per-epoch curve, written atomically.

Every file is written to a temporary name in the same directory, then renamed, so a reader never
sees half a file and an interrupted write leaves the previous version intact.

A results folder has one writer at a time: ``locked_results(folder)`` holds an exclusive lock on
``folder/.lock`` (``fcntl.flock``: the system releases it when the holder dies, however it dies)
and records the holder's command, PID, host and start time in the file, for the message that
refuses a second writer. A lock file left by a process that is gone is taken over with a warning.
"""

from __future__ import annotations

import contextlib
import csv
import datetime
import errno
import fcntl
import io
import json
import logging
import os
import shutil
import socket
import stat
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from modbench.core.errors import ModbenchError
from modbench.core.files import atomic_write_text, read_regular_text, write_json
from modbench.core.records import (  # what a run's files must hold; here for the store's readers
    check_curve,
    column_problems,
    config_digest,
    run_problem,
    stopped_early,
)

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
            finished_curve(run_dir)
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


def finished_curve(run_dir: Path) -> list[dict[str, float]]:
    """The curve of a finished run; ``CorruptRunError`` if DONE is there but the files are not
    sound (``read_finished_run``)."""
    return read_finished_run(run_dir)[1]


def read_finished_run(run_dir: Path) -> tuple[dict[str, Any], list[dict[str, float]]]:
    """The config and the curve of a finished run; ``CorruptRunError`` if DONE is there but the
    files are not sound: a file that is not a regular file (a FIFO is refused, never opened), an
    unreadable or malformed curve (``check_curve``), a config, run info or provenance that is not
    a JSON object, or a curve that does not match its config (``run_problem``: cut short, longer
    than its budget, env steps its budget cannot give, or a folder named as a run key that its
    config does not hash to)."""
    try:
        rows = _parse_curve(run_dir)
        config = json.loads(read_regular_text(run_dir / CONFIG_FILE))
        others = [json.loads(read_regular_text(p)) for p in (run_dir / RUN_INFO_FILE,
                  run_dir / PROVENANCE_FILE) if p.exists()]  # fmt: skip
    except (OSError, ValueError, csv.Error, RecursionError) as error:
        raise CorruptRunError(f"{run_dir}: unreadable run files ({error})") from None
    problem = check_curve(rows)
    if problem is None and not all(isinstance(d, dict) for d in (config, *others)):
        problem = "config.json, run_info.json or provenance.json is not a JSON object"
    if problem is None and not isinstance(config.get("budget"), dict):
        problem = "config.json has no budget table"
    if problem is None:
        problem = run_problem(rows, config, run_dir.name)
    if problem is not None:
        raise CorruptRunError(f"{run_dir}: {problem}")
    return config, rows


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
            config, rows = read_finished_run(candidate)
        except CorruptRunError:
            continue
        raised = {**config, "budget": {**config["budget"], "epochs": cap}}
        if (
            stopped_early(config, rows)
            and config["budget"]["epochs"] < cap
            and prefix + config_digest(raised) == key
        ):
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
    A finished run whose files are corrupted (``read_finished_run``: unreadable, not regular files,
    malformed, or not matching its config; ``column_problems``: without module columns the other
    runs of its arm have) is left out with a warning; ``frame.attrs["skipped"]`` maps the folder
    name of each run left out to why (empty: none)."""
    import pandas as pd

    from modbench.experiments.builtins import load_builtin_tasks

    problem = results_folder_problem(root)
    if problem is not None:
        raise ModbenchError(problem)
    load_builtin_tasks()  # the runs' env steps are checked against their task's episode length
    found: dict[str, tuple[dict[str, Any], list[dict[str, float]]]] = {}
    skipped: dict[str, str] = {}
    for done in sorted(root.glob(f"*/{DONE_FILE}")):
        try:
            found[done.parent.name] = read_finished_run(done.parent)
        except CorruptRunError as error:
            skipped[done.parent.name] = str(error)
    arms: dict[tuple[Any, Any], dict[str, list[dict[str, float]]]] = {}
    for name, (config, rows) in found.items():
        arms.setdefault((config.get("scenario"), config.get("arm")), {})[name] = rows
    for curves in arms.values():
        for name, problem in column_problems(curves).items():
            skipped[name] = f"{root / name}: {problem}"
    for reason in skipped.values():
        log.warning("%s; left out of the results", reason)
    frames = []
    for name, (config, rows) in found.items():
        if name in skipped:
            continue
        run_dir = root / name
        frame = pd.DataFrame(rows)
        for key in ("scenario", "arm", "agent", "task", "seed"):
            frame.insert(0, key, config.get(key))
        frame.insert(0, "run", run_dir.name)
        frames.append(frame)
    result = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    result.attrs["skipped"] = skipped
    return result


# --- one writer per results folder ----------------------------------------------------------------

LOCK_FILE = ".lock"  # at the root of a results folder, while a process writes it
_UNSUPPORTED = {errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL}


def _command_name() -> str:
    """What this process is, for a lock's message: ``modbench run``, ``modbench regress``, ..."""
    script = Path(sys.argv[0]) if sys.argv and sys.argv[0] else Path("python")
    program = script.parent.name if script.name == "__main__.py" else script.name  # python -m NAME
    if program == "modbench":
        words = [a for a in sys.argv[1:] if not a.startswith("-")]
        return f"modbench {words[0]}" if words else "modbench"
    return "python" if program in ("-c", "-m", "-", "") else program


def _holder(record: dict[str, Any] | None) -> str:
    if not record:
        return "another process (it is writing its name into the lock file)"
    return (
        f"{record.get('command', 'a modbench process')} (pid {record.get('pid', '?')} on host "
        f"{record.get('host', '?')}, since {record.get('since', '?')})"
    )


def _read_record(fd: int) -> dict[str, Any] | None:
    try:
        text = os.pread(fd, 65536, 0).decode("utf-8")
        record = json.loads(text) if text.strip() else None
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def _alive_here(record: dict[str, Any] | None) -> bool:
    """Whether the holder a lock file names is a process alive on this host (a lock from another
    host counts as alive: its PID cannot be checked from here)."""
    if not record:
        return False
    if record.get("host") != socket.gethostname():
        return True
    try:
        pid = int(record["pid"])
    except (KeyError, TypeError, ValueError):
        return False
    return process_running(pid)


def process_running(pid: int) -> bool:
    """Whether a process with this PID runs on this machine (one of another user's counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _same_file(fd: int, path: Path) -> bool:
    try:
        opened, named = os.fstat(fd), os.stat(path)
    except FileNotFoundError:
        return False
    return (opened.st_dev, opened.st_ino) == (named.st_dev, named.st_ino)


def _acquire(folder: Path, path: Path) -> int:
    """Open and lock ``path``, write this process's record into it and return the descriptor."""
    for _ in range(10):  # a holder that releases unlinks the file: lock the one the name points to
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                supported = True
            except BlockingIOError:
                record = _read_record(fd)
                for _ in range(20):  # the holder may not have written its record yet
                    if record:
                        break
                    time.sleep(0.05)
                    record = _read_record(fd)
                raise ModbenchError(
                    f"{folder} is in use by {_holder(record)}; wait for it or stop it"
                ) from None
            except OSError as error:
                if error.errno not in _UNSUPPORTED:
                    raise
                supported = False  # no flock on this file system: the record is all there is
            if supported and not _same_file(fd, path):
                os.close(fd)
                continue
            previous = _read_record(fd)
            if not supported and _alive_here(previous):
                raise ModbenchError(f"{folder} is in use by {_holder(previous)}; wait for it or stop it")
            if previous:
                log.warning(
                    "%s: taking over the stale lock of %s: that process is gone", folder, _holder(previous)
                )
            record = {
                "command": _command_name(),
                "pid": os.getpid(),
                "host": socket.gethostname(),
                "since": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
            }
            try:
                os.ftruncate(fd, 0)
                os.pwrite(fd, (json.dumps(record) + "\n").encode("utf-8"), 0)
                os.fsync(fd)
            except OSError as error:  # a full disk: leave no empty lock file behind
                if _same_file(fd, path):  # ours (locked, or nobody's): nobody else reads it meanwhile
                    with contextlib.suppress(OSError):
                        path.unlink()
                if error.errno in (errno.ENOSPC, errno.EDQUOT):
                    raise ModbenchError(
                        f"cannot lock {folder}: no space left on device to write {path.name}"
                    ) from None
                raise
            return fd
        except BaseException:
            with contextlib.suppress(OSError):
                os.close(fd)
            raise
    raise ModbenchError(f"{folder}: could not take the lock {path}: it keeps being replaced")


@contextlib.contextmanager
def locked_results(folder: Path) -> Iterator[Path]:
    """Hold the exclusive lock of the results folder ``folder`` (created if missing) for the
    block; yields the lock file's path.

    Refused with ``ModbenchError`` (``FOLDER is in use by modbench run (pid P on host H, since
    T); wait for it or stop it``) while another holder, in this process or another, has it. The
    lock is released (the file removed) when the block ends, however it ends, and by the system
    when the process dies; a lock file whose holder is gone is taken over with a warning. On a
    file system without ``flock`` the recorded PID decides: alive on this host, refused."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_FILE
    fd = _acquire(folder, path)
    try:
        yield path
    finally:
        try:
            if _same_file(fd, path):  # still ours: remove it while the lock is held
                path.unlink(missing_ok=True)
        finally:
            os.close(fd)
