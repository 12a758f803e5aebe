"""Declarations of tasks and their modules: plain frozen data, validated on creation.

A task is decomposed into modules (thesis section 4.1): sub-tasks with their own sub-goal and
success test. A directed graph over the modules (thesis: reach -> manipulate) says which module
hands control to which; each module names the condition that hands control on.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import asdict, dataclass, field
from typing import Any

from modbench.core.conditions import BUILTIN_HANDOVERS, BUILTIN_SUBGOALS, Condition, declare_builtins, lookup
from modbench.core.errors import SpecError, UnknownNameError
from modbench.core.features import CANONICAL_FEATURES, FEATURES_BY_NAME, check_feature_names

#: Hex characters of ``TaskSpec.modules_digest`` shown and compared.
DIGEST_CHARS = 8
#: Where a module's sub-goal comes from (functions in ``modbench.core.modules``).
SUBGOAL_SOURCES: dict[str, str] = {
    "task_goal": "the task's desired goal",
    "object_pos": "the object's current position",
    "behind_object": "the point 0.06 m behind the object on the line from the goal through it",
    **{name: c.description for name, c in BUILTIN_SUBGOALS.items()},
}
#: The canonical features each built-in sub-goal reads (a user's: ``modbench.core.conditions``).
SUBGOAL_FEATURES: dict[str, tuple[str, ...]] = {
    "task_goal": (),
    "object_pos": ("object_pos",),
    "behind_object": ("object_pos",),
    **{name: c.features for name, c in BUILTIN_SUBGOALS.items()},
}
#: Conditions on which an active module hands control to its successor.
HANDOVER_CONDITIONS: dict[str, str] = {
    "subgoal_reached": "the module's achieved goal is within handover_threshold of its sub-goal",
    "object_between_fingers": (
        "the object is horizontally within half the finger span (gripper_state summed) of the "
        "gripper centre and within handover_threshold of it vertically"
    ),
    **{name: c.description for name, c in BUILTIN_HANDOVERS.items()},
}
#: The canonical features each hand-over condition (and the hand-back) reads from the observation.
CONDITION_FEATURES: dict[str, tuple[str, ...]] = {
    "subgoal_reached": (),
    "object_between_fingers": ("object_rel_pos", "gripper_state"),
    "handback": ("object_rel_pos",),
    **{name: c.features for name, c in BUILTIN_HANDOVERS.items()},
}
declare_builtins("subgoal", SUBGOAL_SOURCES)
declare_builtins("handover", HANDOVER_CONDITIONS)
#: ``ModuleSpec`` fields left out of ``TaskSpec.modules_digest`` while at their default (None), so
#: that the digests of the decompositions written before them stay what they were.
DIGEST_OPTIONAL_FIELDS = ("subgoal_height",)


@dataclass(frozen=True)
class ModuleSpec:
    """One module of a task.

    name: unique within the task (``reach_object``); skill: what similarity compares across tasks
    (``reach``); features: the canonical features the module's learner observes; achieved: the
    3-dim canonical feature the module moves to its sub-goal; subgoal: a key of
    ``SUBGOAL_SOURCES``, a registered name or a function by reference (``modbench.core.conditions``);
    success_threshold: distance (m) under which the module succeeded;
    handover / handover_threshold: when control passes to the next module (ignored for a module
    without successor); a key of ``HANDOVER_CONDITIONS``, a registered name or a reference;
    subgoal_height: the height (m) above the table of ``above_object`` (default 0.10), also given
    to a user's sub-goal; handback_threshold / handback_steps: if set, control returns to the
    module's predecessor once the object has been farther than handback_threshold (m) from the
    gripper for handback_steps consecutive steps (the manipulation module lost the object).
    """

    name: str
    skill: str
    features: tuple[str, ...]
    achieved: str
    subgoal: str
    success_threshold: float = 0.05
    handover: str = "subgoal_reached"
    handover_threshold: float = 0.05
    handback_threshold: float | None = None
    handback_steps: int = 5
    subgoal_height: float | None = None

    def __post_init__(self) -> None:
        where = f"module {self.name!r}"
        check_feature_names(self.features, where)
        if FEATURES_BY_NAME.get(self.achieved) is None or FEATURES_BY_NAME[self.achieved].size != 3:
            raise SpecError(f"{where}: achieved must be a 3-dim canonical feature, got {self.achieved!r}")
        if not isinstance(self.subgoal, str):
            raise SpecError(f"{where}: subgoal must be a name, got {self.subgoal!r}")
        if not isinstance(self.handover, str):
            raise SpecError(f"{where}: handover must be a name, got {self.handover!r}")
        self.subgoal_function()  # unknown names refused here, listing the choices
        self.handover_function()
        if self.subgoal_height is not None:
            if isinstance(self.subgoal_height, bool) or not isinstance(self.subgoal_height, int | float):
                raise SpecError(f"{where}: subgoal_height must be a number (m), got {self.subgoal_height!r}")
            if self.subgoal in SUBGOAL_FEATURES and self.subgoal != "above_object":
                raise SpecError(
                    f"{where}: subgoal_height is read only by above_object and a user's sub-goal, "
                    f"not by {self.subgoal!r}"
                )
        thresholds = (self.success_threshold, self.handover_threshold, self.handback_threshold or 1.0)
        if not all(isinstance(t, int | float) and t > 0 for t in thresholds):
            raise SpecError(f"{where}: thresholds must be positive numbers")
        if not isinstance(self.handback_steps, int) or self.handback_steps < 1:
            raise SpecError(f"{where}: handback_steps must be an integer >= 1")

    def subgoal_function(self) -> Condition | None:
        """The function computing the sub-goal; None for the original built-ins (in ``core.modules``)."""
        if self.subgoal in SUBGOAL_FEATURES and self.subgoal not in BUILTIN_SUBGOALS:
            return None
        where, choices = f"module {self.name!r}", list(SUBGOAL_SOURCES)
        return lookup("subgoal", self.subgoal, BUILTIN_SUBGOALS, where, choices)

    def handover_function(self) -> Condition | None:
        """The function testing the hand-over, None for the original built-ins (``modbench.core.modules``)."""
        if self.handover in CONDITION_FEATURES and self.handover not in BUILTIN_HANDOVERS:
            return None
        where, choices = f"module {self.name!r}", list(HANDOVER_CONDITIONS)
        return lookup("handover", self.handover, BUILTIN_HANDOVERS, where, choices)

    @property
    def condition_features(self) -> tuple[str, ...]:
        """Canonical features its sub-goal, hand-over and hand-back conditions read (beyond its own)."""
        back = CONDITION_FEATURES["handback"] if self.handback_threshold is not None else ()
        subgoal, handover = self.subgoal_function(), self.handover_function()
        goal = SUBGOAL_FEATURES[self.subgoal] if subgoal is None else subgoal.features
        hand = CONDITION_FEATURES[self.handover] if handover is None else handover.features
        return tuple(dict.fromkeys((*goal, *hand, *back)))

    @property
    def goal_dim(self) -> int:
        return 3


@dataclass(frozen=True)
class TaskSpec:
    """A registered task: identity, provenance, observation layout, modules and module graph.

    features: the canonical features, in canonical order, of ``observation``; edges: (from, to)
    module names; the module graph is a chain (each module has at most one successor), starting
    at ``modules[0]``; decomposition: the name of the decomposition the modules come from
    (``modbench.core.decompose``). reference_env / reference_kwargs: the simulator's own Gymnasium id that
    the adapter wraps (for overhead measurements), or None.
    """

    id: str
    simulator: str
    robot: str
    max_episode_steps: int
    features: tuple[str, ...]
    distance_threshold: float
    modules: tuple[ModuleSpec, ...]
    edges: tuple[tuple[str, str], ...] = ()
    decomposition: str = "centre"
    description: str = ""
    reference_env: str | None = None
    reference_kwargs: dict[str, Any] = field(default_factory=dict, hash=False, compare=False)

    def __post_init__(self) -> None:
        where = f"task {self.id!r}"
        check_feature_names(self.features, where)
        if self.max_episode_steps <= 0:
            raise SpecError(f"{where}: max_episode_steps must be positive")
        if not self.modules:
            raise SpecError(f"{where}: a task needs at least one module")
        names = [m.name for m in self.modules]
        if len(set(names)) != len(names):
            raise SpecError(f"{where}: repeated module name in {names}")
        for m in self.modules:
            missing = [f for f in (*m.features, m.achieved, *m.condition_features) if f not in self.features]
            if missing:
                raise SpecError(
                    f"{where}: module {m.name!r} uses feature(s) {missing} the task does not provide"
                )
        successors: dict[str, str] = {}
        for src, dst in self.edges:
            if src not in names or dst not in names:
                raise SpecError(f"{where}: edge {src!r} -> {dst!r} names an unknown module")
            if src in successors:
                raise SpecError(f"{where}: module {src!r} has two successors; the graph must be a chain")
            successors[src] = dst
        for m in self.modules:
            if m.handback_threshold is not None and m.name not in successors.values():
                raise SpecError(
                    f"{where}: module {m.name!r} has a hand-back but no predecessor to hand back to"
                )
        seen, node = {names[0]}, names[0]
        while node in successors:
            node = successors[node]
            if node in seen:
                raise SpecError(f"{where}: the module graph has a cycle through {node!r}")
            seen.add(node)
        if seen != set(names):
            raise SpecError(
                f"{where}: modules {sorted(set(names) - seen)} are not reachable from {names[0]!r}"
            )

    @property
    def module_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.modules)

    @property
    def modules_digest(self) -> str:
        """A short sha256 of the modules and their graph (not of the decomposition's name): two runs
        compare a module only when their tasks and digests are equal."""
        modules = [
            {k: v for k, v in asdict(m).items() if not (k in DIGEST_OPTIONAL_FIELDS and v is None)}
            for m in self.modules
        ]
        content = {"modules": modules, "edges": [list(e) for e in self.edges]}
        return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:DIGEST_CHARS]

    def module(self, name: str) -> ModuleSpec:
        for m in self.modules:
            if m.name == name:
                return m
        raise UnknownNameError(f"module of {self.id}", name, list(self.module_names))

    def successor(self, name: str) -> str | None:
        return dict(self.edges).get(name)

    def predecessor(self, name: str) -> str | None:
        return {b: a for a, b in self.edges}.get(name)


# --- feature sets of the arm tasks (what modbench.core.decompose's named feature sets refer to) --------

#: Every canonical feature (what a manipulation module observes).
ALL_FEATURES: tuple[str, ...] = tuple(f.name for f in CANONICAL_FEATURES)
#: The arm alone (what a reach task's observation holds).
ARM_FEATURES: tuple[str, ...] = ("ee_pos", "gripper_state", "ee_velp", "gripper_vel")
#: Reach modules observe the end-effector only: finger positions differ between tasks (blocked in
#: Fetch Reach and Push, free in PickAndPlace) and say nothing about where the hand is, so leaving
#: them out lets a reach module move between tasks, and simulators, unchanged.
REACH_FEATURES: tuple[str, ...] = ("ee_pos", "ee_velp")


def chain_edges(modules: tuple[ModuleSpec, ...]) -> tuple[tuple[str, str], ...]:
    """Each module hands over to the next: the thesis' reach -> manipulate graph."""
    return tuple((a.name, b.name) for a, b in itertools.pairwise(modules))
