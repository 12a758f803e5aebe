"""Files written atomically (a temporary name in the same folder, then a rename: a reader never
sees half a file, and an interrupted write leaves the previous version), files read only when
they are regular files (``read_regular``: a FIFO, a device or a folder is refused, never opened
to wait on), and JSON read back."""

from __future__ import annotations

import errno
import json
import os
import stat
import tempfile
from pathlib import Path
from typing import Any


def atomic_write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o644)  # mkstemp makes files private; results are meant to be shared
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, data: Any) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def _refuse_irregular(mode: int, path: Path) -> None:
    if not stat.S_ISREG(mode):
        raise OSError(errno.EINVAL, "not a regular file", str(path))


def read_regular(path: Path) -> bytes:
    """The content of the regular file ``path``. Anything else (a FIFO, whose opening waits for a
    writer; a device; a folder) is refused before it is opened, with an ``OSError`` whose
    ``strerror`` is "not a regular file"; it is opened without blocking, so that a FIFO put in its
    place meanwhile is refused too, not waited on."""
    _refuse_irregular(os.stat(path).st_mode, path)
    with open(os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC), "rb") as handle:
        _refuse_irregular(os.fstat(handle.fileno()).st_mode, path)
        return handle.read()


def read_regular_text(path: Path) -> str:
    """The UTF-8 text of the regular file ``path`` (``read_regular``); ``UnicodeDecodeError`` if not UTF-8."""
    return read_regular(path).decode("utf-8")


def read_json(path: Path) -> Any:
    """The JSON in ``path``, or None if it is missing, unreadable, not a regular file or nested
    too deeply for the parser."""
    try:
        return json.loads(read_regular_text(path))
    except (OSError, ValueError, RecursionError):
        return None
