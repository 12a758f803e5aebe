"""One typed check of values that come from users (matrix files, ``--set``, descriptors, references).

``checked(value, hint, where)`` returns ``value`` as the type ``hint`` names, or raises
``ModbenchError`` with one line naming ``where`` and what was expected. It is strict where
Python is lax: a bool is not an int, a string is not a bool; it accepts what people naturally
write for a number: an integral float where an integer is meant (``buffer_size = 1e6``), an int
where a float is meant. Numbers must be finite.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import types
import typing
from pathlib import Path
from typing import Any

from modbench.core.errors import ModbenchError
from modbench.core.files import read_regular_text

#: The largest seed (NumPy and torch take seeds below 2**63).
MAX_SEED = 2**63 - 1
#: A name that is used as one folder name (a module id, a matrix name, a run key): letters, digits,
#: '_', '.', '-', starting with a letter or digit, so never '.', '..', a hidden name or a path.
_PLAIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]*")
#: How deeply the values of a file read here may nest (a table in a list in a table ... is 3): far
#: more than any modbench file needs, far less than what would exhaust Python's stack later.
MAX_DEPTH = 32


def is_plain_name(name: Any) -> bool:
    """A name used as one folder name (``_PLAIN_NAME``, the whole string: no trailing newline)."""
    return isinstance(name, str) and _PLAIN_NAME.fullmatch(name) is not None


def refuse_duplicates(names: Any, where: str, what: str = "name") -> None:
    """``ModbenchError`` naming ``where`` and the ``what`` that ``names`` (a list) holds more than once."""
    repeated = sorted({repr(n) for n in names if list(names).count(n) > 1})
    if repeated:
        raise ModbenchError(
            f"{where}: {', '.join(repeated)} listed more than once (each {what} is given once)"
        )


def too_deep(value: Any, limit: int = MAX_DEPTH) -> str | None:
    """The key path (``settings.hidden[0]...``) at which ``value`` nests deeper than ``limit``
    tables and lists, or None; walked without recursion, so any depth is measured."""
    stack: list[tuple[Any, int, str]] = [(value, 0, "")]
    while stack:
        item, depth, path = stack.pop()
        if not isinstance(item, dict | list):
            continue
        if depth >= limit:
            shown = path if len(path) <= 60 else path[:60] + "..."
            return shown.lstrip(".") or "(top)"
        children = item.items() if isinstance(item, dict) else enumerate(item)
        for key, child in children:
            step = f".{key}" if isinstance(item, dict) else f"[{key}]"
            stack.append((child, depth + 1, path + step))
    return None


def read_toml(path: Path, what: str, error: type[ModbenchError] = ModbenchError) -> dict[str, Any]:
    """The table of the TOML file ``path`` (``what`` it holds, for the messages), or ``error`` in one
    line: a file that is missing or not a regular file (a FIFO is refused, not read), not UTF-8,
    not TOML, or nested deeper than ``MAX_DEPTH``."""
    try:
        data = tomllib.loads(read_regular_text(path))
    except OSError as problem:
        raise error(f"{path}: cannot read the {what} ({problem.strerror or problem})") from None
    except UnicodeDecodeError:
        raise error(f"{path}: cannot read the {what} (not UTF-8 text)") from None
    except tomllib.TOMLDecodeError as problem:
        raise error(f"{path}: not valid TOML ({problem})") from None
    except RecursionError:
        raise error(
            f"{path}: cannot read the {what} (nested too deeply; at most {MAX_DEPTH} levels)"
        ) from None
    deep = too_deep(data)
    if deep is not None:
        raise error(f"{path}: {deep}: nested more than {MAX_DEPTH} levels deep")
    return data


def refuse_unknown_keys(
    table: dict[str, Any], allowed: set[str], where: str, error: type[ModbenchError] = ModbenchError
) -> None:
    """Raise ``error`` naming ``where``, the keys of ``table`` not in ``allowed`` and the valid ones."""
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise error(f"{where}: unknown key(s) {unknown}; valid keys: {sorted(allowed)}")


def _describe(hint: Any) -> str:
    if hint is type(None):
        return "none"
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in typing.get_args(hint))
    if origin in (tuple, list):
        item = typing.get_args(hint)[0]
        plural = {int: "integers", float: "numbers", bool: "booleans", str: "strings"}
        return f"a list of {plural.get(item) or _describe(item)}"
    if origin is dict:
        key, value = typing.get_args(hint)
        return f"a table of {_describe(key)} -> {_describe(value)}"
    return {int: "an integer", float: "a number", bool: "true or false", str: "a string"}.get(hint, str(hint))


def checked(value: Any, hint: Any, where: str) -> Any:
    """``value`` as ``hint`` (int, float, bool, str, ``X | None``, ``tuple[X, ...]``, ``list[X]``,
    ``dict[K, V]``); raises ``ModbenchError`` naming ``where``."""

    def refuse() -> typing.NoReturn:
        raise ModbenchError(f"{where}: expected {_describe(hint)}, got {value!r}")

    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in typing.get_args(hint):
            return None
        for option in typing.get_args(hint):
            if option is not type(None):
                try:
                    return checked(value, option, where)
                except ModbenchError:
                    continue
        refuse()
    if origin in (tuple, list):
        if not isinstance(value, list | tuple):
            refuse()
        item = typing.get_args(hint)[0]
        items = [checked(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            refuse()
        key, item = typing.get_args(hint)
        return {checked(k, key, where): checked(v, item, f"{where}.{k}") for k, v in value.items()}
    if hint is bool:
        if not isinstance(value, bool):
            refuse()
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int | float):
            refuse()
        if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
            refuse()
        return int(value)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            refuse()
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            refuse()
        return value
    if hint is Any:
        return value
    raise TypeError(f"checked: unsupported type {hint!r}")


def check_dataclass(instance: Any, where: str, skip: tuple[str, ...] = ()) -> None:
    """Check (and coerce in place) every field of a frozen dataclass but ``skip`` against its annotation."""
    hints = typing.get_type_hints(type(instance))
    for field in dataclasses.fields(instance):
        if field.name in skip:
            continue
        value = checked(getattr(instance, field.name), hints[field.name], f"{where}: {field.name}")
        object.__setattr__(instance, field.name, value)


def is_seed(value: Any) -> bool:
    """Whether ``value`` is a seed: an integer (not a bool) in [0, ``MAX_SEED``]. The one seed
    check, used by a matrix's ``seeds`` and by the command line's ``--seed`` and ``--seeds``."""
    return type(value) is int and 0 <= value <= MAX_SEED


def check_device(device: Any, where: str = "device") -> str:
    """``cpu``, ``cuda`` or ``cuda:N`` (torch's names for the devices modbench runs on)."""
    name = checked(device, str, where)
    kind, _, index = name.partition(":")
    if kind not in ("cpu", "cuda") or (index and not index.isdigit()) or (kind == "cpu" and index):
        raise ModbenchError(f"{where}: unknown device {device!r}; use cpu, cuda or cuda:N")
    return str(name)
