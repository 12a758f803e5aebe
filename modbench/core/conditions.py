"""Sub-goals and hand-over conditions beyond the original ones: built-ins and a user's own, by name.

A module's ``subgoal`` and ``handover`` (``modbench.core.spec.ModuleSpec``) name either a built-in
(``SUBGOAL_SOURCES``, ``HANDOVER_CONDITIONS`` in ``modbench.core.spec``), a name registered with
``register_subgoal`` / ``register_handover`` (by a module imported before the decomposition is
used: a plugin, say), or a function by reference:

- ``"my_pkg.my_module:function"``: imported with ``importlib`` (the module must be importable);
- ``"helpers.py:function"``: a Python file, read from the decomposition file's folder when relative
  (``modbench.core.decompose`` records it as its absolute path), imported under a name of its own.

The functions (built-in or a user's) are vectorized over leading batch axes and receive::

    function(features: Features, module: ConditionModule) -> np.ndarray

``features`` maps each canonical feature the task provides (``modbench.core.features``: ``ee_pos``,
``object_pos``, ``object_rel_pos``, ``gripper_state``, ...; canonical frame, metres) to its
``(..., size)`` array, plus ``"task_goal"``, the task's desired goal ``(..., 3)``; asking for a
feature the task does not provide raises one line naming it. ``module`` is the module's spec: a
function reads its parameters there (``handover_threshold``, ``success_threshold``,
``subgoal_height``). A sub-goal returns the ``(..., 3)`` point the module's ``achieved`` feature
should reach; a hand-over returns a ``(...)`` bool array, True where control passes on. A
function may declare the features it reads (``register_*(..., features=...)``, or a ``features``
attribute on the function) so that a decomposition using it on a task without them is refused
when it is validated, in one line, instead of failing mid-episode.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import re
import sys
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from modbench.core.errors import ModbenchError, SpecError
from modbench.core.features import CANONICAL_TABLE_ANCHOR, FEATURES_BY_NAME, FeatureLayout
from modbench.core.files import read_regular
from modbench.core.sourcefiles import import_source, module_name


class ConditionModule(Protocol):
    """What a condition reads of its module (``modbench.core.spec.ModuleSpec``, which this module
    cannot import: spec imports it)."""

    @property
    def name(self) -> str: ...
    @property
    def handover_threshold(self) -> float: ...
    @property
    def subgoal_height(self) -> float | None: ...


#: The table surface's height in the canonical frame (every adapter puts its table top there).
TABLE_Z = CANONICAL_TABLE_ANCHOR[2]
#: ``above_object``'s default height above the table (metres), when ``subgoal_height`` is not given.
ABOVE_OBJECT_HEIGHT = 0.10
#: ``object_in_gripper``: the finger span (``gripper_state`` summed, metres) under which the gripper
#: counts as closed on what is between its fingers. Fully open: Fetch 0.10, Panda 0.078; closed on
#: a 5 cm cube: 0.048 on both; closed on nothing: about 0 (then nothing is between the fingers).
GRIP_CLOSED_SPAN = 0.07

Function = Callable[["Features", "ConditionModule"], Any]


class Features(Mapping[str, np.ndarray]):
    """The canonical features of one (or a batch of) task observation(s), by name, and ``task_goal``."""

    def __init__(self, layout: FeatureLayout, observation: np.ndarray, task_goal: np.ndarray) -> None:
        self.layout, self.observation, self.task_goal = layout, observation, task_goal

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "task_goal":
            return np.asarray(self.task_goal, dtype=np.float64)
        if name not in self.layout.features:
            have = list(self.layout.features)
            raise SpecError(f"feature {name!r} is not provided by this task (it has {have})")
        return np.asarray(self.layout.get(self.observation, name), dtype=np.float64)

    def __iter__(self) -> Iterator[str]:
        return iter((*self.layout.features, "task_goal"))

    def __len__(self) -> int:
        return len(self.layout.features) + 1


@dataclass(frozen=True)
class Condition:
    """A sub-goal or hand-over function with the canonical features it reads."""

    name: str
    function: Function
    features: tuple[str, ...] = ()
    description: str = ""


# --- the built-ins computed here ----------------------------------------------------------------


def above_object(features: Features, module: ConditionModule) -> np.ndarray:
    """The point over the object's centre at ``subgoal_height`` above the table (default 0.10 m)."""
    height = ABOVE_OBJECT_HEIGHT if module.subgoal_height is None else module.subgoal_height
    point = np.array(features["object_pos"], dtype=np.float64, copy=True)
    point[..., 2] = TABLE_Z + height
    return point


def object_lifted(features: Features, module: ConditionModule) -> np.ndarray:
    """The object's centre is more than ``handover_threshold`` above the table."""
    return np.asarray(features["object_pos"][..., 2] - TABLE_Z > module.handover_threshold)


def object_in_gripper(features: Features, module: ConditionModule) -> np.ndarray:
    """The object is between the fingers (``object_between_fingers`` with ``handover_threshold``
    vertically) and the gripper is closed on it (finger span under ``GRIP_CLOSED_SPAN``)."""
    rel, fingers = features["object_rel_pos"], features["gripper_state"]
    span = fingers.sum(axis=-1)
    horizontal = np.linalg.norm(rel[..., :2], axis=-1)
    between = (horizontal < span / 2) & (np.abs(rel[..., 2]) < module.handover_threshold)
    return np.asarray(between & (span < GRIP_CLOSED_SPAN))


BUILTIN_SUBGOALS: dict[str, Condition] = {
    "above_object": Condition(
        "above_object", above_object, ("object_pos",),
        "the point over the object at subgoal_height (m, default 0.10) above the table",
    ),
}  # fmt: skip
BUILTIN_HANDOVERS: dict[str, Condition] = {
    "object_lifted": Condition(
        "object_lifted", object_lifted, ("object_pos",),
        "the object's centre is more than handover_threshold (m) above the table",
    ),
    "object_in_gripper": Condition(
        "object_in_gripper", object_in_gripper, ("object_rel_pos", "gripper_state"),
        "the object is between the fingers (handover_threshold vertically) and the gripper closed on "
        f"it (finger span under {GRIP_CLOSED_SPAN:g} m)",
    ),
}  # fmt: skip

# --- a user's own ---------------------------------------------------------------------------------

_REGISTERED: dict[str, dict[str, Condition]] = {"subgoal": {}, "handover": {}}
_BUILTIN_NAMES: dict[str, set[str]] = {"subgoal": set(), "handover": set()}  # filled by spec.py
_BY_REFERENCE: dict[tuple[str, str], Condition] = {}  # (kind, reference) -> the function it names
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.-]*$")
_MODULE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def declare_builtins(kind: str, names: Any) -> None:
    """Record the built-in names of ``kind`` (``subgoal`` or ``handover``): they cannot be registered."""
    _BUILTIN_NAMES[kind].update(names)


def _register(kind: str, name: str, function: Function, features: Any, description: str) -> None:
    if not isinstance(name, str) or not _NAME.match(name):
        raise SpecError(
            f"register_{kind}: a name is a plain name without ':' (letters, digits, '_', '.', '-'), "
            f"got {name!r}"
        )
    if name in _BUILTIN_NAMES[kind]:
        raise SpecError(f"register_{kind}: {name!r} is a built-in {kind}; choose another name")
    if not callable(function):
        raise SpecError(f"register_{kind}: {name!r} must be a function, got {function!r}")
    names = _feature_names(features, f"register_{kind}({name!r}) features")
    _REGISTERED[kind][name] = Condition(name, function, names, description)


def register_subgoal(name: str, function: Function, features: Any = (), description: str = "") -> None:
    """Make ``name`` a sub-goal a module may name: ``function(features, module) -> (..., 3)`` array.
    ``features``: the canonical features it reads (checked against a task when validated)."""
    _register("subgoal", name, function, features, description)


def register_handover(name: str, function: Function, features: Any = (), description: str = "") -> None:
    """Make ``name`` a hand-over a module may name: ``function(features, module) -> (...)`` bool array.
    ``features``: the canonical features it reads (checked against a task when validated)."""
    _register("handover", name, function, features, description)


def registered(kind: str) -> dict[str, Condition]:
    """The names registered so far for ``kind`` (``subgoal`` or ``handover``)."""
    return dict(_REGISTERED[kind])


def _feature_names(features: Any, where: str) -> tuple[str, ...]:
    if isinstance(features, str) or not all(isinstance(f, str) for f in features):
        raise SpecError(f"{where}: must be a list of canonical feature names, got {features!r}")
    unknown = [f for f in features if f not in FEATURES_BY_NAME]
    if unknown:
        raise SpecError(f"{where}: unknown feature(s) {unknown}; known: {list(FEATURES_BY_NAME)}")
    return tuple(features)


def is_reference(name: str) -> bool:
    """Whether a sub-goal or hand-over names a function (``module:function``, ``file.py:function``)."""
    return ":" in name


def lookup(
    kind: str, name: str, builtins: Mapping[str, Condition], where: str, choices: list[str]
) -> Condition:
    """The function ``name`` of ``kind`` names: a built-in of ``builtins``, a registered name, or a
    reference (imported once). Else one ``SpecError`` line listing ``choices``."""
    if name in builtins:
        return builtins[name]
    if name in _REGISTERED[kind]:
        return _REGISTERED[kind][name]
    if not isinstance(name, str) or not is_reference(name):
        known = [*choices, *sorted(_REGISTERED[kind])]
        raise SpecError(
            f"{where}: unknown {kind} {name!r}; choose one of {known}, or name a function as "
            "'package.module:function' or 'file.py:function'"
        )
    key = (kind, name)
    if key not in _BY_REFERENCE:
        _BY_REFERENCE[key] = _load_reference(name, f"{where}: {kind} {name!r}")
    return _BY_REFERENCE[key]


def _load_reference(reference: str, shown: str) -> Condition:
    target, _, attribute = reference.rpartition(":")
    if not _IDENTIFIER.match(attribute):
        raise SpecError(f"{shown}: after ':' comes the function's name, got {attribute!r}")
    if target.endswith(".py"):
        module = _import_file(Path(target), shown)
    elif _MODULE.match(target):
        try:
            module = importlib.import_module(target)
        except ImportError as error:
            raise SpecError(f"{shown}: cannot import {target!r} ({error})") from None
        except Exception as error:  # noqa: BLE001 - whatever the module raised, as one line
            raise SpecError(f"{shown}: importing {target!r} raised {type(error).__name__}: {error}") from None
    else:
        raise SpecError(f"{shown}: before ':' comes a dotted module name or a file.py, got {target!r}")
    function = getattr(module, attribute, None)
    if not callable(function):
        raise SpecError(f"{shown}: {target!r} has no function {attribute!r}")
    features = _feature_names(getattr(function, "features", ()), f"{shown}: its features attribute")
    return Condition(reference, function, features, (function.__doc__ or "").strip().split("\n")[0])


def _import_file(path: Path, shown: str) -> Any:
    try:
        source = read_regular(path)
    except FileNotFoundError:
        raise SpecError(f"{shown}: no such file {str(path)!r}") from None
    except OSError as error:
        raise SpecError(f"{shown}: {str(path)!r} cannot be read ({error.strerror or error})") from None
    name = module_name("modbench_condition", hashlib.sha256(source).hexdigest(), path)
    if name in sys.modules:
        return sys.modules[name]
    try:
        return import_source(path, source, name, shown)
    except ModbenchError as error:  # a decomposition's error: a spec error, as the others here
        raise SpecError(str(error)) from None
