"""Transfer (thesis section 4.2; README "Modules, the repository and transfer"): how each module's
fresh learner starts from stored modules. ``ModuleTransfer`` picks the sources from M-DDPG's
settings and the similarity ranking; ``start_from`` copies one (hard copy) or combines several
(soft transfer: ``average_tensors`` or ``distill_tensors``) into the learner.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from modbench.core.modules import ModuleView
from modbench.core.spec import TaskSpec
from modbench.learn.ddpg import DDPGLearner, load_learner_tensors
from modbench.mddpg.repository import ModuleDescriptor, ModuleRepository, RepositoryError
from modbench.mddpg.similarity import SCORING_VERSION, Match, rank

TRANSFER_MODES = ("none", "hard", "soft")
SOFT_METHODS = ("distill", "average")
NORMALIZERS = ("obs_norm", "goal_norm")
log = logging.getLogger(__name__)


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


@dataclass(frozen=True)
class ModuleTransfer:
    """M-DDPG's transfer settings (``MDDPGSettings``), applied module by module."""

    mode: str  # none | hard | soft (TRANSFER_MODES)
    sources: dict[str, str]  # module -> "task:module": the stored module it starts from
    force: bool | list[str]  # copy what fits from an incompatible source: every module, or these
    soft_k: int  # soft transfer: how many stored modules are combined
    soft_method: str  # soft transfer: distill | average (SOFT_METHODS)
    hidden: tuple[int, ...]  # the target learners' hidden layers
    say_default: bool = False  # log what the default (hard) transfer does (``transfer`` not set)

    def forced(self, module: str) -> bool:
        """Whether ``force`` applies to ``module``: ``force = true`` (every module) or a list naming it."""
        return self.force is True or (isinstance(self.force, list) and module in self.force)

    def usable(self, spec: TaskSpec, view: ModuleView, stored: list[ModuleDescriptor]) -> list[Match]:
        """The stored modules that may initialize ``view``'s module, most similar first."""
        matches = rank(spec, view.spec, view.obs_dim, self.hidden, stored)
        return [m for m in matches if m.compatible or self.forced(view.spec.name)]

    def initialize(
        self,
        spec: TaskSpec,
        view: ModuleView,
        learner: DDPGLearner,
        repository: ModuleRepository | None,
        stored: list[ModuleDescriptor],
    ) -> TransferChoice:
        """Start ``learner`` (the module of ``view``) from the stored modules the settings pick."""
        name = view.spec.name
        if repository is None or (self.mode == "none" and name not in self.sources):
            return TransferChoice(name, "none")
        if name in self.sources:
            return self._from_named_source(spec, view, learner, repository, stored)
        usable = self.usable(spec, view, stored)
        if self.say_default:  # the run's log.txt says what the default did (as the dry run does)
            log.info("%s", default_transfer_note(name, usable[0] if usable else None, repository.root))
        if not usable:
            return TransferChoice(name, "none")
        chosen = usable[:1] if self.mode == "hard" else usable[: self.soft_k]
        weighted = [(m, m.score) for m in chosen]
        skipped = start_from(learner, repository, weighted, self.soft_method, self.forced(name))
        ids = tuple((m.descriptor.id, round(w / sum(x for _, x in weighted), 6)) for m, w in weighted)
        mode = self.mode if self.mode == "hard" or len(chosen) == 1 else f"soft-{self.soft_method}"
        return TransferChoice(name, mode, ids, chosen[0].score, skipped, SCORING_VERSION)

    def _from_named_source(
        self,
        spec: TaskSpec,
        view: ModuleView,
        learner: DDPGLearner,
        repository: ModuleRepository,
        stored: list[ModuleDescriptor],
    ) -> TransferChoice:
        name = view.spec.name
        ref = self.sources[name]
        matches = rank(spec, view.spec, view.obs_dim, self.hidden, stored)
        named = [m for m in matches if m.descriptor.ref == ref]
        if not named:
            known = sorted({d.ref for d in stored})
            raise RepositoryError(
                f"mddpg: no stored module {ref!r} for {name!r} in {repository.root}; stored: {known}"
            )
        best = max(named, key=lambda m: (m.descriptor.final_success, -m.descriptor.seed))
        if best.problems and not self.forced(name):
            raise RepositoryError(
                f"mddpg: cannot initialize {name!r} from {best.descriptor.ref}: "
                f"{'; '.join(best.problems)} "
                f'(set force=true, or force=["{name}"], to copy the parameters whose shapes fit)'
            )
        skipped = start_from(learner, repository, [(best, 1.0)], self.soft_method, self.forced(name))
        sources = ((best.descriptor.id, 1.0),)
        return TransferChoice(name, "source", sources, best.score, skipped, SCORING_VERSION)


def start_from(
    learner: DDPGLearner,
    repository: ModuleRepository,
    weighted: list[tuple[Match, float]],
    soft_method: str,
    partial: bool,
) -> tuple[str, ...]:
    """Initialize ``learner`` from the stored modules of ``weighted`` (match, weight): a hard copy of
    one, else their weighted combination by ``soft_method`` (distillation needs every source to fit;
    otherwise the parameter average). Returns the parameters a ``partial`` copy left as initialized."""
    loaded = [repository.load(m.descriptor.id).tensors for m, _ in weighted]
    if len(loaded) == 1:
        return tuple(load_learner_tensors(learner, loaded[0], partial=partial))
    weights = [w for _, w in weighted]
    if soft_method == "distill" and not any(m.problems for m, _ in weighted):
        distill_tensors(learner, loaded, weights)
        return ()
    return tuple(load_learner_tensors(learner, average_tensors(loaded, weights), partial=partial))


def average_tensors(sources: list[dict[str, np.ndarray]], weights: list[float]) -> dict[str, np.ndarray]:
    """Weighted parameter average (soft copy); normalizer sums and counts are averaged alike."""
    total = float(sum(weights))
    keys = set.intersection(*(set(s) for s in sources))
    out: dict[str, np.ndarray] = {}
    for key in keys:
        parts = [w / total * s[key].astype(np.float64) for s, w in zip(sources, weights, strict=True)]
        out[key] = np.sum(parts, axis=0).astype(sources[0][key].dtype)
    return out


# --- soft copy by distillation ----------------------------------------------------------------------


def distill_tensors(
    learner: DDPGLearner,
    sources: list[dict[str, np.ndarray]],
    weights: list[float],
    steps: int = 300,
    states: int = 4096,
) -> None:
    """Soft copy by distillation: train ``learner``'s fresh actor and critic to match the
    weight-averaged outputs of the ``sources`` (actions, and Q of those actions and of random ones).

    The states are drawn from a Gaussian with the sources' averaged normalizer statistics, so no
    environment is needed; the learner's normalizers take those averaged statistics too.
    """
    teachers = [_teacher(learner, tensors) for tensors in sources]
    averaged = average_tensors(sources, weights)
    for name, norm in zip(NORMALIZERS, (learner.policy.obs_norm, learner.policy.goal_norm), strict=True):
        norm.load_state({k: averaged[f"{name}.{k}"] for k in ("sum", "sumsq", "count")})
    rng = np.random.default_rng(0)
    obs, goals = _distillation_states(learner, states, rng)
    targets = _teacher_targets(teachers, weights, obs, goals)
    _regress(learner, learner.policy.inputs(obs, goals), targets, steps, rng)
    learner.target_actor.load_state_dict(learner.policy.actor.state_dict())
    learner.target_critic.load_state_dict(learner.critic.state_dict())


def _teacher(learner: DDPGLearner, tensors: dict[str, np.ndarray]) -> DDPGLearner:
    """A learner of ``learner``'s shapes holding one stored module (a replay of one transition)."""
    policy = learner.policy
    teacher = DDPGLearner(
        policy.obs_dim, policy.goal_dim, policy.action_dim, 1, learner.buffer.reward_fn,
        dataclasses.replace(learner.config, buffer_size=1), seed=0, device=str(learner.device),
    )  # fmt: skip
    load_learner_tensors(teacher, tensors)
    return teacher


def _distillation_states(
    learner: DDPGLearner, states: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """``states`` observations and goals drawn from the Gaussians of ``learner``'s normalizers."""
    policy = learner.policy
    obs = policy.obs_norm.mean + policy.obs_norm.std * rng.standard_normal((states, policy.obs_dim))
    goals = policy.goal_norm.mean + policy.goal_norm.std * rng.standard_normal((states, policy.goal_dim))
    return obs, goals


@dataclass(frozen=True)
class _Targets:
    """What the student regresses: the teachers' weighted actions and, for those actions and for
    random ones, their weighted Q values."""

    actions: torch.Tensor
    random_actions: torch.Tensor
    q: list[torch.Tensor]  # Q of (actions, random_actions)


@torch.no_grad()
def _teacher_targets(
    teachers: list[DDPGLearner], weights: list[float], obs: np.ndarray, goals: np.ndarray
) -> _Targets:
    total = float(sum(weights))
    target_u = sum(
        w / total * t.policy.actor(t.policy.inputs(obs, goals))
        for t, w in zip(teachers, weights, strict=True)
    )
    random_u = torch.rand_like(target_u) * 2 - 1
    target_q = [
        sum(
            w / total * t.critic(torch.cat([t.policy.inputs(obs, goals), u], 1))
            for t, w in zip(teachers, weights, strict=True)
        )
        for u in (target_u, random_u)
    ]
    return _Targets(target_u, random_u, target_q)


def _regress(
    learner: DDPGLearner, x: torch.Tensor, targets: _Targets, steps: int, rng: np.random.Generator
) -> None:
    """``steps`` Adam steps of actor and critic toward ``targets`` on minibatches of the inputs ``x``."""
    config = learner.config
    actor_opt = torch.optim.Adam(learner.policy.actor.parameters(), lr=config.lr_actor)
    critic_opt = torch.optim.Adam(learner.critic.parameters(), lr=config.lr_critic)
    actions = (targets.actions, targets.random_actions)
    for _ in range(steps):
        idx = torch.from_numpy(rng.integers(0, x.shape[0], config.batch_size))
        actor_loss = (learner.policy.actor(x[idx]) - targets.actions[idx]).pow(2).mean()
        critic_loss = sum(
            (learner.critic(torch.cat([x[idx], u[idx]], 1)) - q[idx]).pow(2).mean()
            for u, q in zip(actions, targets.q, strict=True)
        )
        actor_opt.zero_grad()
        actor_loss.backward()
        actor_opt.step()
        critic_opt.zero_grad()
        critic_loss.backward()
        critic_opt.step()
