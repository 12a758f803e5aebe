"""Checkpoints of a training run, so that an interrupted run resumes with the same curve.

A checkpoint holds everything the rest of the run depends on: every learner's actor, critic and
normalizer sums (as ``learner_tensors`` saves a module), target networks, optimizer moments,
replay buffer and sampling generator; the exploration generator; the generators of the training
and evaluation environments; the counters and the curve so far. Arrays go to
``state.safetensors`` (no code can run on load), everything else to ``state.json``; both are
written to a temporary folder that then replaces the previous checkpoint, so a kill mid-write
leaves the last complete checkpoint.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.numpy import load_file, save_file

from modbench.core.errors import ModbenchError
from modbench.learn.agents import EvalPoint
from modbench.learn.ddpg import DDPGLearner, learner_tensors, load_learner_tensors

ARRAYS, META = "state.safetensors", "state.json"
POLICY = "policy.safetensors"  # the policy of the last epoch (modbench.learn.policies)
_TARGETS = ("target_actor", "target_critic")  # the rest of the networks: learner_tensors


def _generators(env: gymnasium.Env) -> list[np.random.Generator]:
    task: Any = env.unwrapped
    return list(task.random_generators()) if hasattr(task, "random_generators") else [task.np_random]


def _learner_state(learner: DDPGLearner, prefix: str, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    arrays.update({prefix + k: v for k, v in learner_tensors(learner).items()})  # actor, critic, normalizers
    for name in _TARGETS:
        for key, value in getattr(learner, name).state_dict().items():
            arrays[f"{prefix}{name}.{key}"] = value.detach().cpu().numpy()
    optimizers = {}
    for name in ("actor_optimizer", "critic_optimizer"):
        state = getattr(learner, name).state_dict()
        for index, slots in state["state"].items():
            for slot, value in slots.items():
                arrays[f"{prefix}{name}.{index}.{slot}"] = value.detach().cpu().numpy()
        optimizers[name] = {"indices": list(state["state"]), "param_groups": state["param_groups"]}
    buffer = learner.buffer
    n = buffer.n_episodes
    for name in ("obs", "ag", "g", "actions", "lengths"):
        arrays[f"{prefix}buffer.{name}"] = np.ascontiguousarray(getattr(buffer, name)[:n])
    return {"optimizers": optimizers, "buffer_stored": buffer.stored, "rng": learner.rng.bit_generator.state}


def _restore_learner(
    learner: DDPGLearner, prefix: str, arrays: dict[str, np.ndarray], meta: dict[str, Any]
) -> None:
    own = {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}
    load_learner_tensors(learner, own)  # actor, critic, normalizers (targets as copies, replaced next)
    for name in _TARGETS:
        net = getattr(learner, name)
        net.load_state_dict(
            {k: torch.from_numpy(own[f"{name}.{k}"]).to(learner.device) for k in net.state_dict()}
        )
    for name in ("actor_optimizer", "critic_optimizer"):
        optimizer = getattr(learner, name)
        saved = meta["optimizers"][name]
        slots = {}
        for index in saved["indices"]:
            names = [k.split(".")[-1] for k in arrays if k.startswith(f"{prefix}{name}.{index}.")]
            slots[int(index)] = {s: torch.from_numpy(arrays[f"{prefix}{name}.{index}.{s}"]) for s in names}
        optimizer.load_state_dict({"state": slots, "param_groups": saved["param_groups"]})
    buffer = learner.buffer
    n = int(arrays[f"{prefix}buffer.lengths"].shape[0])
    for name in ("obs", "ag", "g", "actions", "lengths"):
        getattr(buffer, name)[:n] = arrays[f"{prefix}buffer.{name}"]
    buffer.stored = int(meta["buffer_stored"])
    learner.rng.bit_generator.state = meta["rng"]


def save_checkpoint(
    directory: Path,
    learners: list[DDPGLearner],
    explore_rng: np.random.Generator,
    envs: dict[str, gymnasium.Env],
    counters: dict[str, Any],
    curve: list[EvalPoint],
) -> None:
    arrays: dict[str, np.ndarray] = {}
    meta = {
        "learners": [_learner_state(learner, f"learner{i}.", arrays) for i, learner in enumerate(learners)],
        "explore_rng": explore_rng.bit_generator.state,
        "envs": {name: [g.bit_generator.state for g in _generators(env)] for name, env in envs.items()},
        "counters": counters,
        "curve": [asdict(p) for p in curve],
    }
    tmp = directory.with_name(directory.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    save_file(arrays, tmp / ARRAYS)
    (tmp / META).write_text(json.dumps(meta), encoding="utf-8")
    old = directory.with_name(directory.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if directory.exists():
        directory.rename(old)
    tmp.rename(directory)
    shutil.rmtree(old, ignore_errors=True)


def _complete_checkpoint(directory: Path) -> Path | None:
    """The folder of the last complete checkpoint: ``directory``, or its ``.old`` copy if the run
    was killed between the two renames of ``save_checkpoint``; None if there is none."""
    for candidate in (directory, directory.with_name(directory.name + ".old")):
        if (candidate / META).exists():
            return candidate
    return None


def checkpoint_epoch(directory: Path) -> int | None:
    """The epoch a run would resume after, from its checkpoint folder; None without a checkpoint
    or with one that cannot be read (``checkpoint_problem`` says why)."""
    found = _complete_checkpoint(directory)
    if found is None:
        return None
    try:
        epoch = json.loads((found / META).read_text(encoding="utf-8"))["counters"]["epoch"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return epoch if type(epoch) is int else None


def checkpoint_problem(directory: Path) -> str | None:
    """Why the checkpoint in ``directory`` cannot be resumed from (None: none there, or sound):
    its metadata is not the JSON ``save_checkpoint`` writes, or its arrays file has no readable
    safetensors header. The arrays themselves are read only when the run resumes."""
    found = _complete_checkpoint(directory)
    if found is None:
        return None
    if checkpoint_epoch(directory) is None:
        return f"{found / META}: not a checkpoint's metadata"
    try:
        meta = json.loads((found / META).read_text(encoding="utf-8"))
        if not all(
            isinstance(meta.get(k), list | dict) for k in ("learners", "envs", "curve", "explore_rng")
        ):
            return f"{found / META}: incomplete checkpoint metadata"
        with safe_open(str(found / ARRAYS), framework="numpy") as handle:
            handle.keys()
    except (OSError, ValueError, SafetensorError) as error:
        return f"{found}: unreadable checkpoint ({error})"
    return None


def load_checkpoint(
    directory: Path,
    learners: list[DDPGLearner],
    explore_rng: np.random.Generator,
    envs: dict[str, gymnasium.Env],
) -> tuple[dict[str, Any], list[EvalPoint]] | None:
    """Restore a checkpoint into the given objects; None if there is none."""
    found = _complete_checkpoint(directory)
    if found is None:
        return None
    directory = found
    try:
        meta = json.loads((directory / META).read_text(encoding="utf-8"))
        arrays = load_file(directory / ARRAYS)
    except (OSError, ValueError) as error:
        raise ModbenchError(
            f"{directory}: unreadable checkpoint ({error}); delete it to restart the run"
        ) from None
    if len(meta["learners"]) != len(learners):
        raise ModbenchError(
            f"{directory}: checkpoint of {len(meta['learners'])} learners, this run has {len(learners)}"
        )
    for i, learner in enumerate(learners):
        _restore_learner(learner, f"learner{i}.", arrays, meta["learners"][i])
    explore_rng.bit_generator.state = meta["explore_rng"]
    for name, env in envs.items():
        for generator, state in zip(_generators(env), meta["envs"][name], strict=True):
            generator.bit_generator.state = state
    return meta["counters"], [EvalPoint(**p) for p in meta["curve"]]
