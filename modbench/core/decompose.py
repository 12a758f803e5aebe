"""Decompositions as data: a task's modules and module graph, declared in TOML and chosen by name.

The thesis (section 4.1) decomposes Push into "reach the object" then "push it to the goal"; how
to draw that line (at the object's centre, at a pre-push point behind it, once the object is
between the fingers) decides whether transfer helps, so a task ships several named
decompositions and an arm picks one (the agent setting ``decomposition``). The adapters'
default modules are the ``centre`` decomposition (the thesis-literal one).

A decomposition file holds ``[[decomposition]]`` tables::

    [[decomposition]]
    name = "behind"                      # unique per task
    description = "..."
    tasks = ["modbench/FetchPush-v0"]    # the task ids it applies to
    edges = [["reach_object", "push"]]   # optional; default: each module hands over to the next

    [[decomposition.module]]             # in graph order, the first one acts first
    name = "reach_object"
    skill = "reach"
    features = "reach"                   # a list of canonical features, or a named set (FEATURE_SETS)
    achieved = "ee_pos"
    subgoal = "behind_object"            # a key of modbench.core.spec.SUBGOAL_SOURCES
    success_threshold = 0.03             # optional, metres (default 0.05)
    handover = "subgoal_reached"         # optional, a key of modbench.core.spec.HANDOVER_CONDITIONS
    handover_threshold = 0.03            # optional, metres (default 0.05)
    handback_threshold = 0.1             # optional: control returns to the previous module when the
    handback_steps = 5                   #   object stays this far from the gripper this many steps
    subgoal_height = 0.10                # optional: above_object's height above the table (m)

A ``subgoal`` or ``handover`` may also be a name registered with ``register_subgoal`` /
``register_handover`` (re-exported here from ``modbench.core.conditions``) or a function by
reference, ``"my_pkg.module:function"`` or ``"helpers.py:function"`` (a relative file is read from
the decomposition file's folder); ``modbench.core.conditions`` gives the functions' signature.

Names (of a decomposition, of a module) are plain names (``modbench.core.validate.is_plain_name``):
a module's name is part of the id of the folder a repository stores it in. A module's ``skill``
must be a known skill (``known_skills``: those of the shipped decompositions, and those the
agents that compare skills register, such as M-DDPG's ``skills.toml``), so that a misspelt skill
is refused instead of silently matching nothing.

Errors name the file and the key. ``decomposed(spec, choice)`` gives the task spec with the
chosen decomposition's modules; ``choice`` is a shipped name, a file (``my.toml``, if it holds
one decomposition for the task) or ``my.toml:name``. A relative file is read from the current
folder; ``located(choice, folder)`` is the choice with its file resolved against another folder
(a matrix resolves the files its settings name against the file that names them:
``modbench.experiments.matrix``), ``named_file(choice)`` the file a choice names.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from modbench.core.conditions import is_reference
from modbench.core.conditions import register_handover as register_handover  # re-exported for users
from modbench.core.conditions import register_subgoal as register_subgoal
from modbench.core.errors import SpecError, UnknownNameError
from modbench.core.spec import ALL_FEATURES, ARM_FEATURES, REACH_FEATURES, ModuleSpec, TaskSpec, chain_edges
from modbench.core.validate import is_plain_name, read_toml, refuse_unknown_keys

#: The decomposition every task starts with (the thesis-literal one).
DEFAULT = "centre"
#: Named feature sets a module's ``features`` may give instead of a list.
FEATURE_SETS: dict[str, tuple[str, ...]] = {"all": ALL_FEATURES, "arm": ARM_FEATURES, "reach": REACH_FEATURES}
DECOMPOSITION_KEYS = {"name", "description", "tasks", "edges", "module"}
MODULE_KEYS = {f.name for f in dataclasses.fields(ModuleSpec)}
REQUIRED_MODULE_KEYS = {"name", "skill", "features", "achieved", "subgoal"}
PLAIN = "letters, digits, '_', '.', '-'"  # what a plain name is made of (is_plain_name)
#: The skills a module of a decomposition file may name (``register_skills``, ``load_decompositions``).
_SKILLS: set[str] = set()


def register_skills(skills: Any) -> None:
    """Make ``skills`` (names) known: modbench.core cannot read what the layers above it know
    about skills (M-DDPG's ``skills.toml``), so they register theirs here."""
    _SKILLS.update(skills)


def known_skills() -> frozenset[str]:
    return frozenset(_SKILLS)


def unknown_skill(skill: str) -> str | None:
    """Why ``skill`` is refused (``"unknown skill ...; known skills: ..."``), or None when it is known
    or no skill is known yet (nothing to judge by): what a task spec given to ``register_task`` and a
    stored module's descriptor are checked with."""
    if not _SKILLS or skill in _SKILLS:
        return None
    return (
        f"unknown skill {skill!r}; known skills: {', '.join(sorted(_SKILLS))} (a plugin registers a "
        "skill of its own with modbench.core.decompose.register_skills before it uses it)"
    )


@dataclass(frozen=True)
class Decomposition:
    """One named decomposition: modules (in graph order) and edges, for the tasks it names."""

    name: str
    description: str
    tasks: tuple[str, ...]
    modules: tuple[ModuleSpec, ...]
    edges: tuple[tuple[str, str], ...]
    source: str  # the file it was read from

    def apply(self, spec: TaskSpec) -> TaskSpec:
        """``spec`` with this decomposition's modules and edges (validated against its features)."""
        try:
            return dataclasses.replace(spec, modules=self.modules, edges=self.edges, decomposition=self.name)
        except SpecError as error:
            raise SpecError(f"{self.source}: decomposition {self.name!r}: {error}") from None


def _located_reference(name: Any, folder: Path) -> Any:
    """A sub-goal or hand-over naming ``file.py:function`` with a relative file: the file resolved
    against ``folder`` (the decomposition file's); any other name unchanged."""
    if not isinstance(name, str) or not is_reference(name):
        return name
    target, _, function = name.rpartition(":")
    if not target.endswith(".py") or Path(target).is_absolute():
        return name
    return f"{os.path.abspath(folder / target)}:{function}"


def _module(table: Any, where: str, skills: frozenset[str], folder: Path = Path()) -> ModuleSpec:
    if not isinstance(table, dict):
        raise SpecError(f"{where}: must be a table")
    refuse_unknown_keys(table, MODULE_KEYS, where, SpecError)
    missing = sorted(REQUIRED_MODULE_KEYS - set(table))
    if missing:
        raise SpecError(f"{where}: missing key(s) {missing}")
    fields = dict(table)
    if not is_plain_name(fields["name"]):  # the module's name is part of a repository entry's folder name
        raise SpecError(f"{where}.name: a module name is a plain name ({PLAIN}), got {fields['name']!r}")
    skill = fields["skill"]
    if not isinstance(skill, str) or not skill:
        raise SpecError(f"{where}.skill: must be a skill name, got {skill!r}")
    if skills and skill not in skills:
        raise SpecError(f"{where}.skill: unknown skill {skill!r}; known skills: {', '.join(sorted(skills))}")
    features = fields["features"]
    if isinstance(features, str):
        if features not in FEATURE_SETS:
            raise SpecError(
                f"{where}.features: unknown feature set {features!r}; choose one of {sorted(FEATURE_SETS)} "
                "or give a list of canonical features"
            )
        fields["features"] = FEATURE_SETS[features]
    elif isinstance(features, list) and all(isinstance(f, str) for f in features):
        fields["features"] = tuple(features)
    else:
        raise SpecError(f"{where}.features: must be a list of feature names or a feature set name")
    for key in ("subgoal", "handover"):
        if key in fields:
            fields[key] = _located_reference(fields[key], folder)
    try:
        return ModuleSpec(**fields)
    except (SpecError, TypeError) as error:
        raise SpecError(f"{where}: {error}") from None


def _decomposition(table: Any, where: str, source: str, skills: frozenset[str]) -> Decomposition:
    if not isinstance(table, dict):
        raise SpecError(f"{where}: must be a table")
    refuse_unknown_keys(table, DECOMPOSITION_KEYS, where, SpecError)
    name, tasks = table.get("name"), table.get("tasks")
    if not isinstance(name, str) or not name:
        raise SpecError(f"{where}.name: every decomposition needs a name")
    if not is_plain_name(name):  # what FILE.toml:NAME names
        raise SpecError(f"{where}.name: a decomposition name is a plain name ({PLAIN}), got {name!r}")
    where = f"{where} ({name})"
    description = table.get("description", "")
    if not isinstance(description, str):
        raise SpecError(f"{where}.description: must be a string, got {description!r}")
    if not isinstance(tasks, list) or not tasks or not all(isinstance(t, str) for t in tasks):
        raise SpecError(f"{where}.tasks: must be a non-empty list of task ids")
    raw_modules = table.get("module")
    if not isinstance(raw_modules, list) or not raw_modules:
        raise SpecError(f"{where}.module: a decomposition needs at least one [[decomposition.module]]")
    folder = Path(source).parent
    modules = tuple(_module(m, f"{where}.module[{i}]", skills, folder) for i, m in enumerate(raw_modules))
    raw_edges = table.get("edges")
    if raw_edges is None:
        edges = chain_edges(modules)
    elif isinstance(raw_edges, list) and all(
        isinstance(e, list) and len(e) == 2 and all(isinstance(n, str) for n in e) for e in raw_edges
    ):
        edges = tuple((a, b) for a, b in raw_edges)
    else:
        raise SpecError(f"{where}.edges: must be a list of [from, to] module names")
    names = {m.name for m in modules}
    for a, b in edges:
        if a not in names or b not in names:
            raise SpecError(f"{where}.edges: edge {a!r} -> {b!r} names a module that is not declared")
    return Decomposition(name, description, tuple(tasks), modules, edges, source)


def load_decompositions(path: Path, check_skills: bool = True) -> list[Decomposition]:
    """Every decomposition of the file ``path``, parsed and checked (not yet against a task); with
    ``check_skills``, each module's skill against ``known_skills`` once the shipped decompositions
    are registered (before, too few skills are known to judge)."""
    data = read_toml(path, "decomposition file", SpecError)
    refuse_unknown_keys(data, {"decomposition"}, str(path), SpecError)
    tables = data.get("decomposition")
    if not isinstance(tables, list) or not tables:
        raise SpecError(f"{path}: no [[decomposition]] table")
    skills = known_skills() if check_skills and _CATALOG.files else frozenset()
    out = [_decomposition(t, f"{path}: decomposition[{i}]", str(path), skills) for i, t in enumerate(tables)]
    seen: set[tuple[str, str]] = set()
    for d in out:
        for task in d.tasks:
            if (task, d.name) in seen:
                raise SpecError(f"{path}: decomposition {d.name!r} is declared twice for {task}")
            seen.add((task, d.name))
    return out


class DecompositionCatalog:
    """The decompositions of one or more files, looked up by task and name."""

    def __init__(self) -> None:
        self.files: list[Path] = []  # the files added so far
        self._by_task: dict[str, dict[str, Decomposition]] = {}

    def add(self, decompositions: list[Decomposition]) -> None:
        for d in decompositions:
            for task in d.tasks:
                named = self._by_task.setdefault(task, {})
                if d.name in named:
                    where = named[d.name].source
                    raise SpecError(f"{d.source}: decomposition {d.name!r} of {task} is already in {where}")
                named[d.name] = d

    def names(self, task_id: str) -> list[str]:
        """The decompositions of ``task_id``, the default first."""
        return sorted(self._by_task.get(task_id, {}), key=lambda n: (n != DEFAULT, n))

    def get(self, task_id: str, name: str) -> Decomposition:
        named = self._by_task.get(task_id, {})
        if name not in named:
            raise UnknownNameError(f"decomposition of {task_id}", name, self.names(task_id))
        return named[name]

    def modules(self, task_id: str, name: str = DEFAULT) -> tuple[ModuleSpec, ...]:
        return self.get(task_id, name).modules


_CATALOG = DecompositionCatalog()


def register_decompositions(path: Path) -> None:
    """Add the decompositions of ``path`` (the adapters' own files) to the shipped catalogue; their
    modules' skills become known skills."""
    if path not in _CATALOG.files:
        found = load_decompositions(path, check_skills=False)
        _CATALOG.add(found)
        _CATALOG.files.append(path)
        register_skills(m.skill for d in found for m in d.modules)


def shipped() -> DecompositionCatalog:
    return _CATALOG


def named_file(choice: str) -> tuple[Path, str] | None:
    """The file that ``choice`` names and the decomposition's name in it (``""``: the file's only one
    for the task), or None when ``choice`` is a shipped name (no ``.toml``). ``FILE.toml:`` with no
    name after the colon is refused (``SpecError``): write ``FILE.toml`` or ``FILE.toml:NAME``."""
    if choice.endswith(".toml"):
        return Path(choice), ""
    if ".toml:" not in choice:
        return None
    file, _, name = choice.rpartition(".toml:")
    if not name:
        raise SpecError(
            f"no name after ':' in {choice!r}; write FILE.toml (its only decomposition) or FILE.toml:NAME"
        )
    return Path(file + ".toml"), name


def located(choice: str, folder: Path) -> str:
    """``choice`` with its file, if relative, resolved against ``folder`` (an absolute, normalized
    path); a shipped name or an absolute file unchanged."""
    named = named_file(choice)
    if named is None or named[0].is_absolute():
        return choice
    path, name = named
    resolved = os.path.abspath(folder / path)
    return f"{resolved}:{name}" if name else resolved


def resolve(task_id: str, choice: str) -> Decomposition:
    """The decomposition ``choice`` of ``task_id``: a shipped name, ``file.toml`` or ``file.toml:name``."""
    named = named_file(choice)
    if named is None:
        return _CATALOG.get(task_id, choice)
    path, name = named
    declared = [d for d in load_decompositions(path) if task_id in d.tasks]
    found = [d for d in declared if d.name == name] if name else declared
    if len(found) != 1:
        names = sorted(d.name for d in declared) or "none"
        if len(found) > 1:
            raise SpecError(
                f"{path}: several decompositions for {task_id} ({names}); name one as '{path}:NAME'"
            )
        wanted = f"decomposition {name!r}" if name else "decomposition"
        raise SpecError(f"{path}: no {wanted} for {task_id} (declared for it: {names})")
    return found[0]


def decomposed(spec: TaskSpec, choice: str | None) -> TaskSpec:
    """``spec`` decomposed as ``choice`` (None or the task's current one: ``spec`` unchanged)."""
    if choice is None or choice == spec.decomposition:
        return spec
    return resolve(spec.id, choice).apply(spec)


def schema_help() -> str:
    """The decomposition file's schema, every key and every built-in sub-goal and hand-over with
    its parameters, as plain text (``modbench decompositions --help``)."""
    from modbench.core.conditions import registered
    from modbench.core.spec import CONDITION_FEATURES, HANDOVER_CONDITIONS, SUBGOAL_FEATURES, SUBGOAL_SOURCES

    lines = [
        "decomposition file (TOML): [[decomposition]] tables, each with",
        "  name         a plain name, unique per task (what FILE.toml:NAME and --set decomposition= name)",
        "  description  a string (optional)",
        "  tasks        the task ids it applies to (a non-empty list)",
        "  edges        [[from, to], ...] module names (optional; default: each hands over to the next)",
        "  and its modules, in graph order, as [[decomposition.module]] tables:",
        "  name                a plain name, unique in the decomposition (required)",
        "  skill               a known skill: reach, push, slide, carry, lift, ... (required)",
        f"  features            canonical features (a list) or a set: {', '.join(FEATURE_SETS)} (required)",
        "  achieved            the 3-dim canonical feature the module moves: ee_pos or object_pos (required)",
        "  subgoal             where achieved should go: a built-in below, a registered name or a function",
        "  success_threshold   metres under which the module succeeded (default 0.05)",
        "  handover            when control passes to the next module: a built-in below, a registered name",
        "                      or a function (default subgoal_reached)",
        "  handover_threshold  the hand-over's parameter, metres (default 0.05)",
        "  handback_threshold  metres: control returns to the previous module once the object is farther",
        "  handback_steps        than this from the gripper for handback_steps steps (default 5; optional)",
        "  subgoal_height      metres: above_object's height above the table (default 0.10), also given",
        "                        to a user's sub-goal (optional)",
        "built-in sub-goals:",
        *(_entry(name, text, SUBGOAL_FEATURES[name]) for name, text in SUBGOAL_SOURCES.items()),
        "built-in hand-overs (handover_threshold is their parameter):",
        *(_entry(name, text, CONDITION_FEATURES[name]) for name, text in HANDOVER_CONDITIONS.items()),
    ]
    for kind in ("subgoal", "handover"):
        for name, c in registered(kind).items():
            lines.append(f"  registered {kind} {name}: {c.description or '(no description)'}")
    lines += [
        "a user's function: subgoal = 'my_pkg.module:function' or 'helpers.py:function' (a relative file",
        "  is read from the decomposition file's folder), or a name registered by an imported module with",
        "  modbench.core.decompose.register_subgoal(name, fn, features=(...)) / register_handover(...).",
        "  fn(features, module): features maps each canonical feature of the task (canonical frame, metres)",
        "  to its (..., size) array, plus task_goal (..., 3); module is the ModuleSpec (its thresholds and",
        "  subgoal_height). A sub-goal returns a (..., 3) array, a hand-over a (...) bool array. A function",
        "  declares what it reads (features=..., or a 'features' attribute): a task without them is refused.",
    ]
    return "\n".join(lines)


def _entry(name: str, text: str, features: tuple[str, ...]) -> str:
    import textwrap

    reads = f" (reads {', '.join(features)})" if features else ""
    indent = " " * 25
    return textwrap.fill(f"{text}{reads}", width=100, initial_indent=f"  {name:23}", subsequent_indent=indent)
