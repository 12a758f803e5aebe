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

This module is the agent: settings, the per-module learners and the ``ModularController`` that
trains them. Choosing and copying the sources is ``modbench.mddpg.transfer``; writing the trained
modules back is ``modbench.mddpg.repository.save_trained_modules``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from modbench.core.budget import EvalPoint
from modbench.core.decompose import DEFAULT as DEFAULT_DECOMPOSITION
from modbench.core.decompose import register_skills
from modbench.core.episodes import Episode
from modbench.core.errors import ModbenchError
from modbench.core.features import ACTION_DIM
from modbench.core.modules import Composer, ModuleView
from modbench.core.spec import TaskSpec
from modbench.core.validate import refuse_duplicates
from modbench.learn.agents import TargetRun, register_agent
from modbench.learn.base import AgentSettings, LearnerAgent
from modbench.learn.ddpg import DDPGLearner, learner_tensors
from modbench.learn.replay import Segment
from modbench.learn.training import train_loop
from modbench.mddpg.repository import SHIPPED, ModuleRepository, RepositoryError, save_trained_modules
from modbench.mddpg.similarity import shipped_relatedness
from modbench.mddpg.transfer import (
    SOFT_METHODS,
    TRANSFER_MODES,
    ModuleTransfer,
    TransferChoice,
    default_transfer_note,
)


class ModularController:
    """M-DDPG's ``LearningController``: acts with the active module's policy; feeds each learner the
    segments its module acted in (none to a ``frozen`` module)."""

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

    @classmethod
    def untransferred(cls, settings: dict[str, Any]) -> dict[str, Any]:
        return {**settings, "transfer": "none", "sources": {}}

    def decomposition(self) -> str:
        return self.own.decomposition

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
        spec = self.target(task_id)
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

    def module_transfer(self) -> ModuleTransfer:
        """The transfer these settings ask for (``modbench.mddpg.transfer``)."""
        own = self.own
        return ModuleTransfer(
            own.transfer, own.sources, own.force, own.soft_k, own.soft_method, self.config.hidden,
            say_default=not self.transfer_set,
        )  # fmt: skip

    def _initialize(self, spec: TaskSpec, views: list[ModuleView], learners: list[DDPGLearner]) -> None:
        self._refuse_unknown_sources(spec)
        self.choices = []
        needs_repo = self.own.transfer != "none" or self.own.sources
        repository = self.repository() if needs_repo else None
        stored = repository.descriptors() if repository is not None else []
        transfer = self.module_transfer()
        for view, learner in zip(views, learners, strict=True):
            self.choices.append(transfer.initialize(spec, view, learner, repository, stored))
        steps = {d.id: d.env_steps for d in stored}
        used = {i for c in self.choices for i, _ in c.sources}
        self.source_steps = {i: steps[i] for i in sorted(used)}

    def plan_notes(self, task_id: str) -> list[str]:
        """With ``transfer`` not set: for each module ``sources`` does not name, the stored module the
        default (hard) transfer copies into it, or that it finds none; ranked by the descriptors
        alone (``similarity.rank``: no probe, no environment built), as training ranks them."""
        if self.transfer_set:
            return []
        spec = self.target(task_id)
        repository = self.repository()
        stored = repository.descriptors()
        transfer = self.module_transfer()
        notes = []
        for view in Composer(spec).views:
            name = view.spec.name
            if name in self.own.sources:
                continue
            usable = transfer.usable(spec, view, stored)
            notes.append(default_transfer_note(name, usable[0] if usable else None, repository.root))
        return notes

    def fit(self, run: TargetRun) -> list[EvalPoint]:
        spec = run.task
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
            save_trained_modules(
                ModuleRepository(Path(str(self.own.save_to))), spec, views,
                [learner_tensors(learner) for learner in learners], [asdict(c) for c in self.choices],
                self.config.hidden, run.budget, run.seed, curve,
            )  # fmt: skip
        return curve


register_agent("mddpg", MDDPGAgent)
# The skills skills.toml relates are known skills: a decomposition file may name them (besides
# those of the shipped decompositions), a misspelt one is refused (modbench.core.decompose).
register_skills(skill for pair in shipped_relatedness().pairs for skill in pair)
