"""Plugins: a user's own agents and tasks, in Python files (or importable modules) outside the package.

A plugin is named by a matrix (``plugins = ["my_agents.py"]``, relative to the matrix file) or on the
command line (``--plugin my_agents.py``, relative to the current folder); a name that does not end
in ``.py`` and holds no ``/`` is a dotted module name (``my_lab.agents``), imported as usual. A file
is imported by its path under a module name of its own (``modbench_plugin_<sha256>_<stem>``), so
that two plugins never collide and an edited file is a new module. Importing it registers its
agents (``modbench.learn.agents.register_agent``) and tasks (``modbench.core.registry.register_task``);
the names it registers are recorded (``modbench.core.named.LOADING_PLUGIN``), so that a run whose
agent or task comes from a plugin carries the plugin's name and the sha256 of its content in its
key (``modbench.experiments.matrix.RunSpec.plugins``) and the spawned worker that trains it imports
it again (``load_recorded``). A plugin may not take a name modbench or another plugin registered.

Every error (no such file, a syntax error, an exception at import, a name already taken) is one
``ModbenchError`` line naming where the plugin was named, the plugin and what went wrong.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import re
import sys
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from modbench.core.conditions import registered
from modbench.core.decompose import known_skills
from modbench.core.errors import ModbenchError
from modbench.core.files import read_regular
from modbench.core.named import LOADING_PLUGIN, PluginLoad
from modbench.core.sourcefiles import import_source, module_name, one_line
from modbench.core.validate import is_plain_name

_MODULE_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


@dataclass(frozen=True)
class Plugin:
    """A loaded plugin: its name as written, where it was loaded from (a file's absolute path, or the
    module name), the sha256 of its file's content, and the agents and tasks it registered."""

    name: str
    where: str
    sha256: str
    agents: tuple[str, ...] = ()
    tasks: tuple[str, ...] = ()
    #: it registered sub-goals, hand-overs or skills, which any run's decomposition may name
    conditions: bool = False

    def serves(self, agent: str, task: str, settings: dict[str, Any]) -> bool:
        """Whether a run of ``agent`` on ``task`` with ``settings`` needs this plugin: it registered
        the agent or the task, or a task the settings name (a transfer source, say), or
        decomposition conditions (every run, then: its decomposition may name them)."""
        written = repr(settings)
        return (
            self.conditions
            or agent in self.agents
            or task in self.tasks
            or any(t in written for t in self.tasks)
        )


#: (where, sha256) -> the plugin loaded from there with that content, in this process
_LOADED: dict[tuple[str, str], Plugin] = {}
#: where -> the sha256 of the content last loaded from there (whose registrations are in place)
_CURRENT: dict[str, str] = {}


def is_module_name(name: str) -> bool:
    """Whether a plugin's name is a dotted module name (else it is a file)."""
    path_like = name.endswith(".py") or "/" in name or os.sep in name
    return not path_like and bool(_MODULE_NAME.match(name))


def load_plugins(names: Any, base: Path, where: str) -> tuple[Plugin, ...]:
    """Load the plugins ``names`` (a list of files, relative to ``base``, or dotted module names), in
    their order; errors name ``where`` (the matrix file's key, or ``--plugin``)."""
    if not isinstance(names, list | tuple) or not all(isinstance(n, str) and n.strip() for n in names):
        raise ModbenchError(f"{where} must be a list of Python files (FILE.py) or dotted module names")
    repeated = sorted({n for n in names if list(names).count(n) > 1})
    if repeated:
        raise ModbenchError(f"{where}: {repeated} named more than once")
    return tuple(load_plugin(name, base, where) for name in names)


def load_plugin(name: str, base: Path, where: str) -> Plugin:
    """Import the plugin ``name`` (once per content in a process) and record what it registered."""
    from modbench.experiments.builtins import load_builtin_agents, load_builtin_tasks

    load_builtin_tasks()  # first: a plugin that takes a shipped name is refused, whatever the order
    load_builtin_agents()
    location, source = _source(name, base, where)
    digest = hashlib.sha256(source).hexdigest()
    cached = _LOADED.get((location, digest))
    if cached is not None and _CURRENT.get(location) == digest:  # else: imported again, to register it
        return replace(cached, name=name)
    shown = f"{where}: plugin {name!r}" + ("" if location == name else f" ({location})")
    load = PluginLoad(location)
    before = _conditions_registered()
    token = LOADING_PLUGIN.set(load)
    try:
        if is_module_name(name):
            _import_module(name, shown)
        else:
            import_source(
                Path(location), source, module_name("modbench_plugin", digest, Path(location)), shown
            )
    finally:
        LOADING_PLUGIN.reset(token)
    agents = tuple(n for kind, n in load.registered if kind == "agent")
    tasks = tuple(n for kind, n in load.registered if kind == "task")
    bad = [a for a in agents if not is_plain_name(a)]
    if bad:
        raise ModbenchError(
            f"{shown}: agent name(s) {bad} must be plain names (letters, digits, '_', '.', '-')"
        )
    conditions = _conditions_registered() != before
    if not agents and not tasks and not conditions:
        raise ModbenchError(
            f"{shown}: registers nothing (call modbench.learn.agents.register_agent, "
            "modbench.core.registry.register_task, or modbench.core.decompose's register_subgoal, "
            "register_handover or register_skills when it is imported)"
        )
    plugin = Plugin(name, location, digest, agents, tasks, conditions)
    _LOADED[(location, digest)] = plugin
    _CURRENT[location] = digest
    return plugin


def load_recorded(located: dict[str, str], digests: dict[str, str], where: str) -> None:
    """In a worker: load the plugins a run records (name as written -> where it was loaded from) and
    refuse one whose content is no longer the content its key records (``digests``)."""
    for name, location in located.items():  # a location is an absolute path, or a module name
        if hashlib.sha256(_source(location, Path.cwd(), where)[1]).hexdigest() != digests.get(name):
            raise ModbenchError(  # refused before its code runs: the registry keeps what it had
                f"{where}: plugin {name!r} ({location}) changed since the run's key was made from its "
                "content; start the run again (the edited plugin gives it a new key)"
            )
        load_plugin(location, Path.cwd(), where)


def _conditions_registered() -> tuple[int, int, int]:
    """How many sub-goals, hand-overs and skills are registered: a plugin that adds any extends
    the decompositions."""
    return len(registered("subgoal")), len(registered("handover")), len(known_skills())


def serving(plugins: Iterable[Plugin], agent: str, task: str, settings: dict[str, Any]) -> list[Plugin]:
    """The plugins a run of ``agent`` on ``task`` with ``settings`` needs (``Plugin.serves``)."""
    return [p for p in plugins if p.serves(agent, task, settings)]


def _source(name: str, base: Path, where: str) -> tuple[str, bytes]:
    """Where the plugin ``name`` is (a file's absolute path, or the module name) and its content."""
    if is_module_name(name):
        return name, _module_source(name, where)
    path = Path(os.path.abspath(base / name))
    return str(path), _file_source(name, path, where)


def _file_source(name: str, path: Path, where: str) -> bytes:
    shown = f"{where}: plugin {name!r} ({path})"
    if path.suffix != ".py":
        raise ModbenchError(f"{shown}: a plugin file is a Python file (.py)")
    try:
        return read_regular(path)
    except FileNotFoundError:
        raise ModbenchError(f"{shown}: no such file") from None
    except OSError as error:
        raise ModbenchError(f"{shown}: cannot be read ({error.strerror or error})") from None


def _module_source(name: str, where: str) -> bytes:
    shown = f"{where}: plugin {name!r}"
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError) as error:
        raise ModbenchError(f"{shown}: cannot be found ({error})") from None
    if spec is None or not spec.origin or not os.path.isfile(spec.origin):
        raise ModbenchError(f"{shown}: no such module (a file must end in .py)")
    if name in sys.modules and not any(p.where == name for p in _LOADED.values()):
        raise ModbenchError(
            f"{shown}: was imported before modbench loaded it as a plugin, so its registrations cannot "
            "be told apart; leave its import to modbench"
        )
    try:
        return read_regular(Path(spec.origin))
    except OSError as error:
        raise ModbenchError(f"{shown}: {spec.origin} cannot be read ({error.strerror or error})") from None


def _import_module(name: str, shown: str) -> None:
    sys.modules.pop(name, None)  # an edited module: imported again
    try:
        importlib.import_module(name)
    except ModbenchError as error:
        raise ModbenchError(f"{shown}: {error}") from None
    except Exception as error:  # noqa: BLE001 - whatever the plugin raised, as one line
        sys.modules.pop(name, None)
        raise ModbenchError(f"{shown}: {one_line(error, None)}") from None
