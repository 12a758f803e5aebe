"""Filmstrips: a few frames of one deterministic test episode of a run's final policy, for the report.

The runner keeps each run's final policy (``policy.safetensors``, ``modbench.learn.policies``). A
filmstrip replays it on the first test episode of a fresh evaluation environment seeded as the
run's (``training.eval_seed``), with the task's offscreen renderer, and keeps every
``FRAME_EVERY``-th frame and the last. Nothing is trained again. The runner renders the filmstrip
of each arm's first finished run once the matrix's runs are done (``record_filmstrips``) and keeps
it in the run's folder (``filmstrip.png`` and ``filmstrip.json``, its note), where it is committed
with the run; the report only reads it (``recorded_filmstrip``).

Rendering runs in a child process (``python -m modbench.experiments.filmstrip``), so that a GL driver
that fails or crashes costs the filmstrips and not the runs: first with ``MUJOCO_GL=egl``, then
``osmesa`` for what egl could not render. A run without a kept policy, or a task without an
``rgb_array`` renderer, gets a note saying so instead of frames; so does a policy that records
another run than the folder's (``policy_run_problem``: a file copied from another arm). A policy
kept before policies recorded their run is rendered, and its note says it was not checked.
"""

from __future__ import annotations

import base64
import io
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from modbench.core.files import atomic_write_bytes, read_json, write_json
from modbench.core.records import config_digest
from modbench.experiments.store import POLICY_FILE, CorruptRunError, read_run

FRAME_EVERY = 10  # at least; longer episodes keep every n-th step so that a strip has at most MAX_FRAMES
MAX_FRAMES = 7
FRAME_PIXELS = 150  # height (and width) of each frame in the strip
GL_BACKENDS = ("egl", "osmesa")
TIMEOUT_S = 120.0  # the child's budget: its start, plus this again per 10 runs


@dataclass(frozen=True)
class Filmstrip:
    image: str | None  # the strip as a PNG data URI; None where it could not be made
    note: str  # what it shows, or why there is none


def filmstrips(run_dirs: list[Path]) -> dict[Path, Filmstrip]:
    """A filmstrip (or the reason for none) for each run folder."""
    out: dict[Path, Filmstrip] = {}
    todo = []
    for run_dir in run_dirs:
        if (run_dir / POLICY_FILE).is_file():
            todo.append(run_dir)
        else:
            agent = _agent_of(run_dir)
            out[run_dir] = Filmstrip(None, f"no kept policy in {run_dir.name}: agent {agent} keeps none if "
                                           "its actor is not a plain policy network (the multi-task "
                                           "baselines, sb3_ddpg_her), and runs made before runs kept their "
                                           "policy have none")  # fmt: skip
    errors: dict[Path, list[str]] = {d: [] for d in todo}
    for backend in GL_BACKENDS:
        if not todo:
            break
        results = _render_in_child(todo, backend)
        for run_dir, result in zip(todo, results, strict=True):
            if result.get("image"):
                out[run_dir] = Filmstrip(result["image"], result["note"])
            else:
                errors[run_dir].append(f"{backend}: {result['error']}")
                if result.get("final"):  # no renderer would help (no policy that fits, no rgb_array)
                    out[run_dir] = Filmstrip(None, result["error"])
        todo = [d for d in todo if d not in out]
    for run_dir in todo:
        out[run_dir] = Filmstrip(None, "could not render (" + "; ".join(errors[run_dir]) + ")")
    return out


FILMSTRIP_IMAGE = "filmstrip.png"  # in a run's folder: the strip the runner rendered
FILMSTRIP_NOTE = "filmstrip.json"  # beside it: {"note": what it shows, or why there is none}
DATA_URI = "data:image/png;base64,"


def record_filmstrips(run_dirs: list[Path]) -> None:
    """Render the filmstrip of each of ``run_dirs`` that has a kept policy and no recorded
    filmstrip yet, and keep it in the run's folder (``FILMSTRIP_IMAGE``, ``FILMSTRIP_NOTE``)."""
    todo = [d for d in run_dirs if (d / POLICY_FILE).is_file() and not (d / FILMSTRIP_NOTE).is_file()]
    for run_dir, strip in (filmstrips(todo) if todo else {}).items():
        if strip.image is not None:
            atomic_write_bytes(
                run_dir / FILMSTRIP_IMAGE, base64.b64decode(strip.image.removeprefix(DATA_URI))
            )
        write_json(run_dir / FILMSTRIP_NOTE, {"note": strip.note, "image": strip.image is not None})


def recorded_filmstrip(run_dir: Path) -> Filmstrip:
    """The filmstrip the runner kept in ``run_dir`` (read only), or why there is none."""
    record = read_json(run_dir / FILMSTRIP_NOTE)
    if not isinstance(record, dict) or not isinstance(record.get("note"), str):
        agent = _agent_of(run_dir)
        return Filmstrip(
            None,
            f"no filmstrip in {run_dir.name}: the runner renders one from a run's kept policy once "
            f"its matrix is done; agent {agent} keeps none if its actor is not a plain policy network "
            "(the multi-task baselines, sb3_ddpg_her), nor do runs committed without their policy",
        )
    image = run_dir / FILMSTRIP_IMAGE
    if not record.get("image") or not image.is_file():
        return Filmstrip(None, record["note"])
    return Filmstrip(DATA_URI + base64.b64encode(image.read_bytes()).decode("ascii"), record["note"])


def _render_in_child(run_dirs: list[Path], backend: str) -> list[dict[str, Any]]:
    env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
    try:
        done = subprocess.run(
            [sys.executable, "-m", "modbench.experiments.filmstrip"],
            input=json.dumps([str(d) for d in run_dirs]),
            capture_output=True,
            text=True,
            env=env,
            timeout=TIMEOUT_S * (1 + len(run_dirs) / 10),
        )
    except subprocess.TimeoutExpired:
        return [{"error": "the renderer did not finish in time"} for _ in run_dirs]
    try:
        results = json.loads(done.stdout.strip().splitlines()[-1])
        assert isinstance(results, list) and len(results) == len(run_dirs)
        return results
    except (IndexError, ValueError, AssertionError):
        last = (done.stderr.strip().splitlines() or [f"exit code {done.returncode}"])[-1]
        return [{"error": f"the renderer failed ({last[:200]})"} for _ in run_dirs]


# --- in the child process ------------------------------------------------------------------------


def frame_stride(max_episode_steps: int) -> int:
    """Every how many steps a strip keeps a frame: ``FRAME_EVERY``, or a multiple of it that keeps
    at most ``MAX_FRAMES`` frames (the first included) of an episode of ``max_episode_steps``."""
    stride = FRAME_EVERY
    while max_episode_steps // stride + 1 > MAX_FRAMES:
        stride += FRAME_EVERY
    return stride


class _FrameRecorder:
    """Wraps an env: renders at reset, then every ``stride`` steps and at the last step."""

    def __init__(self, env: Any, stride: int) -> None:
        self.env = env
        self.stride = stride
        self.frames: list[tuple[int, np.ndarray]] = []
        self.steps = 0

    def reset(self, **kwargs: Any) -> Any:
        out = self.env.reset(**kwargs)
        self.frames, self.steps = [(0, self.env.render())], 0
        return out

    def step(self, action: np.ndarray) -> Any:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        if self.steps % self.stride == 0 or terminated or truncated:
            self.frames.append((self.steps, self.env.render()))
        return obs, reward, terminated, truncated, info


def _strip(frames: list[tuple[int, np.ndarray]]) -> str:
    from PIL import Image, ImageDraw

    gap = 4
    strip = Image.new("RGB", (len(frames) * (FRAME_PIXELS + gap) - gap, FRAME_PIXELS + 16), "white")
    draw = ImageDraw.Draw(strip)
    for i, (step, frame) in enumerate(frames):
        image = Image.fromarray(np.asarray(frame, dtype=np.uint8)).resize((FRAME_PIXELS, FRAME_PIXELS))
        strip.paste(image, (i * (FRAME_PIXELS + gap), 16))
        draw.text((i * (FRAME_PIXELS + gap) + 2, 2), f"step {step}", fill="black")
    buffer = io.BytesIO()
    strip.save(buffer, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


class _Unrenderable(Exception):
    """No GL backend would help: the run or its task cannot give frames."""


def _agent_of(run_dir: Path) -> str:
    """The agent of the run in ``run_dir``, for a note ("?" where its files cannot be read)."""
    try:
        return read_run(run_dir).agent
    except CorruptRunError:
        return "?"


def run_key(config: dict[str, Any]) -> str:
    """The key of the run whose ``config.json`` is ``config`` (``RunSpec.key``)."""
    return f"{config.get('scenario')}.{config.get('arm')}.seed{config.get('seed')}.{config_digest(config)}"


def policy_run_problem(run_dir: Path, config: dict[str, Any], recorded: str | None) -> str:
    """Check that the kept policy, which records the run ``recorded``, is the run's of ``run_dir``
    (``config``, its ``config.json``): ``_Unrenderable`` saying so if it is another run's; what the
    note adds ("" when checked; a remark for a policy kept before policies recorded their run,
    rendered unchecked so that older runs still have a filmstrip)."""
    if recorded is None:
        return " (its policy file predates run records: not checked to be this run's)"
    expected = run_key(config)
    if recorded != expected:
        raise _Unrenderable(
            f"{run_dir / POLICY_FILE} is the policy of run {recorded}, not of this run ({expected}): "
            "a file copied from another run is not shown as this run's"
        )
    return ""


def _replay(run_dir: Path, envs: dict[str, Any]) -> dict[str, Any]:
    from modbench.core.episodes import run_episode
    from modbench.core.modules import Composer
    from modbench.core.registry import make_task
    from modbench.learn.policies import PolicyController, PolicyFileError, load_policy
    from modbench.learn.training import eval_seed

    try:
        run = read_run(run_dir)
    except CorruptRunError as error:
        raise _Unrenderable(str(error)) from None
    task, seed, config = run.task, run.seed, run.config
    spec = run.task_spec()
    try:
        saved = load_policy(run_dir / POLICY_FILE, spec)
    except PolicyFileError as error:
        raise _Unrenderable(str(error)) from None
    unchecked = policy_run_problem(run_dir, config, saved.run)
    if task not in envs:
        probe = make_task(task)
        modes = probe.metadata.get("render_modes", [])
        probe.close()
        if "rgb_array" not in modes:
            raise _Unrenderable(f"{task} renders no frames (its adapter has no rgb_array renderer)")
        envs[task] = make_task(task, render_mode="rgb_array")
    recorder = _FrameRecorder(envs[task], frame_stride(spec.max_episode_steps))
    composer = Composer(spec)
    episode = run_episode(recorder, composer, PolicyController(saved, composer), None, seed=eval_seed(seed))  # type: ignore[arg-type]
    outcome = "the task succeeded" if episode.success else "the task did not succeed"
    note = (
        f"seed {seed}, the first test episode of the run's evaluation seed, every {recorder.stride}th "
        f"step of {len(episode)}: {outcome}{unchecked}"
    )
    return {"image": _strip(recorder.frames), "note": note}


def main() -> None:
    from modbench.experiments.builtins import load_builtin_tasks

    load_builtin_tasks()
    envs: dict[str, Any] = {}
    results = []
    for run_dir in json.loads(sys.stdin.read()):
        try:
            results.append(_replay(Path(run_dir), envs))
        except _Unrenderable as error:
            results.append({"error": str(error), "final": True})
        except Exception as error:  # noqa: BLE001 - one run's failure costs its filmstrip only
            results.append({"error": f"{type(error).__name__}: {str(error)[:300]}"})
    for env in envs.values():
        env.close()
    print(json.dumps(results))


if __name__ == "__main__":
    main()
