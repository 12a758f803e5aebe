"""A run's final policy in a file: what acts, apart from what learns, to be replayed later.

``policy.safetensors`` holds, for each learner ``i`` of the run, its actor (``{i}.actor.*``) and
its observation and goal normalizer statistics (``{i}.obs_norm.*``, ``{i}.goal_norm.*``); its
metadata say which task and decomposition it acts on, the DDPG settings its actors were built
with, the key of the run it belongs to (``run``; files written before it was kept have none), and
how a learner observes the task (``OBSERVERS``):

- ``task``: one policy on the task's whole observation (``ddpg_her``);
- ``modules``: one policy per module on that module's view, the active module acting (M-DDPG);
- ``canonical``: one policy on the task's observation scattered into the 25 canonical columns
  (the transfer baselines).

safetensors runs no code on load; a file whose metadata or shapes are not what they should be is
refused with one line (``PolicyFileError``). The runner keeps it in each run's folder
(``modbench.experiments.store.POLICY_FILE``).
``PolicyController`` is the ``Controller`` (``modbench.core.episodes``) that acts with a loaded
policy, as deterministic test episodes do.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.numpy import save_file

from modbench.core.errors import ModbenchError
from modbench.core.features import ACTION_DIM, CANONICAL_LAYOUT, embed_canonical
from modbench.core.files import read_regular_text
from modbench.core.modules import Composer
from modbench.core.spec import TaskSpec
from modbench.learn.checkpoint import RUN_FILE
from modbench.learn.ddpg import DDPGConfig, Policy

FORMAT = "modbench-policy/1"
OBSERVERS = ("task", "modules", "canonical")


class PolicyFileError(ModbenchError):
    """A policy file is missing, malformed or does not fit its task."""


def _input_dims(spec: TaskSpec, observe: str) -> list[tuple[int, int]]:
    """(observation, goal) sizes of each policy of ``spec`` observed as ``observe``."""
    if observe == "modules":
        return [(view.obs_dim, view.goal_dim) for view in Composer(spec).views]
    obs_dim = CANONICAL_LAYOUT.size if observe == "canonical" else Composer(spec).layout.size
    return [(obs_dim, 3)]


def policy_tensors(policies: list[Policy]) -> dict[str, np.ndarray]:
    out = {}
    for i, policy in enumerate(policies):
        out.update({f"{i}.actor.{k}": v.detach().cpu().numpy() for k, v in policy.actor.state_dict().items()})
        for name, norm in (("obs_norm", policy.obs_norm), ("goal_norm", policy.goal_norm)):
            out.update({f"{i}.{name}.{k}": v for k, v in norm.state().items()})
    return out


def savable(policies: list[Policy]) -> bool:
    """Whether every actor is the plain network a ``Policy`` builds (a multi-task baseline's
    task-conditioned actor is not: its policy is not kept)."""
    for policy in policies:
        with torch.random.fork_rng(devices=[]):  # building one must not move the run's torch RNG
            fresh = Policy(policy.obs_dim, policy.goal_dim, policy.action_dim, policy.config, "cpu")
        shapes = {k: tuple(v.shape) for k, v in policy.actor.state_dict().items()}
        if shapes != {k: tuple(v.shape) for k, v in fresh.actor.state_dict().items()}:
            return False
    return True


def checkpoint_run_key(folder: Path) -> str | None:
    """The key of the run whose checkpoint folder ``folder`` is, as its ``run.json``
    (``modbench.learn.checkpoint.RUN_FILE``) records it; None where it records none."""
    try:
        run = json.loads(read_regular_text(folder / RUN_FILE))
    except (OSError, ValueError, RecursionError):
        return None
    key = run.get("key") if isinstance(run, dict) else None
    return key if isinstance(key, str) and key else None


def save_policy(
    path: Path, spec: TaskSpec, observe: str, policies: list[Policy], run: str | None = None
) -> None:
    """Write ``policies`` (the run's learners' acting parts, in learner order) to ``path``, atomically.

    ``run``, the key of the run they belong to (by default the one the checkpoint folder holding
    ``path`` records), goes into the metadata (``run``), so that a policy file copied into another
    run's folder is recognised as another run's (the report's filmstrips refuse it)."""
    if observe not in OBSERVERS:
        raise ValueError(f"unknown observer {observe!r}")
    config = dataclasses.asdict(policies[0].config)
    metadata = {
        "format": FORMAT, "task": spec.id, "decomposition": spec.decomposition, "observe": observe,
        "config": json.dumps(config), "policies": str(len(policies)),
    }  # fmt: skip
    run = run if run is not None else checkpoint_run_key(path.parent)
    if run is not None:
        metadata["run"] = run
    partial = path.with_name(f".{path.name}.partial")
    save_file(policy_tensors(policies), str(partial), metadata=metadata)
    partial.replace(path)


@dataclass(frozen=True)
class SavedPolicy:
    """A run's final policy as ``load_policy`` reads it back."""

    task: str  # the task id it was trained on
    decomposition: str  # the name of the task's decomposition the modules come from
    observe: str  # one of OBSERVERS
    policies: tuple[Policy, ...]  # one per learner: the whole task's, or one per module in graph order
    run: str | None = None  # the key of the run it belongs to; None in files written before it was kept


def load_policy(path: Path, spec: TaskSpec) -> SavedPolicy:
    """The policy of ``path``, checked against ``spec`` (the task with the run's decomposition)."""
    try:
        with safe_open(str(path), framework="numpy") as handle:
            metadata = handle.metadata() or {}
            tensors = {k: handle.get_tensor(k) for k in handle.keys()}  # noqa: SIM118 - not a dict
    except (OSError, SafetensorError) as error:
        raise PolicyFileError(f"{path}: not a readable policy file ({error})") from None
    if metadata.get("format") != FORMAT:
        raise PolicyFileError(f"{path}: not a modbench policy file (format {metadata.get('format')!r})")
    observe = metadata.get("observe", "")
    if (metadata.get("task"), metadata.get("decomposition")) != (spec.id, spec.decomposition):
        raise PolicyFileError(
            f"{path}: acts on {metadata.get('task')} ({metadata.get('decomposition')}), "
            f"not {spec.id} ({spec.decomposition})"
        )
    if observe not in OBSERVERS:
        raise PolicyFileError(f"{path}: unknown observer {observe!r}; known: {list(OBSERVERS)}")
    try:
        settings: dict[str, Any] = json.loads(metadata["config"])
        config = DDPGConfig(**{**settings, "hidden": tuple(settings["hidden"])})
    except (KeyError, TypeError, ValueError, ModbenchError) as error:
        raise PolicyFileError(f"{path}: malformed DDPG settings in its metadata ({error})") from None
    dims = _input_dims(spec, observe)
    if metadata.get("policies") != str(len(dims)):
        raise PolicyFileError(
            f"{path}: holds {metadata.get('policies')} policies, {spec.id} needs {len(dims)}"
        )
    policies = []
    for i, (obs_dim, goal_dim) in enumerate(dims):
        policy = Policy(obs_dim, goal_dim, ACTION_DIM, config, "cpu")
        expected = {f"{i}.actor.{k}": tuple(v.shape) for k, v in policy.actor.state_dict().items()}
        for part, size in (("obs_norm", obs_dim), ("goal_norm", goal_dim)):
            expected.update(
                {f"{i}.{part}.sum": (size,), f"{i}.{part}.sumsq": (size,), f"{i}.{part}.count": (1,)}
            )
        for name, shape in expected.items():
            got = tuple(tensors[name].shape) if name in tensors else None
            if got != shape:
                raise PolicyFileError(
                    f"{path}: policy {i} does not fit {spec.id} ({name}: {got}, expected {shape})"
                )
        policy.actor.load_state_dict(
            {k: torch.from_numpy(tensors[f"{i}.actor.{k}"]) for k in policy.actor.state_dict()}
        )
        for name, norm in (("obs_norm", policy.obs_norm), ("goal_norm", policy.goal_norm)):
            norm.load_state({k: tensors[f"{i}.{name}.{k}"] for k in ("sum", "sumsq", "count")})
        policies.append(policy)
    run = metadata.get("run") or None
    return SavedPolicy(spec.id, spec.decomposition, observe, tuple(policies), run)


class PolicyController:
    """A ``Controller`` acting with a saved policy, deterministically (it never explores and never
    learns)."""

    def __init__(self, saved: SavedPolicy, composer: Composer) -> None:
        self.saved = saved
        self.composer = composer
        self.columns = CANONICAL_LAYOUT.indices(composer.task.features)

    def act(self, obs: dict[str, np.ndarray], active: int, rng: Any = None) -> np.ndarray:
        observe = self.saved.observe
        if observe == "modules":
            step = self.composer.views[active].observe(obs["observation"], obs["desired_goal"])
            return self.saved.policies[active].act(step.observation, step.desired_goal)
        observation = obs["observation"]
        if observe == "canonical":
            observation = embed_canonical(observation, self.columns)
        return self.saved.policies[0].act(observation, obs["desired_goal"])
