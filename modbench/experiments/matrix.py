"""Experiment matrices as data: scenarios x arms x seeds at one budget, parsed from TOML.

A matrix file (see ``modbench/experiments/profiles/*.toml``) has the keys ``name``, ``description``,
``scenarios`` (names from the scenario files), optional ``arms`` (to keep only some arms),
``seeds``, a ``[budget]`` table (the fields of ``modbench.learn.agents.Budget``), an optional
``[arm_budget.ARM]`` table per arm whose budget differs (its fields replace the matrix budget's for
that arm: a cap of 100 epochs for DDPG+HER where the M-DDPG arms stop at 60, say), an optional
``[arm_seeds]`` table (``ARM = [seeds]``: the seeds of an arm whose seeds differ from ``seeds``) and
an optional ``[settings]`` table merged into every arm's settings, and an optional ``replays`` list:
results folders (relative to the matrix file) whose finished runs this matrix's runs replay, which
the report then compares row by row (``modbench.analysis.replay``). Everything is validated on
load: an unknown key, scenario, arm or a bad value is refused with the file, the key and the
choices.

A run's identity (``RunSpec.key``) is its scenario, arm, seed and a hash of its resolved config:
agent, task, budget, the settings as written and, where a setting names a file
(``FILE_SETTINGS``: ``decomposition = "my.toml"`` or ``"my.toml:NAME"``), the sha256 of that
file's content (``files`` in the config, present only when a file is named, so that the keys of
runs that name none are those they always had). Editing the file (a threshold, a comment) makes
its runs new runs. The key holds the file's name as written, never where it was found, so it
does not depend on where the matrix lives. Where it is found: a relative file named in a matrix
resolves against the folder of the file that writes the setting, as ``scenario_files`` do: the
matrix file for its ``[settings]`` and its own ``[scenario.NAME]`` arms, the scenario file for
the arms of a file ``scenario_files`` names (so a scenario file and the decompositions beside it
move together); the run is given that absolute path (``RunSpec.run_settings``). ``modbench
train --set decomposition=my.toml`` reads it from the current folder (``train_spec``).

A matrix's ``plugins`` (Python files relative to the matrix file, or dotted module names:
``modbench.experiments.plugins``) are imported before its scenarios are read, so that its arms may
name the agents and tasks they register. The sha256 of the plugins a run needs (those registering
its agent, its task or a task its settings name) is part of its key (``plugins`` in the config,
present only then: the runs of shipped agents on shipped tasks keep their keys), and the worker
that trains it imports them again (``RunSpec.load_plugins``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from modbench.core.budget import Budget
from modbench.core.decompose import decomposed, located, named_file
from modbench.core.errors import ModbenchError
from modbench.core.files import read_regular
from modbench.core.records import config_digest
from modbench.core.registry import task_spec
from modbench.core.validate import is_plain_name, is_seed, read_toml, refuse_duplicates, refuse_unknown_keys
from modbench.experiments.plugins import Plugin, load_plugins, load_recorded, serving
from modbench.experiments.scenarios import Arm, Scenario, load_scenarios, parse_scenarios
from modbench.experiments.store import MATRIX_FILE, is_results_folder
from modbench.learn.agents import make_agent, untransferred_settings

PROFILES = Path(__file__).resolve().parent / "profiles"
MATRIX_KEYS = {
    "name", "description", "scenarios", "scenario", "scenario_files", "arms", "seeds", "budget", "arm_budget",
    "settings", "arm_seeds", "replays", "plugins",
}  # fmt: skip
BUDGET_KEYS = {f.name for f in dataclasses.fields(Budget)}
#: Agent settings whose value may name a file, which a run's key then covers by its content. No
#: setting names the skills file (``modbench.mddpg.similarity.SKILLS_FILE``, shipped with the
#: package): it is not part of a key.
FILE_SETTINGS = ("decomposition",)


@dataclass(frozen=True)
class RunSpec:
    """One run of a matrix: an arm of a scenario, with one seed, at the matrix's budget."""

    scenario: str
    arm: str
    agent: str
    task: str
    seed: int
    budget: Budget
    settings: dict[str, Any] = field(default_factory=dict, hash=False)  # as written
    #: setting -> sha256 of the content of the file it names (``FILE_SETTINGS``): part of the key
    files: dict[str, str] = field(default_factory=dict, hash=False)
    #: setting -> its value with the file found (an absolute path): what the run is given, not
    #: part of the key (which must not depend on where the files live)
    located: dict[str, str] = field(default_factory=dict, hash=False)
    #: plugin (as written) -> sha256 of its content, for the plugins that register the run's agent or
    #: task (``modbench.experiments.plugins``): part of the key
    plugins: dict[str, str] = field(default_factory=dict, hash=False)
    #: plugin (as written) -> where the worker loads it from (a file's absolute path, or the module
    #: name), in loading order: not part of the key
    plugin_paths: dict[str, str] = field(default_factory=dict, hash=False)

    def config(self) -> dict[str, Any]:
        """What the key hashes and ``config.json`` records: ``files`` only when a file is named,
        ``plugins`` only when the run's agent or task comes from a plugin."""
        return {
            "scenario": self.scenario, "arm": self.arm, "agent": self.agent, "task": self.task,
            "seed": self.seed, "budget": self.budget.record(), "settings": self.settings,
            **({"files": dict(sorted(self.files.items()))} if self.files else {}),
            **({"plugins": dict(sorted(self.plugins.items()))} if self.plugins else {}),
        }  # fmt: skip

    def load_plugins(self) -> None:
        """Import the run's plugins (in a spawned worker, before its agent and task are made);
        ``ModbenchError`` if one's content is no longer what the key records."""
        load_recorded(self.plugin_paths, self.plugins, self.key)

    @property
    def key(self) -> str:
        """Deterministic run id: scenario, arm, seed and a hash of the resolved config."""
        return f"{self.scenario}.{self.arm}.seed{self.seed}.{config_digest(self.config())}"

    @property
    def run_settings(self) -> dict[str, Any]:
        """The settings the agent is made with: as written, the files they name found."""
        return {**self.settings, **self.located}

    def refuse_changed_files(self) -> None:
        """``ModbenchError`` if a file the settings name has changed since the key was made (it
        would train on content the key does not record): run the matrix again for the new key."""
        for setting, digest in self.files.items():
            value = str(self.run_settings[setting])
            where = f"{self.key}: {setting} {self.settings[setting]!r}"
            try:
                now = _file_digest(value)
            except ModbenchError as error:
                raise ModbenchError(f"{where}: {error}") from None
            if now != digest:
                raise ModbenchError(
                    f"{where}: {_file_of(value)} changed since the run's key was made from its content; "
                    "start the run again (the edited file gives it a new key)"
                )


@dataclass(frozen=True)
class ArmFiles:
    """The files the settings of one arm name: each setting's sha256 and located value (``RunSpec``)."""

    sha256: dict[str, str] = field(default_factory=dict)
    located: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Matrix:
    """Scenarios x their arms x seeds, each run at the matrix's budget unless its arm has its own."""

    name: str  # the default results folder is results/NAME
    description: str
    scenarios: tuple[Scenario, ...]
    seeds: tuple[int, ...]  # every arm runs once per seed
    budget: Budget
    arms: tuple[str, ...] | None = None  # which arms of the scenarios run, in this order (None: all)
    settings: dict[str, Any] = field(default_factory=dict, hash=False)  # merged into every arm's settings
    arm_budgets: dict[str, Budget] = field(default_factory=dict, hash=False)  # arm name -> its own budget
    #: (scenario, arm) -> the files its settings name (``check_file_setting``); absent: none
    files: dict[tuple[str, str], ArmFiles] = field(default_factory=dict, hash=False)
    arm_seeds: dict[str, tuple[int, ...]] = field(default_factory=dict, hash=False)  # arm -> its own seeds
    #: results folders (absolute paths) whose runs this matrix replays: the report compares them
    replays: tuple[str, ...] = ()
    #: the plugins the matrix names (its ``plugins`` key, then ``--plugin``), loaded
    plugins: tuple[Plugin, ...] = ()

    def budget_of(self, arm: str) -> Budget:
        return self.arm_budgets.get(arm, self.budget)

    def seeds_of(self, arm: str) -> tuple[int, ...]:
        return self.arm_seeds.get(arm, self.seeds)

    def runs(self) -> list[RunSpec]:
        """Every run: scenario by scenario, arms in the order of ``arms`` when the matrix names them
        (else the scenario's), seeds innermost."""
        out = []
        for scenario in self.scenarios:
            order = self.arms
            arms = [a for a in scenario.arms if order is None or a.name in order]
            if order is not None:
                arms.sort(key=lambda a: order.index(a.name))
            for arm in arms:
                settings = {**self.settings, **arm.settings}
                files = self.files.get((scenario.name, arm.name), ArmFiles())
                plugins = serving(self.plugins, arm.agent, scenario.target, settings)
                for seed in self.seeds_of(arm.name):
                    out.append(
                        RunSpec(
                            scenario.name,
                            arm.name,
                            arm.agent,
                            scenario.target,
                            seed,
                            self.budget_of(arm.name),
                            settings,
                            files.sha256,
                            files.located,
                            {p.name: p.sha256 for p in plugins},
                            {p.name: p.where for p in plugins},
                        )  # fmt: skip
                    )
        return out

    def manifest(self) -> dict[str, Any]:
        """What a results folder was meant to hold (``matrix.json``): the report compares it with
        the finished runs, so that a missing run is named instead of silently averaged away."""
        return {
            "name": self.name,
            "description": self.description,
            "seeds": list(self.seeds),
            "budget": self.budget.record(),
            **({"arm_budget": {a: b.record() for a, b in self.arm_budgets.items()}} if self.arm_budgets
               else {}),
            **({"arm_seeds": {a: list(s) for a, s in self.arm_seeds.items()}} if self.arm_seeds else {}),
            **({"replays": list(self.replays)} if self.replays else {}),
            "scenarios": [self._scenario_record(s) for s in self.scenarios],
            "runs": [{"key": r.key, "scenario": r.scenario, "arm": r.arm, "seed": r.seed}
                     for r in self.runs()],
        }  # fmt: skip

    def _scenario_record(self, scenario: Scenario) -> dict[str, Any]:
        """A scenario as the matrix runs it: its arms in the matrix, and the reference and compared
        pairs among them (a declared reference the matrix leaves out gives way to the DDPG+HER arm)."""
        arms = [a for a in scenario.arms if self.arms is None or a.name in self.arms]
        names = {a.name for a in arms}
        pairs = [list(p) for p in scenario.compare if set(p) <= names]
        return {
            "name": scenario.name, "description": scenario.description, "target": scenario.target,
            "arms": [{"name": a.name, "agent": a.agent, **({"twin": a.twin} if a.twin else {})}
                     for a in arms],
            **({"thesis": scenario.thesis.record()} if scenario.thesis else {}),
            **({"reference": scenario.reference} if scenario.reference in names else {}),
            **({"compare": pairs} if pairs else {}),
        }  # fmt: skip

    def with_arms(self, arms: list[str]) -> Matrix:
        """The same matrix keeping only ``arms`` (names of its scenarios' arms)."""
        valid = sorted(
            {a.name for s in self.scenarios for a in s.arms if self.arms is None or a.name in self.arms}
        )
        self._refuse_unknown("arm", arms, valid)
        return dataclasses.replace(self, arms=tuple(arms))

    def with_scenarios(self, names: list[str]) -> Matrix:
        """The same matrix keeping only the scenarios ``names``, in the matrix's order."""
        self._refuse_unknown("scenario", names, [s.name for s in self.scenarios])
        return dataclasses.replace(self, scenarios=tuple(s for s in self.scenarios if s.name in names))

    def with_settings(self, overrides: dict[str, Any], where: str = "--set") -> Matrix:
        """The same matrix with agent settings overridden (``modbench run --set``): a key ``KEY`` is
        set for every arm, ``ARM.KEY`` for the arm(s) of that name only (over ``KEY``); both win over
        the arm's own settings and the matrix's ``[settings]``. They are part of the runs' settings,
        hence of ``config.json`` and the run keys (no overrides: the same matrix, the same keys). A
        file a ``FILE_SETTINGS`` override names is found against the current folder, as
        ``modbench train --set`` finds it. Checked as a matrix file's settings are on load: an
        unknown arm or setting or a bad value is one ``ModbenchError`` line naming ``where``."""
        if not overrides:
            return self
        every: dict[str, Any] = {}
        per_arm: dict[str, dict[str, Any]] = {}
        for key, value in overrides.items():
            named, _, setting = key.rpartition(".")  # setting names have no dots; arm names may
            if not setting or (not named and key.startswith(".")):
                raise ModbenchError(f"{where}: {key!r}: expected KEY=VALUE or ARM.KEY=VALUE")
            (per_arm.setdefault(named, {}) if named else every)[setting] = value
        runs = sorted(
            {a.name for s in self.scenarios for a in s.arms if self.arms is None or a.name in self.arms}
        )
        unknown = [a for a in per_arm if a not in runs]
        if unknown:
            shown = ", ".join(runs)
            raise ModbenchError(f"{where}: unknown arm(s) {unknown}; matrix {self.name} runs: {shown}")
        files = dict(self.files)
        scenarios = []
        for scenario in self.scenarios:
            arms = []
            for arm in scenario.arms:
                given = {**every, **per_arm.get(arm.name, {})}
                arm_where = f"{where}: scenario {scenario.name}, arm {arm.name}"
                found = files.get((scenario.name, arm.name), ArmFiles())
                for setting in FILE_SETTINGS:
                    if setting in given:
                        checked = check_file_setting(
                            scenario.target, setting, given[setting], Path.cwd(), arm_where
                        )
                        sha256 = {k: v for k, v in found.sha256.items() if k != setting}
                        located = {k: v for k, v in found.located.items() if k != setting}
                        if checked is not None:
                            sha256[setting], located[setting] = checked
                        found = ArmFiles(sha256, located)
                if found.sha256:
                    files[(scenario.name, arm.name)] = found
                else:
                    files.pop((scenario.name, arm.name), None)
                arm = dataclasses.replace(arm, settings={**arm.settings, **given})
                if self.arms is None or arm.name in self.arms:
                    _check_settings(arm, self.settings, found, arm_where)
                arms.append(arm)
            scenarios.append(dataclasses.replace(scenario, arms=tuple(arms)))
        return dataclasses.replace(self, scenarios=tuple(scenarios), files=files)

    def _refuse_unknown(self, kind: str, names: list[str], valid: list[str]) -> None:
        """One line naming those of ``names`` that are not ``valid`` (names of this matrix's ``kind``)."""
        unknown = [n for n in names if n not in valid]
        if unknown:
            known = ", ".join(valid)
            raise ModbenchError(f"matrix {self.name}: unknown {kind}(s) {unknown}; it has: {known}")

    def without_transfer(self) -> Matrix:
        """The same matrix with every arm learning from scratch (each agent's
        ``Agent.untransferred`` settings): what the regression gate must catch as a regression."""
        scenarios = tuple(
            dataclasses.replace(
                s,
                arms=tuple(
                    dataclasses.replace(a, settings=untransferred_settings(a.agent, a.settings))
                    for a in s.arms
                ),
            )
            for s in self.scenarios
        )  # fmt: skip
        return dataclasses.replace(self, scenarios=scenarios)


def resolve_matrix_path(name_or_path: str) -> Path:
    """A matrix file, or the name of a shipped profile (``smoke``, ...)."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        return path
    profile = PROFILES / f"{name_or_path}.toml"
    if not profile.exists():
        choices = ", ".join(sorted(p.stem for p in PROFILES.glob("*.toml")))
        raise ModbenchError(f"no matrix file or profile {name_or_path!r}; profiles: {choices}")
    return profile


def train_spec(
    agent: str,
    settings: dict[str, Any],
    task: str,
    budget: Budget,
    seed: int,
    plugins: tuple[Plugin, ...] = (),
) -> RunSpec:
    """The one-run matrix of ``modbench train``: scenario the task's name, arm the agent. A file a
    setting names is read from the current folder; its content is part of the key, as is that of
    the ``plugins`` (``--plugin``, loaded) that register the agent or the task."""
    files = {}
    for setting in FILE_SETTINGS:
        value = settings.get(setting)
        if isinstance(value, str):  # another type: the agent's settings check says what it takes
            found = check_file_setting(task, setting, value, Path.cwd(), "train --set")
            if found is not None:
                files[setting] = found[0]
    used = serving(plugins, agent, task, settings)
    return RunSpec(
        task.split("/")[-1], agent, agent, task, seed, budget, settings, files, {},
        {p.name: p.sha256 for p in used}, {p.name: p.where for p in used},
    )  # fmt: skip


def with_plugins(matrix: Matrix, plugins: tuple[Plugin, ...]) -> Matrix:
    """``matrix`` with the loaded ``plugins`` (``--plugin``) after its own; a plugin it names
    already (the same file or module) is not added twice."""
    known = {p.where for p in matrix.plugins}
    added = tuple(p for p in plugins if p.where not in known)
    return dataclasses.replace(matrix, plugins=matrix.plugins + added)


def check_file_setting(
    task: str, setting: str, value: Any, folder: Path, where: str
) -> tuple[str, str] | None:
    """Check ``value`` of the ``FILE_SETTINGS`` entry ``setting`` for ``task`` (a decomposition: a
    shipped name, or a file holding a decomposition of the task, relative paths found against
    ``folder``); for a file, its content's sha256 and the value with the file's absolute path.
    Errors are one line naming ``where``, the setting and its value as written."""
    if not isinstance(value, str):
        raise ModbenchError(
            f"{where}: {setting} must be a string (a shipped name, FILE.toml or FILE.toml:NAME), "
            f"got {value!r}"
        )
    try:
        found = located(value, folder)
        digest = None if named_file(found) is None else _file_digest(found)
        decomposed(task_spec(task), found)
    except ModbenchError as error:
        raise ModbenchError(f"{where}: {setting} {value!r}: {error}") from None
    return None if digest is None else (digest, found)


def _file_of(choice: str) -> Path:
    """The absolute path of the file ``choice`` names (a file-naming value: ``named_file``)."""
    named = named_file(choice)
    assert named is not None
    return Path(os.path.abspath(named[0]))


def _file_digest(choice: str) -> str:
    """The sha256 of the content of the regular file that ``choice`` names; ``ModbenchError``
    naming its absolute path if it cannot be read (a FIFO or a folder is refused, not read)."""
    path = _file_of(choice)
    try:
        return hashlib.sha256(read_regular(path)).hexdigest()
    except OSError as error:
        reason = error.strerror or error
        raise ModbenchError(f"cannot read the decomposition file {path} ({reason})") from None


def load_matrix(name_or_path: str) -> Matrix:
    path = resolve_matrix_path(name_or_path)
    data = read_toml(path, "matrix")
    data.setdefault("name", path.stem)
    return matrix_from_table(data, str(path), base=path.parent)


def scenario_matrix(scenario: str, seeds: list[int], budget: dict[str, Any]) -> Matrix:
    """The in-memory matrix of ``modbench run --scenario``: every arm of one shipped scenario, the
    given seeds and budget fields (the others at ``Budget``'s defaults); named after the scenario."""
    return matrix_from_table(
        {"name": scenario, "scenarios": [scenario], "seeds": seeds, "budget": budget}, "--scenario"
    )


def matrix_from_table(data: dict[str, Any], where: str, base: Path | None = None) -> Matrix:
    """A matrix from its table (a matrix file's TOML, or one made in memory); errors name ``where``.

    Its scenarios are the shipped ones, those of the files ``scenario_files`` names (relative to
    ``base``, the matrix file's folder; default the current folder) and its own ``[scenario.NAME]``
    tables; ``scenarios`` picks among them (default: the matrix's own and its files'). A name may
    be defined once.

    A file an arm's settings name (``FILE_SETTINGS``) is found against the folder of the file that
    writes the setting: ``base`` for the matrix's ``[settings]`` and its own ``[scenario.NAME]``
    arms, the scenario file's folder for the arms of a ``scenario_files`` file (``Arm.base``). It
    is read and hashed here, once (``Matrix.files``); a missing or unreadable file, a file that is
    not a decomposition file, a name it lacks or a value that is not a string is refused with one
    line naming ``where``, the scenario, the arm and the setting."""
    refuse_unknown_keys(data, MATRIX_KEYS, where)
    base = base or Path.cwd()
    plugins = load_plugins(data.get("plugins", []), base, f"{where}: plugins")  # before their names are used
    scenarios = _picked_scenarios(data, where, base)
    arms = _picked_arms(data.get("arms"), where, scenarios)
    seeds = _seeds(data.get("seeds", [0]), f"{where}: seeds")
    name = data.get("name")
    if not isinstance(name, str) or not is_plain_name(name):  # it names the results folder: never a path
        raise ModbenchError(
            f"{where}: name must be a plain name (letters, digits, '_', '.', '-'; it names the results "
            f"folder results/NAME), got {name!r}"
        )
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ModbenchError(f"{where}: description: must be a string, got {description!r}")
    budget_table = data.get("budget", {})
    budget = _budget(budget_table, f"{where}: budget")
    all_arms = sorted({a.name for s in scenarios for a in s.arms})
    arm_budgets = _arm_budgets(data.get("arm_budget", {}), budget_table, where, all_arms)
    arm_seeds = _arm_seeds(data.get("arm_seeds", {}), where, all_arms)
    settings = data.get("settings", {})
    if not isinstance(settings, dict):
        raise ModbenchError(f"{where}: settings must be a table")
    files = _arm_files(scenarios, arms, settings, where, base)
    replays = _replays(data.get("replays", []), f"{where}: replays", base)
    return Matrix(
        name, description, scenarios, tuple(seeds), budget, arms, settings, arm_budgets,
        files, arm_seeds, replays, plugins,
    )  # fmt: skip


def _picked_scenarios(data: dict[str, Any], where: str, base: Path) -> tuple[Scenario, ...]:
    """The scenarios ``scenarios`` picks among the shipped ones and the matrix's own (its default)."""
    known = load_scenarios()
    own = _own_scenarios(data, where, base, known)
    known = {**known, **own}
    names = data.get("scenarios", list(own))
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise ModbenchError(f"{where}: scenarios must be a non-empty list; choose from: {', '.join(known)}")
    for name in names:
        if name not in known:
            raise ModbenchError(
                f"{where}: scenarios: unknown scenario {name!r}; choose from: {', '.join(known)}"
            )
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ModbenchError(
            f"{where}: scenarios: {repeated} listed more than once (each is run once per seed)"
        )
    return tuple(known[n] for n in names)


def _picked_arms(arms: Any, where: str, scenarios: tuple[Scenario, ...]) -> tuple[str, ...] | None:
    """The arms ``arms`` keeps, in its order (None: every arm of the scenarios)."""
    if arms is None:
        return None
    if not isinstance(arms, list) or not arms or not all(isinstance(a, str) for a in arms):
        raise ModbenchError(f"{where}: arms must be a non-empty list of arm names, got {arms!r}")
    valid = sorted({a.name for s in scenarios for a in s.arms})
    bad = [a for a in arms if a not in valid]
    if bad:
        raise ModbenchError(f"{where}: arms: unknown arm(s) {bad}; the scenarios have: {', '.join(valid)}")
    refuse_duplicates(arms, f"{where}: arms", "arm")  # an arm runs once per seed
    return tuple(arms)


def _arm_budgets(arm_tables: Any, budget_table: Any, where: str, all_arms: list[str]) -> dict[str, Budget]:
    """The ``[arm_budget.ARM]`` tables: each arm's budget, its fields over the matrix budget's."""
    if not isinstance(arm_tables, dict):
        raise ModbenchError(f"{where}: arm_budget must be a table of [arm_budget.ARM] tables")
    arm_budgets = {}
    for arm, table in arm_tables.items():
        if arm not in all_arms:
            raise ModbenchError(
                f"{where}: arm_budget: unknown arm {arm!r}; the scenarios have: {', '.join(all_arms)}"
            )
        if not isinstance(table, dict):
            raise ModbenchError(f"{where}: arm_budget.{arm} must be a table of budget fields")
        arm_budgets[arm] = _budget({**budget_table, **table}, f"{where}: arm_budget.{arm}")
    return arm_budgets


def _arm_seeds(seed_tables: Any, where: str, all_arms: list[str]) -> dict[str, tuple[int, ...]]:
    """The ``[arm_seeds]`` table: the seeds of each arm whose seeds differ from ``seeds``."""
    if not isinstance(seed_tables, dict):
        raise ModbenchError(f"{where}: arm_seeds must be a table of ARM = [seeds]")
    arm_seeds = {}
    for arm, listed in seed_tables.items():
        if arm not in all_arms:
            raise ModbenchError(
                f"{where}: arm_seeds: unknown arm {arm!r}; the scenarios have: {', '.join(all_arms)}"
            )
        arm_seeds[arm] = _seeds(listed, f"{where}: arm_seeds.{arm}")
    return arm_seeds


def _arm_files(
    scenarios: tuple[Scenario, ...],
    arms: tuple[str, ...] | None,
    settings: dict[str, Any],
    where: str,
    base: Path,
) -> dict[tuple[str, str], ArmFiles]:
    """The files each arm's settings name (``Matrix.files``), read and hashed once; the arms the
    matrix runs are made with their settings, so that a bad one is refused before anything runs."""
    files = {}
    for scenario in scenarios:  # a bad decomposition or file is refused before anything runs
        for arm in scenario.arms:
            found = ArmFiles()
            for setting in FILE_SETTINGS:
                if setting in arm.settings:  # relative to the file declaring the arm
                    value, folder, origin = arm.settings[setting], arm.base or base, ""
                elif setting in settings:  # relative to the matrix file
                    value, folder, origin = settings[setting], base, " ([settings])"
                else:
                    continue
                arm_where = f"{where}: scenario {scenario.name}, arm {arm.name}{origin}"
                checked = check_file_setting(scenario.target, setting, value, folder, arm_where)
                if checked is not None:
                    found.sha256[setting], found.located[setting] = checked
            if found.sha256:
                files[(scenario.name, arm.name)] = found
            if arms is None or arm.name in arms:  # the arms the matrix runs: made with these settings
                _check_settings(arm, settings, found, f"{where}: scenario {scenario.name}, arm {arm.name}")
    return files


def _replays(folders: Any, where: str, base: Path) -> tuple[str, ...]:
    """The absolute paths of the results folders ``replays`` names (relative ones found against
    ``base``); each must hold a ``matrix.json`` (the runs it was meant to hold) or finished runs."""
    if not isinstance(folders, list) or not all(isinstance(f, str) and f for f in folders):
        raise ModbenchError(f"{where} must be a list of results folders (relative to the matrix file)")
    refuse_duplicates(folders, where, "folder")
    found = []
    for folder in folders:
        path = Path(os.path.abspath(base / folder))
        if not is_results_folder(path):
            raise ModbenchError(
                f"{where}: {folder!r} ({path}) is not a results folder (neither {MATRIX_FILE} nor a finished "
                "run, which 'modbench run' writes)"
            )
        found.append(str(path))
    return tuple(found)


def _check_settings(arm: Arm, settings: dict[str, Any], files: ArmFiles, where: str) -> None:
    """Make the arm's agent with its settings (the matrix's ``[settings]`` merged in, as its runs
    get them), so that an unknown setting or a bad value is refused on load, in one line naming
    ``where`` and whether the arm's own settings or the matrix's ``[settings]`` hold it, instead of
    failing each run."""
    try:
        make_agent(arm.agent, **{**settings, **arm.settings, **files.located})
    except ModbenchError as merged:
        located = {k: v for k, v in files.located.items() if k in arm.settings}
        try:
            make_agent(arm.agent, **{**arm.settings, **located})
        except ModbenchError as own:
            raise ModbenchError(f"{where}: settings: {own}") from None
        raise ModbenchError(f"{where} ([settings]): {merged}") from None


def _seeds(seeds: Any, where: str) -> tuple[int, ...]:
    if not isinstance(seeds, list) or not seeds or not all(is_seed(s) for s in seeds):
        raise ModbenchError(f"{where} must be a non-empty list of integers in [0, 2**63 - 1], got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise ModbenchError(f"{where}: {seeds!r} repeats a seed (a repeated run is not another seed)")
    return tuple(seeds)


def _own_scenarios(
    data: dict[str, Any], where: str, base: Path, shipped: dict[str, Scenario]
) -> dict[str, Scenario]:
    """The scenarios a matrix brings: from its ``scenario_files`` and its ``[scenario.NAME]`` tables."""
    files = data.get("scenario_files", [])
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        raise ModbenchError(f"{where}: scenario_files must be a list of paths (relative to the matrix file)")
    found: dict[str, tuple[Scenario, str]] = {}
    sources = [(str(base / f), load_scenarios(base / f)) for f in files]
    sources.append((f"{where}: scenario", parse_scenarios(data.get("scenario", {}), where, base)))
    for source, scenarios in sources:
        for name, scenario in scenarios.items():
            if name in shipped:
                raise ModbenchError(
                    f"{source}: scenario {name!r} is a shipped scenario's name; give yours another"
                )
            if name in found:
                raise ModbenchError(f"{source}: scenario {name!r} is already defined in {found[name][1]}")
            found[name] = (scenario, source)
    return {name: scenario for name, (scenario, _) in found.items()}


def _budget(table: Any, where: str) -> Budget:
    if not isinstance(table, dict):
        raise ModbenchError(f"{where} must be a table")
    refuse_unknown_keys(table, BUDGET_KEYS, where)
    try:
        budget = Budget(**table)
    except ModbenchError as error:  # "budget: epochs: ...": where names the budget already
        raise ModbenchError(f"{where}: {str(error).removeprefix('budget: ')}") from None
    if budget.epochs < 1:  # 0 (the evaluation before training alone) is for the Python API
        raise ModbenchError(f"{where}: epochs must be an integer >= 1 (a matrix trains), got {budget.epochs}")
    if "stop_window" in table and budget.stop_at_success is None:
        raise ModbenchError(
            f"{where}: stop_window needs stop_at_success (the rate the window's mean is compared with)"
        )
    return budget
