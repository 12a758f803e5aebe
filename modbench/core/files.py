"""Files written atomically (a temporary name in the same folder, then a rename: a reader never
sees half a file, and an interrupted write leaves the previous version), files read only when
they are regular files (``read_regular``: a FIFO, a device or a folder is refused, never opened
to wait on), and JSON read back. A write that finds the disk full raises ``ModbenchError``
naming the file (``disk_full``)."""

from __future__ import annotations

import errno
import json
import os
import stat
import tempfile
from pathlib import Path
from typing import Any

from modbench.core.errors import ModbenchError


def disk_full(path: Path | str) -> ModbenchError:
    """The one-line error of a write to ``path`` that found the disk full (ENOSPC or EDQUOT)."""
    return ModbenchError(f"cannot write {path}: no space left on device")


def _is_disk_full(error: OSError) -> bool:
    return error.errno in (errno.ENOSPC, errno.EDQUOT)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically; a full disk is ``ModbenchError`` naming ``path``
    ("cannot write PATH: no space left on device"), and leaves the previous version."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as error:
        if _is_disk_full(error):
            raise disk_full(path) from None
        raise
    try:
        os.fchmod(fd, 0o644)  # mkstemp makes files private; results are meant to be shared
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException as error:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(error, OSError) and _is_disk_full(error):
            raise disk_full(path) from None
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (``atomic_write_bytes``)."""
    atomic_write_bytes(path, text.encode("utf-8"))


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
