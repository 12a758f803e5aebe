"""M-DDPG (thesis section 4.2): one DDPG+HER learner per module, initialized from the repository.

Each module of the task gets its own learner (actor, critic, targets, optimizers, HER buffer) on
its own view: its observed features, its achieved goal and its sub-goal. The module graph
decides which module acts at each step; each learner learns from the segments in which its
module acted, relabelling goals within those segments. Before training, every module may start
from stored modules (``transfer``):

- ``none``: random initialization (M-DDPG from scratch);
- ``hard``: copy the most similar compatible module of another task (the thesis' hard copy);
- ``soft``: combine the ``soft_k`` most similar compatible ones, weighted by similarity, either by
  distillation (``soft_method="distill"``: a fresh actor and critic regress their weighted outputs)
  or by parameter averaging (``soft_method="average"``);
- ``sources={"module": "task:module"}``: use that stored module for that module, whatever the mode
  (the thesis' scenarios name their sources).

``decomposition`` picks the task's modules (``modbench.core.decompose``: a shipped name such as
``centre`` or ``behind``, or a file); ``frozen`` names modules that act but never learn (a
transferred reach module kept as it was stored), which separates what transfer gives from what
fine-tuning the transferred module adds.

Incompatible sources (another skill, other features or shapes) are refused unless ``force``, which
copies the parameters whose shapes fit and leaves the rest random. After training, the modules
can be written back to a repository (``save_to``).
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from modbench.core.decompose import DEFAULT as DEFAULT_DECOMPOSITION
from modbench.core.decompose import decomposed, register_skills
from modbench.core.episodes import Episode
from modbench.core.errors import ModbenchError
from modbench.core.features import ACTION_DIM
from modbench.core.modules import Composer, ModuleView
from modbench.core.provenance import VERSION, git_commit
from modbench.core.registry import task_spec
from modbench.core.spec import TaskSpec
from modbench.core.validate import refuse_duplicates
from modbench.learn.agents import Budget, EvalPoint, TargetRun, register_agent
from modbench.learn.base import AgentSettings, LearnerAgent
from modbench.learn.ddpg import (
    DDPGLearner,
    average_tensors,
    distill_tensors,
    learner_tensors,
    load_learner_tensors,
)
from modbench.learn.replay import Segment
from modbench.learn.training import train_loop
from modbench.mddpg.repository import SHIPPED, ModuleDescriptor, ModuleRepository, RepositoryError
from modbench.mddpg.similarity import SCORING_VERSION, Match, rank, shipped_relatedness

TRANSFER_MODES = ("none", "hard", "soft")
SOFT_METHODS = ("distill", "average")
log = logging.getLogger(__name__)


class ModularController:
    """Acts with the active module's learner; feeds each learner the segments its module acted in
    (none to a ``frozen`` module)."""

    observe = "modules"  # how its policies see the task (modbench.learn.policies)

    def __init__(
        self, views: list[ModuleView], learners: list[DDPGLearner], frozen: frozenset[int] = frozenset()
    ) -> None:
        self.views = views
        self.learners = learners
        self.frozen = frozen

    def act(self, obs: dict[str, np.ndarray], active: int, rng: np.random.Generator | None) -> np.ndarray:
        step = self.views[active].observe(obs["observation"], obs["desired_goal"])
        return self.learners[active].policy.act(step.observation, step.desired_goal, rng)

    def segments(self, episode: Episode) -> list[tuple[int, Segment]]:
        """One segment per maximal run of steps in which one module acted (a hand-back makes a
        module act in several runs); goals are relabelled within a segment only."""
        acting = episode.active[:-1]  # the module that chose the action at each step
        changes = np.flatnonzero(np.diff(acting)) + 1
        out = []
        for start, stop in zip([0, *changes], [*changes, acting.size], strict=True):
            module = int(acting[start])
            if module in self.frozen:
                continue
            view = self.views[module]
            seen = view.observe(
                episode.observations[start : stop + 1], episode.desired_goals[start : stop + 1]
            )
            segment = Segment(
                seen.observation, seen.achieved_goal, seen.desired_goal[:-1], episode.actions[start:stop]
            )
            out.append((module, segment))
        return out


@dataclass(frozen=True)
class TransferChoice:
    """How one module was initialized."""

    module: str
    mode: str  # none | hard | soft | source
    sources: tuple[tuple[str, float], ...] = ()  # (repository id, weight)
    similarity: float | None = None
    skipped: tuple[str, ...] = ()  # parameters left random by a forced partial copy
    #: the similarity.SCORING_VERSION that scored ``similarity`` (None: no similarity recorded)
    scoring_version: int | None = None


@dataclass(frozen=True)
class MDDPGSettings(AgentSettings):
    """M-DDPG's own settings (README: "Modules, the repository and transfer")."""

    transfer: str = "hard"  # none | hard | soft (TRANSFER_MODES)
    sources: dict[str, str] = field(
        default_factory=dict
    )  # module -> "task:module": the stored module it starts from
    repo: str | None = None  # the module repository (default: the shipped one)
    force: bool | list[str] = False  # copy what fits from an incompatible source: every module, or these
    soft_k: int = 2  # soft transfer: how many stored modules are combined
    soft_method: str = "distill"  # soft transfer: distill | average (SOFT_METHODS)
    save_to: str | None = None  # a repository the trained modules are stored in
    decomposition: str = DEFAULT_DECOMPOSITION  # the task's decomposition (modbench.core.decompose)
    frozen: list[str] = field(default_factory=list)  # modules that act but are never updated

    def check(self, agent: str) -> None:
        for name, empty in (("sources", {}), ("frozen", [])):  # none given: none
            if getattr(self, name) is None:
                object.__setattr__(self, name, empty)
        super().check(agent)
        if self.transfer not in TRANSFER_MODES:
            raise ModbenchError(
                f"{agent}: unknown transfer {self.transfer!r}; choose one of {', '.join(TRANSFER_MODES)}"
            )
        if self.soft_method not in SOFT_METHODS:
            raise ModbenchError(
                f"{agent}: unknown soft_method {self.soft_method!r}; choose one of {', '.join(SOFT_METHODS)}"
            )
        if self.soft_k < 1:
            raise ModbenchError(f"{agent}: soft_k must be >= 1")
        for name in ("force", "frozen"):  # a module named twice is a typo for another module
            listed = getattr(self, name)
            if isinstance(listed, list):
                refuse_duplicates(listed, f"{agent}: {name}", "module")


class MDDPGAgent(LearnerAgent):
    """M-DDPG: one learner per module, modules initialized from a repository (thesis chapter 4)."""

    name, Settings = "mddpg", MDDPGSettings
    own: MDDPGSettings

    def __init__(self, device: str = "cpu", **settings: Any) -> None:
        super().__init__(device, **settings)
        self.choices: list[TransferChoice] = []
        self.source_steps: dict[str, int] = {}  # repository id -> env steps it was trained with
        #: whether the settings name ``transfer``; if not, the default (hard) copy is said (``plan_notes``)
        self.transfer_set = "transfer" in settings

    def run_info(self) -> dict[str, Any]:
        """How each module was initialized (with the similarity of its source and the scoring
        version that computed it), the decomposition, and the env steps the transferred modules
        were trained with (their descriptors' ``env_steps``: what the baselines' source
        pre-training is compared with in the report's budgets table)."""
        info: dict[str, Any] = {
            "transfer": [asdict(c) for c in self.choices],
            "decomposition": self.own.decomposition,
        }
        if self.source_steps:
            info["pretraining"] = {
                "env_steps_total": sum(self.source_steps.values()),
                "source_modules": self.source_steps,
                "how": "the transferred modules' own training runs (descriptor env_steps)",
            }
        return info

    def repository(self) -> ModuleRepository:
        if self.own.repo is not None and not Path(self.own.repo).is_dir():
            raise RepositoryError(
                f"mddpg: repo {self.own.repo!r} is not a folder (a module repository); check the path"
            )
        return ModuleRepository(self.own.repo or SHIPPED)

    def check_sources(self, task_id: str) -> None:
        """Refuse (one line) what training on ``task_id`` would stop on as it starts: a ``repo`` that is
        not a folder, ``sources`` naming a module the task (as decomposed) lacks, or a stored module
        (``task:module``) that the repository it uses (``repo``, else the shipped one) does not hold
        among other tasks' modules (a task never transfers from itself); the message lists the stored ones."""
        spec = decomposed(task_spec(task_id), self.own.decomposition)
        self._refuse_unknown_sources(spec)
        if self.own.repo is None and not self.own.sources:
            return
        repository = self.repository()
        stored = sorted({d.ref for d in repository.descriptors() if d.task != spec.id})
        for name, ref in sorted(self.own.sources.items()):
            if ref not in stored:
                raise RepositoryError(
                    f"mddpg: sources: no stored module {ref!r} for {name!r} in {repository.root}; "
                    f"stored: {', '.join(stored) or 'none'}"
                )

    def _refuse_unknown_sources(self, spec: TaskSpec) -> None:
        unknown = sorted(set(self.own.sources) - set(spec.module_names))
        if unknown:
            raise ModbenchError(
                f"mddpg: sources name unknown module(s) {unknown} of {spec.id}: {list(spec.module_names)}"
            )

    def _initialize(self, spec: TaskSpec, views: list[ModuleView], learners: list[DDPGLearner]) -> None:
        self._refuse_unknown_sources(spec)
        self.choices = []
        needs_repo = self.own.transfer != "none" or self.own.sources
        repository = self.repository() if needs_repo else None
        stored = repository.descriptors() if repository is not None else []
        for view, learner in zip(views, learners, strict=True):
            self.choices.append(self._initialize_module(spec, view, learner, repository, stored))
        steps = {d.id: d.env_steps for d in stored}
        used = {i for c in self.choices for i, _ in c.sources}
        self.source_steps = {i: steps[i] for i in sorted(used)}

    def _initialize_module(
        self,
        spec: TaskSpec,
        view: ModuleView,
        learner: DDPGLearner,
        repository: ModuleRepository | None,
        stored: list[ModuleDescriptor],
    ) -> TransferChoice:
        name = view.spec.name
        if repository is None or (self.own.transfer == "none" and name not in self.own.sources):
            return TransferChoice(name, "none")
        matches = rank(spec, view.spec, view.obs_dim, self.config.hidden, stored)
        if name in self.own.sources:
            ref = self.own.sources[name]
            named = [m for m in matches if m.descriptor.ref == ref]
            if not named:
                known = sorted({d.ref for d in stored})
                raise RepositoryError(
                    f"mddpg: no stored module {ref!r} for {name!r} in {repository.root}; stored: {known}"
                )
            best = max(named, key=lambda m: (m.descriptor.final_success, -m.descriptor.seed))
            self._refuse_unless_forced(name, best)
            skipped = self._copy(learner, repository, [(best, 1.0)], self.forced(name))
            return TransferChoice(
                name, "source", ((best.descriptor.id, 1.0),), best.score, skipped, SCORING_VERSION
            )
        usable = [m for m in matches if m.compatible or self.forced(name)]
        if not self.transfer_set:  # the run's log.txt says what the default did (as the dry run does)
            log.info("%s", self.default_transfer_note(name, usable[0] if usable else None, repository.root))
        if not usable:
            return TransferChoice(name, "none")
        chosen = usable[:1] if self.own.transfer == "hard" else usable[: self.own.soft_k]
        weighted = [(m, m.score) for m in chosen]
        skipped = self._copy(learner, repository, weighted, self.forced(name))
        ids = tuple((m.descriptor.id, round(w / sum(x for _, x in weighted), 6)) for m, w in weighted)
        mode = (
            self.own.transfer
            if self.own.transfer == "hard" or len(chosen) == 1
            else f"soft-{self.own.soft_method}"
        )
        return TransferChoice(name, mode, ids, chosen[0].score, skipped, SCORING_VERSION)

    def plan_notes(self, task_id: str) -> list[str]:
        """With ``transfer`` not set: for each module ``sources`` does not name, the stored module the
        default (hard) transfer copies into it, or that it finds none; ranked by the descriptors
        alone (``similarity.rank``: no probe, no environment built), as training ranks them."""
        if self.transfer_set:
            return []
        spec = decomposed(task_spec(task_id), self.own.decomposition)
        repository = self.repository()
        stored = repository.descriptors()
        notes = []
        for view in Composer(spec).views:
            name = view.spec.name
            if name in self.own.sources:
                continue
            matches = rank(spec, view.spec, view.obs_dim, self.config.hidden, stored)
            usable = [m for m in matches if m.compatible or self.forced(name)]
            notes.append(self.default_transfer_note(name, usable[0] if usable else None, repository.root))
        return notes

    @staticmethod
    def default_transfer_note(module: str, best: Match | None, root: Path) -> str:
        """What the default transfer does to ``module``: copy ``best``, or nothing (None)."""
        if best is None:
            return (
                f"transfer not set: hard transfer finds no compatible stored module for {module} in "
                f"{root}: it starts from scratch"
            )
        return (
            f"transfer not set: hard transfer copies {best.descriptor.ref} ({best.descriptor.id}) into "
            f"{module} (similarity {best.score:.2f})"
        )

    def forced(self, module: str) -> bool:
        """Whether ``force`` applies to ``module``: ``force = true`` (every module) or a list naming it."""
        return self.own.force is True or (isinstance(self.own.force, list) and module in self.own.force)

    def _refuse_unless_forced(self, module: str, match: Match) -> None:
        if match.problems and not self.forced(module):
            raise RepositoryError(
                f"mddpg: cannot initialize {module!r} from {match.descriptor.ref}: "
                f"{'; '.join(match.problems)} "
                f'(set force=true, or force=["{module}"], to copy the parameters whose shapes fit)'
            )

    def _copy(
        self,
        learner: DDPGLearner,
        repository: ModuleRepository,
        weighted: list[tuple[Match, float]],
        partial: bool,
    ) -> tuple[str, ...]:
        loaded = [repository.load(m.descriptor.id).tensors for m, _ in weighted]
        if len(loaded) == 1:
            return tuple(load_learner_tensors(learner, loaded[0], partial=partial))
        weights = [w for _, w in weighted]
        if self.own.soft_method == "distill" and not any(m.problems for m, _ in weighted):
            distill_tensors(learner, loaded, weights)
            return ()
        return tuple(load_learner_tensors(learner, average_tensors(loaded, weights), partial=partial))

    def fit(self, run: TargetRun) -> list[EvalPoint]:
        spec = decomposed(task_spec(run.task_id), self.own.decomposition)
        for setting, names in (
            ("frozen", self.own.frozen),
            ("force", self.own.force if isinstance(self.own.force, list) else []),
        ):
            unknown = sorted(set(names) - set(spec.module_names))
            if unknown:
                raise ModbenchError(
                    f"mddpg: {setting} names unknown module(s) {unknown} of {spec.id}: "
                    f"{list(spec.module_names)}"
                )
        composer = Composer(spec)
        views = composer.views
        learners = [
            DDPGLearner(
                obs_dim=view.obs_dim,
                goal_dim=view.goal_dim,
                action_dim=ACTION_DIM,
                max_length=spec.max_episode_steps,
                reward_fn=view.compute_reward,
                config=self.config,
                seed=run.seed * 1000 + i,
                device=self.device,
            )  # fmt: skip
            for i, view in enumerate(views)
        ]
        self._initialize(spec, views, learners)
        frozen = frozenset(spec.module_names.index(name) for name in self.own.frozen)
        curve = train_loop(run, composer, ModularController(views, learners, frozen))
        if self.own.save_to:
            self._save(spec, views, learners, run.budget, run.seed, curve)
        return curve

    def _save(
        self, spec: TaskSpec, views: list[ModuleView], learners: list[DDPGLearner], budget: Budget, seed: int,
        curve: list[EvalPoint],
    ) -> None:  # fmt: skip
        repository = ModuleRepository(Path(str(self.own.save_to)))
        for view, learner, choice in zip(views, learners, self.choices, strict=True):
            descriptor = ModuleDescriptor(
                task=spec.id, module=view.spec.name, skill=view.spec.skill, simulator=spec.simulator,
                robot=spec.robot, features=view.spec.features, achieved=view.spec.achieved,
                subgoal=view.spec.subgoal, decomposition=spec.decomposition, handover=view.spec.handover,
                handover_threshold=view.spec.handover_threshold, obs_dim=view.obs_dim, goal_dim=view.goal_dim,
                action_dim=ACTION_DIM,
                hidden=self.config.hidden, seed=seed, budget=budget.record(), env_steps=curve[-1].env_steps,
                final_success=curve[-1].module_success.get(view.spec.name, float("nan")),
                code_version={"modbench": VERSION, **git_commit()},
                extra={"initialized_from": asdict(choice), "epochs_trained": curve[-1].epoch},
            )  # fmt: skip
            repository.save(descriptor, learner_tensors(learner))


register_agent("mddpg", MDDPGAgent)
# The skills skills.toml relates are known skills: a decomposition file may name them (besides
# those of the shipped decompositions), a misspelt one is refused (modbench.core.decompose).
register_skills(skill for pair in shipped_relatedness().pairs for skill in pair)
