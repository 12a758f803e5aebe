"""How similar a stored module is to a module of a new task, and whether its weights fit.

The descriptor score compares what the thesis' binary "similar" test leaves open: the simulator,
the skill (graded: ``skills.toml`` beside this module declares how related two skills are), the
observed canonical features, the sub-goal and achieved-goal kinds and the robot, each with a
weight (``WEIGHTS``). The simulator's weight is larger than all the others together: a module
learned in another simulator (whose features have other frames, scales and dynamics) always ranks
below every module of the target's own simulator. An optional probe (``modbench.mddpg.probe``,
which runs episodes) measures the zero-shot success of the stored actor on the target module; a
probed ranking sorts by the mean of the two (``with_probe``). Scoring here builds no environment.

``SCORING_VERSION`` names the scoring: change it whenever the score of a pair changes (a weight,
a part, how a part is graded, the shipped ``skills.toml``), so that a recorded similarity says
which scoring made it. M-DDPG records it beside every similarity it records (a run's
``run_info.json``, a saved module's ``initialized_from``). Versions:

- 1: the scoring described here (the first one recorded). A run that records no version was
  scored by the code of its own commit (its ``provenance.json``), which may score a pair
  differently: the campaign's Scenario 2 runs from Pick-and-Place record 0.85 for the pair that
  version 1 scores 0.925 (``behind``'s reach module and Pick-and-Place's stored ``reach_object``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from pathlib import Path

from modbench.core.errors import SpecError
from modbench.core.spec import ModuleSpec, TaskSpec
from modbench.core.validate import read_toml, refuse_unknown_keys
from modbench.mddpg.repository import ModuleDescriptor

#: Which scoring ``descriptor_similarity`` is: change it whenever the score of a pair changes.
SCORING_VERSION = 1
WEIGHTS = {
    "simulator": 0.55, "skill": 0.2, "features": 0.1, "subgoal": 0.075, "achieved": 0.05, "robot": 0.025,
}  # fmt: skip
assert WEIGHTS["simulator"] > sum(WEIGHTS.values()) - WEIGHTS["simulator"]

#: The shipped graded relatedness of skills.
SKILLS_FILE = Path(__file__).resolve().with_name("skills.toml")


@dataclass(frozen=True)
class SkillRelatedness:
    """How related two skills are, in [0, 1]: 1 for a skill and itself, 0 for a pair not declared."""

    pairs: dict[frozenset[str], float]

    def __call__(self, a: str, b: str) -> float:
        return 1.0 if a == b else self.pairs.get(frozenset((a, b)), 0.0)


def load_skill_relatedness(path: Path) -> SkillRelatedness:
    """The ``[[related]]`` tables of ``path`` (schema: ``skills.toml``), checked; errors name the table."""
    data = read_toml(path, "skill file", SpecError)
    refuse_unknown_keys(data, {"related"}, str(path), SpecError)
    tables = data.get("related", [])
    if not isinstance(tables, list):
        raise SpecError(f"{path}: related must be [[related]] tables")
    pairs: dict[frozenset[str], float] = {}
    for i, table in enumerate(tables):
        where = f"{path}: related[{i}]"
        if not isinstance(table, dict):
            raise SpecError(f"{where}: must be a table")
        refuse_unknown_keys(table, {"skills", "relatedness"}, where, SpecError)
        skills, value = table.get("skills"), table.get("relatedness")
        if not (
            isinstance(skills, list) and len(skills) == 2 and all(isinstance(s, str) and s for s in skills)
        ):
            raise SpecError(f"{where}: skills must be a list of two skill names, got {skills!r}")
        if skills[0] == skills[1]:
            raise SpecError(f"{where}: skills names {skills[0]!r} twice (a skill is always 1.0 to itself)")
        if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value <= 1:
            raise SpecError(f"{where}: relatedness must be a number in [0, 1], got {value!r}")
        pair = frozenset(skills)
        if pair in pairs:
            raise SpecError(f"{where}: the pair {sorted(pair)} is declared twice")
        pairs[pair] = float(value)
    return SkillRelatedness(pairs)


@functools.cache
def shipped_relatedness() -> SkillRelatedness:
    return load_skill_relatedness(SKILLS_FILE)


@dataclass(frozen=True)
class Match:
    descriptor: ModuleDescriptor
    score: float  # descriptor similarity in [0, 1] (with the probe, their mean)
    problems: tuple[str, ...]  # why its weights cannot initialize the target module; empty if they can
    probe_success: float | None = None

    @property
    def compatible(self) -> bool:
        return not self.problems


def descriptor_similarity(
    task: TaskSpec, module: ModuleSpec, stored: ModuleDescriptor, skills: SkillRelatedness | None = None
) -> float:
    """The weighted sum of ``WEIGHTS``' parts, in [0, 1]; ``skills`` defaults to the shipped relatedness."""
    target_features, stored_features = set(module.features), set(stored.features)
    jaccard = len(target_features & stored_features) / max(1, len(target_features | stored_features))
    parts = {
        "simulator": float(task.simulator == stored.simulator),
        "skill": (skills or shipped_relatedness())(module.skill, stored.skill),
        "features": jaccard,
        # the same sub-goal met the same way; half as similar when only the sub-goal agrees
        "subgoal": float(module.subgoal == stored.subgoal)
        * (
            1.0
            if (module.handover, module.handover_threshold) == (stored.handover, stored.handover_threshold)
            else 0.5
        ),
        "achieved": float(module.achieved == stored.achieved),
        "robot": float(task.robot == stored.robot),
    }
    return sum(WEIGHTS[k] * v for k, v in parts.items())


def compatibility_problems(
    module: ModuleSpec, obs_dim: int, hidden: tuple[int, ...], stored: ModuleDescriptor
) -> tuple[str, ...]:
    problems = []
    if stored.skill != module.skill:
        problems.append(f"skill {stored.skill!r} is not {module.skill!r}")
    if stored.features != module.features or stored.obs_dim != obs_dim:
        problems.append(
            f"observes {list(stored.features)} ({stored.obs_dim}) not {list(module.features)} ({obs_dim})"
        )
    if stored.goal_dim != module.goal_dim or stored.action_dim != 4:
        problems.append(f"goal/action dims {stored.goal_dim}/{stored.action_dim} differ")
    if tuple(stored.hidden) != tuple(hidden):
        problems.append(f"hidden layers {list(stored.hidden)} are not {list(hidden)}")
    return tuple(problems)


def rank(
    task: TaskSpec, module: ModuleSpec, obs_dim: int, hidden: tuple[int, ...], stored: list[ModuleDescriptor]
) -> list[Match]:
    """Stored modules of *other* tasks, most similar first (a task never transfers from itself)."""
    matches = [
        Match(d, descriptor_similarity(task, module, d), compatibility_problems(module, obs_dim, hidden, d))
        for d in stored
        if d.task != task.id
    ]
    return sorted(matches, key=lambda m: (-m.score, m.descriptor.id))


def with_probe(match: Match, success: float) -> Match:
    """``match`` with the probe folded in: its score becomes the mean of the descriptor similarity
    and the zero-shot success (what ``rank`` sorts a probed list by)."""
    return replace(match, score=(match.score + success) / 2, probe_success=success)


def probed_ranking(matches: list[Match], successes: list[float]) -> list[Match]:
    """``matches`` with their probes folded in (``with_probe``), most similar first."""
    folded = [with_probe(m, s) for m, s in zip(matches, successes, strict=True)]
    return sorted(folded, key=lambda m: (-m.score, m.descriptor.id))
