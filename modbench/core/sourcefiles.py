"""Importing a user's own Python file by its path: a plugin (``modbench.experiments.plugins``) or a
file a decomposition names for its sub-goal and hand-over functions (``modbench.core.conditions``).

``import_source`` executes the given bytes (those the caller read and hashed) as a module of its
own name, registered in ``sys.modules`` (dataclasses and ``typing.get_type_hints`` look it up), and
turns whatever the file raises into one ``ModbenchError`` line: its type, the file's line that
raised it and its message.
"""

from __future__ import annotations

import importlib.util
import re
import sys
import traceback
from pathlib import Path
from types import ModuleType

from modbench.core.errors import ModbenchError


def module_name(prefix: str, digest: str, path: Path) -> str:
    """The module name a user's file is imported under: ``PREFIX_<sha256 prefix>_<stem>``."""
    stem = re.sub(r"\W", "_", path.stem)
    return f"{prefix}_{digest[:16]}_{stem}"


def import_source(path: Path, source: bytes, name: str, shown: str) -> ModuleType:
    """Execute ``source``, the content of ``path``, as the module ``name``; errors are one
    ``ModbenchError`` line starting with ``shown``."""
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None
    module = importlib.util.module_from_spec(spec)
    try:
        code = compile(source, str(path), "exec")
    except SyntaxError as error:
        raise ModbenchError(f"{shown}: SyntaxError at line {error.lineno}: {error.msg}") from None
    except ValueError as error:  # a null byte
        raise ModbenchError(f"{shown}: not Python source ({error})") from None
    sys.modules[name] = module
    try:
        exec(code, module.__dict__)  # noqa: S102 - the user's own file, the very bytes read
    except ModbenchError as error:
        sys.modules.pop(name, None)
        raise ModbenchError(f"{shown}: {error}") from None
    except Exception as error:  # noqa: BLE001 - whatever the file raised, as one line
        sys.modules.pop(name, None)
        raise ModbenchError(f"{shown}: {one_line(error, str(path))}") from None
    return module


def one_line(error: BaseException, filename: str | None) -> str:
    """``error`` as one line: its type, the line of ``filename`` that raised it (when known), its
    message."""
    frames = [f for f in traceback.extract_tb(error.__traceback__) if f.filename == filename]
    at = f" at line {frames[-1].lineno}" if frames else ""
    message = " ".join(str(error).split())
    kind = f"{type(error).__name__}{at} when imported"
    return f"{kind}: {message}" if message else kind
