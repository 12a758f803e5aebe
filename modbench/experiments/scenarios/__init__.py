"""Transfer scenarios as data: TOML files of targets and arms (agent + settings).

A file holds ``[scenario.NAME]`` tables with ``description``, ``target`` (a task id) and a list of
``[[scenario.NAME.arm]]`` tables with ``name``, ``agent``, optional ``settings`` and optional ``twin``:
the arm's untransferred twin (another arm of the scenario: the same agent and decomposition
without transfer), which the report compares it with besides DDPG+HER. A scenario that stands for
one of the thesis' (section 5.2) says so with ``thesis = { scenario = 1 or 2, from_reach = ARM,
from_other = ARM }``: the arms whose results the thesis' claims judge (``modbench.analysis.claims``). Files
are parsed into frozen dataclasses and validated; errors name the file, the key and the choices.
Scenario and arm names are plain names (they name a run's folder: ``RunSpec.key``), one per arm
of a scenario; twins never form a cycle.
An arm remembers the folder of the file that declares it (``Arm.base``): a file its settings name
(``decomposition = "my.toml"``) is read from there (``modbench.experiments.matrix``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from modbench.core.errors import ModbenchError, UnknownNameError
from modbench.core.registry import task_ids
from modbench.core.validate import is_plain_name, read_toml, refuse_duplicates, refuse_unknown_keys
from modbench.learn.agents import agent_names

BUILTIN = Path(__file__).resolve().parent / "thesis.toml"
SCENARIO_KEYS = {"description", "target", "arm", "thesis", "reference", "compare"}
THESIS_KEYS = {"scenario", "from_reach", "from_other"}
ARM_KEYS = {"name", "agent", "settings", "twin"}


@dataclass(frozen=True)
class Arm:
    name: str
    agent: str
    settings: dict[str, Any] = field(default_factory=dict, hash=False)
    twin: str | None = None
    #: The folder of the file that declares the arm (None: not read from a file): relative files
    #: its settings name resolve against it.
    base: Path | None = field(default=None, compare=False)


@dataclass(frozen=True)
class ThesisRole:
    """Which of the thesis' scenarios (1: target Pick-and-Place, 2: target Push) a scenario stands
    for, and its two transfer arms: the reach module from Reach, and from the other source task."""

    scenario: int
    from_reach: str
    from_other: str

    def record(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "from_reach": self.from_reach, "from_other": self.from_other}


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    target: str
    arms: tuple[Arm, ...]
    thesis: ThesisRole | None = None
    reference: str | None = None  # the arm every other is compared with (None: its DDPG+HER arm)
    compare: tuple[tuple[str, str], ...] = ()  # more (arm, against) pairs the report compares

    def arm(self, name: str) -> Arm:
        for arm in self.arms:
            if arm.name == name:
                return arm
        raise UnknownNameError(f"arm of scenario {self.name}", name, [a.name for a in self.arms])


def load_scenarios(path: Path | None = None) -> dict[str, Scenario]:
    """The scenarios of the file ``path``; by default those of every TOML file in this folder."""
    if path is None:
        merged: dict[str, Scenario] = {}
        for file in [BUILTIN, *sorted(p for p in BUILTIN.parent.glob("*.toml") if p != BUILTIN)]:
            for name, scenario in load_scenarios(file).items():
                if name in merged:
                    raise ModbenchError(f"{file}: scenario {name!r} is already defined in another file")
                merged[name] = scenario
        return merged
    data = read_toml(path, "scenarios")
    refuse_unknown_keys(data, {"scenario"}, str(path))
    return parse_scenarios(data.get("scenario", {}), str(path), path.parent)


def parse_scenarios(tables: Any, source: str, base: Path | None = None) -> dict[str, Scenario]:
    """The scenarios of ``tables`` (``{NAME: {description, target, arm, thesis}}``: a file's or a
    matrix's ``[scenario.NAME]`` tables); errors name ``source`` and the key. ``base`` is the
    folder of the file they come from (``Arm.base``)."""
    if not isinstance(tables, dict):
        raise ModbenchError(f"{source}: scenario must be a table of [scenario.NAME] tables")
    scenarios = {}
    for name, table in tables.items():
        where = f"{source}: scenario.{name}"
        if not isinstance(table, dict):
            raise ModbenchError(f"{where}: must be a table (description, target, [[arm]] tables)")
        if not is_plain_name(name):
            raise ModbenchError(f"{where}: a scenario name is a plain name (letters, digits, '_', '.', '-')")
        refuse_unknown_keys(table, SCENARIO_KEYS, where)
        target = table.get("target")
        if target not in task_ids():
            raise ModbenchError(
                f"{where}.target: unknown task {target!r}; choose one of: {', '.join(task_ids())}"
            )
        description = table.get("description", "")
        if not isinstance(description, str):
            raise ModbenchError(f"{where}.description: must be a string, got {description!r}")
        arms = _arms(table.get("arm", []), where, base)
        names = [a.name for a in arms]
        for i, arm in enumerate(arms):
            if arm.twin is not None and (arm.twin not in names or arm.twin == arm.name):
                raise ModbenchError(
                    f"{where}.arm[{i}].twin: {arm.twin!r} is not another arm of the scenario; arms: {names}"
                )
        _refuse_twin_cycles(arms, where)
        thesis = _thesis_role(table.get("thesis"), names, f"{where}.thesis")
        reference = table.get("reference")
        if reference is not None and reference not in names:
            raise ModbenchError(
                f"{where}.reference: {reference!r} is not an arm of the scenario; arms: {names}"
            )
        compare = _pairs(table.get("compare", []), names, f"{where}.compare")
        scenarios[name] = Scenario(name, description, target, tuple(arms), thesis, reference, compare)
    return scenarios


def _arms(tables: Any, where: str, base: Path | None) -> list[Arm]:
    """The ``[[arm]]`` tables of a scenario: each a table with a known agent, a plain name of its own
    (it names the arm's run folders), settings that are a table and a twin that is a name."""
    if not isinstance(tables, list):
        raise ModbenchError(f"{where}.arm: must be a list of [[scenario.NAME.arm]] tables, got {tables!r}")
    arms: list[Arm] = []
    for i, arm in enumerate(tables):
        at = f"{where}.arm[{i}]"
        if not isinstance(arm, dict):
            raise ModbenchError(f"{at}: must be a table (name, agent, settings, twin), got {arm!r}")
        refuse_unknown_keys(arm, ARM_KEYS, at)
        if arm.get("agent") not in agent_names():
            choices = ", ".join(agent_names())
            raise ModbenchError(f"{at}.agent: unknown agent {arm.get('agent')!r}; choose one of: {choices}")
        name = arm.get("name")
        if not isinstance(name, str):
            raise ModbenchError(f"{at}.name: every arm needs a name")
        if not is_plain_name(name):  # it names the arm's run folders: never a path
            raise ModbenchError(
                f"{at}.name: an arm name is a plain name (letters, digits, '_', '.', '-'; it names the "
                f"arm's run folders), got {name!r}"
            )
        for j, other in enumerate(arms):
            if other.name == name:
                raise ModbenchError(
                    f"{at}.name: arm[{j}] has the name {name!r} too; each arm of a scenario has its own name"
                )
        twin = arm.get("twin")
        if twin is not None and not isinstance(twin, str):
            raise ModbenchError(f"{at}.twin: must be the name of another arm")
        settings = arm.get("settings", {})
        if not isinstance(settings, dict):
            raise ModbenchError(f"{at}.settings: must be a table of agent settings, got {settings!r}")
        arms.append(Arm(name, arm["agent"], dict(settings), twin, base))
    if not arms:
        raise ModbenchError(f"{where}: a scenario needs at least one [[arm]]")
    return arms


def _refuse_twin_cycles(arms: list[Arm], where: str) -> None:
    """An arm's twin is its untransferred counterpart: following twins must end at an arm without one."""
    twins = {a.name: a.twin for a in arms if a.twin is not None}
    for start in twins:
        chain, node = [start], twins.get(start)
        while node is not None and node not in chain:
            chain.append(node)
            node = twins.get(node)
        if node is not None:
            cycle = " -> ".join(repr(n) for n in [*chain[chain.index(node) :], node])
            raise ModbenchError(
                f"{where}: twin: the twins {cycle} form a cycle; a twin is an arm without transfer"
            )


def _pairs(value: Any, arms: list[str], where: str) -> tuple[tuple[str, str], ...]:
    """``compare = [["from-source", "scratch"], ...]``: pairs of two different arms of the scenario."""
    if not isinstance(value, list) or not all(isinstance(p, list) and len(p) == 2 for p in value):
        raise ModbenchError(
            f'{where}: must be a list of [ARM, AGAINST] pairs, e.g. [["from-reach", "scratch"]]'
        )
    for pair in value:
        unknown = [a for a in pair if not isinstance(a, str) or a not in arms]
        if unknown or pair[0] == pair[1]:
            raise ModbenchError(f"{where}: {pair} must name two different arms of the scenario; arms: {arms}")
    refuse_duplicates(value, where, "pair")
    return tuple((a, b) for a, b in value)


def _thesis_role(table: Any, arms: list[str], where: str) -> ThesisRole | None:
    if table is None:
        return None
    if not isinstance(table, dict):
        raise ModbenchError(
            f"{where}: must be a table {{ scenario = 1 or 2, from_reach = ARM, from_other = ARM }}"
        )
    refuse_unknown_keys(table, THESIS_KEYS, where)
    if table.get("scenario") not in (1, 2) or type(table.get("scenario")) is not int:
        raise ModbenchError(
            f"{where}.scenario: the thesis has Scenarios 1 and 2, got {table.get('scenario')!r}"
        )
    for key in ("from_reach", "from_other"):
        if table.get(key) not in arms:
            raise ModbenchError(
                f"{where}.{key}: {table.get(key)!r} is not an arm of the scenario; arms: {arms}"
            )
    return ThesisRole(table["scenario"], table["from_reach"], table["from_other"])
