"""Checkpoints of a training run, so that an interrupted run resumes with the same curve.

A checkpoint holds everything the rest of the run depends on: every learner's actor, critic and
normalizer sums (as ``learner_tensors`` saves a module), target networks, optimizer moments,
replay buffer and sampling generator; the exploration generator; the generators of the training
and evaluation environments; the counters and the curve so far. Arrays go to
``state.safetensors`` (no code can run on load), everything else to ``state.json``; both are
written to a temporary folder that then replaces the previous checkpoint, so a kill mid-write
leaves the last complete checkpoint.

A checkpoint also records the run it belongs to (``RUN_FILE``: its key and config, written by
``claim_checkpoint`` before the run trains and carried on by every ``save_checkpoint``), so that
it is never resumed by another run. ``checkpoint_problem`` checks a checkpoint against the run
about to resume it without loading its arrays: that run's key and config, counters within its
budget, a curve that ``modbench.core.records.check_curve`` and ``run_problem`` accept and
that ends at the counters' epoch, learners present, generator states that numpy accepts, and only
regular files (a FIFO is never opened). ``load_checkpoint`` raises ``CheckpointMismatch`` for
whatever the run's own learners cannot take (another number of learners, networks of another
size): the caller then sets the checkpoint aside and starts the run again from epoch 0.
Checkpoints written before ``RUN_FILE`` existed have none; they are checked for the rest.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import stat
from dataclasses import MISSING, asdict, fields
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.numpy import load_file, save_file

from modbench.core.budget import EvalPoint
from modbench.core.errors import ModbenchError
from modbench.core.files import read_regular_text, write_json
from modbench.core.records import check_curve, run_problem
from modbench.learn.ddpg import DDPGLearner, learner_tensors, load_learner_tensors

ARRAYS, META = "state.safetensors", "state.json"
RUN_FILE = "run.json"  # the run the checkpoint belongs to: {"key": ..., "config": ...}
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


def _check_learner_arrays(
    learner: DDPGLearner, prefix: str, arrays: dict[str, np.ndarray], meta: dict[str, Any]
) -> None:
    """``ValueError`` unless ``arrays`` hold, for ``learner``, every network and normalizer array
    of its shapes, optimizer moments of its parameters' shapes and a replay buffer of its sizes:
    what ``_restore_learner`` would otherwise copy in part, or broadcast without a word."""
    expected = {k: v.shape for k, v in learner_tensors(learner).items()}
    for name in _TARGETS:
        expected.update(
            {f"{name}.{k}": tuple(v.shape) for k, v in getattr(learner, name).state_dict().items()}
        )
    for key, shape in expected.items():
        got = arrays.get(prefix + key)
        if got is None or tuple(got.shape) != tuple(shape):
            raise ValueError(f"{prefix}{key}: {None if got is None else got.shape}, this run's is {shape}")
    for name in ("actor_optimizer", "critic_optimizer"):
        params = [p for group in getattr(learner, name).param_groups for p in group["params"]]
        for index in meta["optimizers"][name]["indices"]:
            if type(index) is not int or not 0 <= index < len(params):
                raise ValueError(f"{prefix}{name}: no parameter {index!r}")
            for slot in ("exp_avg", "exp_avg_sq"):
                got = arrays.get(f"{prefix}{name}.{index}.{slot}")
                if got is None or tuple(got.shape) != tuple(params[index].shape):
                    raise ValueError(f"{prefix}{name}.{index}.{slot}: not of its parameter's shape")
    buffer = learner.buffer
    lengths = arrays.get(f"{prefix}buffer.lengths")
    if lengths is None or lengths.ndim != 1 or lengths.shape[0] > buffer.capacity:
        raise ValueError(f"{prefix}buffer.lengths: missing or more episodes than the buffer holds")
    n = lengths.shape[0]
    if n != min(int(meta["buffer_stored"]), buffer.capacity):
        raise ValueError(f"{prefix}buffer: {n} episodes, {meta['buffer_stored']} stored")
    if n and not (lengths.min() >= 1 and lengths.max() <= buffer.max_length):
        raise ValueError(f"{prefix}buffer.lengths: episode lengths outside [1, {buffer.max_length}]")
    for name in ("obs", "ag", "g", "actions"):
        got = arrays.get(f"{prefix}buffer.{name}")
        if got is None or tuple(got.shape) != (n, *getattr(buffer, name).shape[1:]):
            raise ValueError(f"{prefix}buffer.{name}: not of this run's buffer's shape")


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
    for owner in (directory / RUN_FILE, old / RUN_FILE):  # the run it belongs to goes on with it
        if owner.is_file():
            shutil.copyfile(owner, tmp / RUN_FILE)
            break
    shutil.rmtree(old, ignore_errors=True)
    if directory.exists():
        directory.rename(old)
    tmp.rename(directory)
    shutil.rmtree(old, ignore_errors=True)


class CheckpointMismatch(ModbenchError):
    """A checkpoint that the run resuming it cannot take (``load_checkpoint``): nothing of it
    should be used; the run starts again from epoch 0 once the checkpoint is set aside."""


def _old(directory: Path) -> Path:
    return directory.with_name(directory.name + ".old")


def checkpoint_paths(directory: Path) -> list[Path]:
    """What a checkpoint folder ``directory`` leaves on disk: itself, its ``.old`` copy (a kill
    between the two renames of ``save_checkpoint``) and its ``.tmp`` (a kill mid-write), those that
    exist: what is set aside together when the checkpoint does not match its run."""
    candidates = (directory, _old(directory), directory.with_name(directory.name + ".tmp"))
    return [path for path in candidates if os.path.lexists(path)]


def _complete_checkpoint(directory: Path) -> Path | None:
    """The folder of the last complete checkpoint: ``directory``, or its ``.old`` copy if the run
    was killed between the two renames of ``save_checkpoint``; None if there is none."""
    for candidate in (directory, _old(directory)):
        if candidate.is_dir() and os.path.lexists(candidate / META):
            return candidate
    return None


def _read_meta(found: Path) -> Any:
    return json.loads(read_regular_text(found / META))


def checkpoint_epoch(directory: Path) -> int | None:
    """The epoch a run would resume after, from its checkpoint folder; None without a checkpoint
    or with one that cannot be read (``checkpoint_problem`` says why)."""
    found = _complete_checkpoint(directory)
    if found is None:
        return None
    try:
        epoch = _read_meta(found)["counters"]["epoch"]
    except (OSError, ValueError, KeyError, TypeError, RecursionError):
        return None
    return epoch if type(epoch) is int else None


def checkpoint_run(directory: Path) -> dict[str, Any] | None:
    """The run (``{"key": ..., "config": ...}``) the checkpoint in ``directory`` records it belongs
    to; None without a checkpoint, or for one that records none or whose record is unreadable."""
    found = _complete_checkpoint(directory)
    if found is None or not os.path.lexists(found / RUN_FILE):
        return None
    try:
        run = json.loads(read_regular_text(found / RUN_FILE))
    except (OSError, ValueError, RecursionError):
        return None
    return run if isinstance(run, dict) else None


def claim_checkpoint(directory: Path, run: dict[str, Any]) -> None:
    """Record in the checkpoint folder ``directory`` that it belongs to ``run`` (``{"key": ...,
    "config": ...}``, as ``checkpoint_problem`` compares it), before the run trains: in a complete
    checkpoint that records no run (one made before the record existed, checked already), or in
    the folder the run's first checkpoint will replace."""
    found = _complete_checkpoint(directory)
    if found is not None:
        if not os.path.lexists(found / RUN_FILE):
            write_json(found / RUN_FILE, run)
        return
    for path in checkpoint_paths(directory):  # nothing complete: leftovers of an attempt that wrote none
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()
    write_json(directory / RUN_FILE, run)


def differences(recorded: dict[str, Any], expected: dict[str, Any]) -> str:
    """How the config ``recorded`` differs from ``expected``, in a few words: ``seed 0``,
    ``budget.epochs 5``, ... (the recorded values, at most three)."""
    parts = []
    for key, value in expected.items():
        got = recorded.get(key)
        if got == value:
            continue
        if isinstance(got, dict) and isinstance(value, dict):
            parts += [f"{key}.{k} {json.dumps(got.get(k))}" for k in sorted({*got, *value})
                      if got.get(k) != value.get(k)]  # fmt: skip
        else:
            parts.append(f"{key} {json.dumps(got)}" if key in recorded else f"no {key}")
    return ", ".join(parts[:3]) + (", ..." if len(parts) > 3 else "") if parts else "the same fields"


_GENERATORS = ("PCG64", "PCG64DXSM", "Philox", "SFC64", "MT19937")
_POINT_FIELDS = {f.name for f in fields(EvalPoint)}
#: The fields every evaluation of a checkpoint's curve has (those added later have defaults)
_POINT_REQUIRED = {f.name for f in fields(EvalPoint) if f.default is MISSING and f.default_factory is MISSING}
_RATES = ("module_success", "handover_behind")


def _generator_problem(state: Any) -> str | None:
    """Why numpy would refuse ``state`` as a bit generator's state (None: it takes it)."""
    name = state.get("bit_generator") if isinstance(state, dict) else None
    if name not in _GENERATORS:
        return f"a generator state of no known bit generator ({str(state)[:60]})"
    try:
        getattr(np.random, name)().state = state
    except (TypeError, ValueError, KeyError, OverflowError) as error:
        return f"a {name} state numpy refuses ({error})"
    return None


def _number(value: Any) -> Any:
    return float(value) if type(value) in (int, float) else value


def _curve_rows(curve: list[Any]) -> list[dict[str, Any]] | str:
    """A checkpoint's curve as the rows ``curve.csv`` would get (numbers as floats, for
    ``check_curve``), or what is wrong with its points."""
    rows = []
    for i, point in enumerate(curve):
        if not isinstance(point, dict) or not _POINT_REQUIRED <= set(point) <= _POINT_FIELDS:
            return f"curve point {i} is not an evaluation's fields"
        point = {**{k: {} for k in _RATES}, **point}
        if not all(isinstance(point[k], dict) and all(isinstance(m, str) for m in point[k]) for k in _RATES):
            return f"curve point {i}: its module rates are not tables of module names"
        row = {k: _number(v) for k, v in point.items() if k not in _RATES}
        row.update({f"success/{m}": _number(v) for m, v in point["module_success"].items()})
        row.update({f"behind/{m}": _number(v) for m, v in point["handover_behind"].items()})
        rows.append(row)
    return rows


def _meta_problem(meta: Any, run: dict[str, Any] | None) -> str | None:
    """What in a checkpoint's metadata does not match the run ``run`` would resume it (None:
    nothing): see ``checkpoint_problem``."""
    if not isinstance(meta, dict) or not all(
        isinstance(meta.get(k), t) for k, t in
        (("learners", list), ("envs", dict), ("curve", list), ("explore_rng", dict), ("counters", dict))
    ):  # fmt: skip
        return "incomplete checkpoint metadata"
    learners, counters = meta["learners"], meta["counters"]
    if not learners:
        return "a checkpoint of no learners"
    for i, learner in enumerate(learners):
        optimizers = learner.get("optimizers") if isinstance(learner, dict) else None
        if not isinstance(optimizers, dict) or not all(
            isinstance(optimizers.get(k), dict) for k in ("actor_optimizer", "critic_optimizer")
        ):
            return f"learner {i}: incomplete learner state"
        if type(learner.get("buffer_stored")) is not int or learner["buffer_stored"] < 0:
            return f"learner {i}: buffer_stored = {learner.get('buffer_stored')!r}"
        if (problem := _generator_problem(learner.get("rng"))) is not None:
            return f"learner {i}: {problem}"
    if (problem := _generator_problem(meta["explore_rng"])) is not None:
        return f"exploration: {problem}"
    for name in ("train", "eval"):
        states = meta["envs"].get(name)
        if not isinstance(states, list) or not states:
            return f"no generator states of the {name} environment"
        for state in states:
            if (problem := _generator_problem(state)) is not None:
                return f"{name} environment: {problem}"
    epoch = counters.get("epoch")
    if not all(type(counters.get(k)) is int and counters[k] >= 0 for k in ("epoch", "env_steps", "updates")):
        return f"counters {counters} are not counts"
    wall = counters.get("wall_s")
    if type(wall) not in (int, float) or not math.isfinite(wall) or wall < 0:
        return f"counters: wall_s = {wall!r} is not a number of seconds"
    rows = _curve_rows(meta["curve"])
    if isinstance(rows, str):
        return rows
    problem = check_curve(rows)
    if problem is not None:
        return f"its curve: {problem.replace('curve.csv ', '')}"
    if len(rows) != epoch + 1:
        return f"counters at epoch {epoch}, its curve at epoch {len(rows) - 1}"
    if (rows[-1]["env_steps"], rows[-1]["updates"]) != (counters["env_steps"], counters["updates"]):
        return "counters and the curve's last evaluation disagree on env steps or updates"
    if run is not None:
        budget = run["config"].get("budget") if isinstance(run.get("config"), dict) else None
        epochs = budget.get("epochs") if isinstance(budget, dict) else None
        if type(epochs) is int and epoch > epochs:
            return f"a checkpoint after epoch {epoch} of a run of {epochs} epochs"
        problem = run_problem(rows, run["config"], finished=False)
        if problem is not None:
            return f"its curve: {problem.replace('curve.csv ', '')}"
    return None


def checkpoint_problem(directory: Path, run: dict[str, Any] | None = None) -> str | None:
    """Why the checkpoint in ``directory`` cannot be resumed from (None: none there, or sound),
    by the run ``run`` (``{"key": ..., "config": ...}``, as ``claim_checkpoint`` records it) if
    given. Read without loading the arrays: a checkpoint folder that is not a folder; files that
    are not regular files; metadata that is not what ``save_checkpoint`` writes (no learners,
    generator states numpy refuses, counters that are not counts); a curve that ``check_curve``
    refuses or that does not end at the counters' epoch; arrays without a readable safetensors
    header or without every learner's; and, with ``run``: a checkpoint that records another run
    (another key or config), counters past the run's budget or a curve its config cannot give
    (``run_problem``). Whatever needs the run's own learners is checked as it resumes
    (``load_checkpoint``)."""
    for path in (directory, _old(directory)):
        if os.path.lexists(path) and not path.is_dir():
            return f"{path}: not a checkpoint folder"
    found = _complete_checkpoint(directory)
    if found is None:
        return None
    try:
        meta = _read_meta(found)
    except (OSError, ValueError, RecursionError) as error:
        return f"{found / META}: not a checkpoint's metadata ({error})"
    owner = checkpoint_run(directory)
    if os.path.lexists(found / RUN_FILE) and owner is None:
        return f"{found / RUN_FILE}: not the record of a run"
    if run is not None and owner is not None and owner != run:
        config = owner.get("config")
        recorded: dict[str, Any] = config if isinstance(config, dict) else {}
        return (
            f"{found}: the checkpoint of another run ({owner.get('key')}: "
            f"{differences(recorded, run['config'])})"
        )
    problem = _meta_problem(meta, run)
    if problem is not None:
        return f"{found / META}: {problem}"
    try:
        if not stat.S_ISREG(os.stat(found / ARRAYS).st_mode):
            return f"{found / ARRAYS}: not a regular file"
        with safe_open(str(found / ARRAYS), framework="numpy") as handle:
            keys = list(handle.keys())
    except (OSError, ValueError, SafetensorError) as error:
        return f"{found}: unreadable checkpoint ({error})"
    prefixes = {key.split(".", 1)[0] for key in keys}
    if prefixes != {f"learner{i}" for i in range(len(meta["learners"]))}:
        return f"{found / ARRAYS}: the arrays of other learners than its metadata's"
    return None


def load_checkpoint(
    directory: Path,
    learners: list[DDPGLearner],
    explore_rng: np.random.Generator,
    envs: dict[str, gymnasium.Env],
) -> tuple[dict[str, Any], list[EvalPoint]] | None:
    """Restore a checkpoint into the given objects; None if there is none.

    ``CheckpointMismatch`` if it cannot be restored into them (``checkpoint_problem``, or what the
    learners refuse: another number of them, networks or buffers of another size): the objects may
    then hold part of it, and the caller makes them again."""
    found = _complete_checkpoint(directory)
    if found is None:
        return None
    problem = checkpoint_problem(directory)
    if problem is not None:
        raise CheckpointMismatch(problem)
    directory = found
    try:
        meta = _read_meta(directory)
        arrays = load_file(directory / ARRAYS)
    except (OSError, ValueError, RecursionError, SafetensorError) as error:
        raise CheckpointMismatch(f"{directory}: unreadable checkpoint ({error})") from None
    if len(meta["learners"]) != len(learners):
        raise CheckpointMismatch(
            f"{directory}: checkpoint of {len(meta['learners'])} learners, this run has {len(learners)}"
        )
    try:
        for i, learner in enumerate(learners):
            _check_learner_arrays(learner, f"learner{i}.", arrays, meta["learners"][i])
        for i, learner in enumerate(learners):
            _restore_learner(learner, f"learner{i}.", arrays, meta["learners"][i])
        explore_rng.bit_generator.state = meta["explore_rng"]
        for name, env in envs.items():
            for generator, state in zip(_generators(env), meta["envs"][name], strict=True):
                generator.bit_generator.state = state
    except Exception as error:  # noqa: BLE001 - whatever the learners refuse: not this run's checkpoint
        raise CheckpointMismatch(
            f"{directory}: not a checkpoint of this run ({type(error).__name__}: {error})"
        ) from None
    return meta["counters"], [EvalPoint(**p) for p in meta["curve"]]
