"""One writer per results folder: ``locked_results(folder)`` holds an exclusive lock on
``folder/.lock`` (``fcntl.flock``: the system releases it when the holder dies, however it dies)
and records the holder's command, PID, host and start time in the file, for the message that
refuses a second writer. A lock file left by a process that is gone is taken over with a warning.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import fcntl
import json
import logging
import os
import socket
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from modbench.core.errors import ModbenchError

log = logging.getLogger(__name__)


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
