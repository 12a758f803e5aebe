"""The module repository: a folder of trained modules, each weights + a JSON descriptor.

Layout: ``<repo>/<module id>/descriptor.json`` and ``<repo>/<module id>/weights.safetensors``.
Weights (actor, critic, observation and goal normalizer statistics) are safetensors, a format
that cannot run code when loaded; the descriptor records the sha256 of the weights file, and
loading checks it. Nothing is ever unpickled: an entry holding any other file (a planted
``.pkl``, say) is refused, and so is a weights file whose hash does not match.
``save_trained_modules`` writes a finished M-DDPG run's modules (its ``save_to``).
"""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from safetensors import SafetensorError
from safetensors.numpy import load_file, save_file

from modbench.core.budget import Budget, EvalPoint
from modbench.core.decompose import unknown_skill
from modbench.core.errors import ModbenchError
from modbench.core.features import ACTION_DIM
from modbench.core.files import write_json
from modbench.core.modules import ModuleView
from modbench.core.provenance import VERSION, git_commit
from modbench.core.spec import TaskSpec
from modbench.core.validate import check_dataclass, is_plain_name

DESCRIPTOR = "descriptor.json"
WEIGHTS = "weights.safetensors"
ALLOWED_FILES = {DESCRIPTOR, WEIGHTS}
#: The repository shipped with modbench (filled by ``make pretrain``).
SHIPPED = Path(__file__).resolve().parent / "shipped_modules"


class RepositoryError(ModbenchError):
    """A repository entry is missing, malformed, tampered with or not what was asked for."""


@dataclass(frozen=True)
class ModuleDescriptor:
    """What a stored module is: enough to judge similarity and compatibility without its weights."""

    task: str
    module: str
    skill: str
    simulator: str
    robot: str
    features: tuple[str, ...]  # canonical features the module observes, in order
    achieved: str
    subgoal: str
    obs_dim: int
    goal_dim: int
    action_dim: int
    hidden: tuple[int, ...]
    seed: int
    budget: dict[str, Any]
    env_steps: int
    final_success: float
    code_version: dict[str, Any]
    weights_sha256: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    # how the module met its neighbours: the task's decomposition and the module's hand-over
    decomposition: str = "centre"
    handover: str = "subgoal_reached"
    handover_threshold: float = 0.05

    @property
    def id(self) -> str:
        return module_id(self.task, self.module, self.seed)

    @property
    def ref(self) -> str:
        """``task:module``, as scenarios name a source."""
        return f"{self.task}:{self.module}"

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any], where: Path) -> ModuleDescriptor:
        if not isinstance(data, dict):
            raise RepositoryError(f"{where}: malformed descriptor (not a JSON object)")
        success = data.get("final_success")
        if isinstance(success, bool) or not isinstance(success, int | float):  # NaN: never evaluated
            raise RepositoryError(
                f"{where}: malformed descriptor (final_success must be a number, got {success!r})"
            )
        try:
            descriptor = cls(**data)
            check_dataclass(descriptor, "field", skip=("final_success",))  # checked above: it may be NaN
        except (TypeError, ModbenchError) as error:
            raise RepositoryError(f"{where}: malformed descriptor ({error})") from None
        problem = unknown_skill(descriptor.skill)  # a misspelt skill would score 0 against every module
        if problem is not None:
            raise RepositoryError(f"{where}: skill: {problem}")
        return descriptor


def module_id(task: str, module: str, seed: int) -> str:
    return f"{task.split('/')[-1]}.{module}.seed{seed}"


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@dataclass(frozen=True)
class StoredModule:
    descriptor: ModuleDescriptor
    tensors: dict[str, np.ndarray]  # "actor.<param>", "critic.<param>", "obs_norm.sum", ...


class ModuleRepository:
    def __init__(self, root: Path | str) -> None:
        self.root = Path(root)

    def _entry(self, entry_id: str) -> Path:
        """The entry folder of ``entry_id``, which must name a direct child of the repository."""
        if not is_plain_name(entry_id):  # never '.', '..', a hidden name or a path
            raise RepositoryError(
                f"invalid module id {entry_id!r}: ids are names like 'FetchReach-v0.reach.seed0' "
                "(see 'modbench repo ls')"
            )
        return self.root / entry_id

    def ids(self) -> list[str]:
        if not self.root.is_dir():
            return []
        return sorted(p.name for p in self.root.iterdir() if p.is_dir() and not p.name.startswith("."))

    def _check_files(self, entry: Path) -> None:
        if not entry.is_dir():
            raise RepositoryError(f"no module {entry.name!r} in repository {self.root}")
        for path in sorted(entry.iterdir()):
            if path.name in ALLOWED_FILES and not path.is_file():  # a FIFO or device would hang a read
                raise RepositoryError(f"{path}: not a regular file; a module entry holds plain files only")
            if path.name not in ALLOWED_FILES:
                raise RepositoryError(
                    f"{path}: unexpected file in a module entry (only {sorted(ALLOWED_FILES)} are allowed; "
                    "modbench never loads pickles) - remove it if you did not put it there on purpose"
                )

    def descriptor(self, entry_id: str) -> ModuleDescriptor:
        entry = self._entry(entry_id)
        self._check_files(entry)
        path = entry / DESCRIPTOR
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as error:
            raise RepositoryError(f"{path}: unreadable descriptor ({error})") from None
        return ModuleDescriptor.from_json(data, path)

    def descriptors(self) -> list[ModuleDescriptor]:
        return [self.descriptor(i) for i in self.ids()]

    def load(self, entry_id: str) -> StoredModule:
        """Descriptor and weights of one entry, after checking the weights' sha256."""
        descriptor = self.descriptor(entry_id)
        weights = self._entry(entry_id) / WEIGHTS
        if not weights.is_file():
            raise RepositoryError(f"{weights}: weights file missing")
        actual = sha256(weights)
        if actual != descriptor.weights_sha256:
            raise RepositoryError(
                f"{weights}: sha256 {actual[:12]}... does not match the descriptor's "
                f"{descriptor.weights_sha256[:12]}...; the file was corrupted or tampered with"
            )
        try:
            tensors = load_file(weights)
        except (SafetensorError, OSError, ValueError) as error:
            raise RepositoryError(f"{weights}: not a valid safetensors file ({error})") from None
        return StoredModule(descriptor, tensors)

    def save(self, descriptor: ModuleDescriptor, tensors: dict[str, np.ndarray]) -> ModuleDescriptor:
        """Write an entry (replacing one with the same id): weights first, then the descriptor."""
        entry = self._entry(descriptor.id)
        tmp = self.root / f".{descriptor.id}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        save_file({k: np.ascontiguousarray(v) for k, v in tensors.items()}, tmp / WEIGHTS)
        stored = ModuleDescriptor(**{**descriptor.to_json(), "weights_sha256": sha256(tmp / WEIGHTS)})
        write_json(tmp / DESCRIPTOR, stored.to_json())
        if entry.exists():
            shutil.rmtree(entry)
        tmp.rename(entry)
        return stored

    def remove(self, entry_id: str) -> None:
        """Delete one entry: only a real folder directly inside the repository (never a symlink's
        target) that holds an entry's descriptor and nothing but an entry's files."""
        entry = self._entry(entry_id)
        if entry.is_symlink():
            raise RepositoryError(f"{entry}: a symbolic link, not a module entry; remove the link yourself")
        if not entry.is_dir() or entry.resolve().parent != self.root.resolve():
            raise RepositoryError(f"no module {entry_id!r} in repository {self.root}")
        self._check_files(entry)
        if not (entry / DESCRIPTOR).is_file():  # an empty or half-made folder is not an entry
            raise RepositoryError(
                f"{entry}: not a module entry (no {DESCRIPTOR}); remove that folder yourself"
            )
        shutil.rmtree(entry)


def save_trained_modules(
    repository: ModuleRepository, spec: TaskSpec, views: list[ModuleView],
    tensors: list[dict[str, np.ndarray]], initialized_from: list[dict[str, Any]], hidden: tuple[int, ...],
    budget: Budget, seed: int, curve: list[EvalPoint],
) -> None:  # fmt: skip
    """Store each module of a finished M-DDPG run (``save_to``): its learner's ``tensors``
    (``modbench.learn.ddpg.learner_tensors``) under a descriptor of the task, the module, the run
    and how the module was initialized (``initialized_from``, one ``TransferChoice`` as a dict)."""
    for view, weights, choice in zip(views, tensors, initialized_from, strict=True):
        descriptor = ModuleDescriptor(
            task=spec.id, module=view.spec.name, skill=view.spec.skill, simulator=spec.simulator,
            robot=spec.robot, features=view.spec.features, achieved=view.spec.achieved,
            subgoal=view.spec.subgoal, decomposition=spec.decomposition, handover=view.spec.handover,
            handover_threshold=view.spec.handover_threshold, obs_dim=view.obs_dim, goal_dim=view.goal_dim,
            action_dim=ACTION_DIM,
            hidden=hidden, seed=seed, budget=budget.record(), env_steps=curve[-1].env_steps,
            final_success=curve[-1].module_success.get(view.spec.name, float("nan")),
            code_version={"modbench": VERSION, **git_commit()},
            extra={"initialized_from": choice, "epochs_trained": curve[-1].epoch},
        )  # fmt: skip
        repository.save(descriptor, weights)
