"""A run keeps its final policy; the kept policy acts as the trained one did; filmstrips replay it."""

import base64
import io
import json

import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

from modbench.baselines.ddpg_her import MonolithicController
from modbench.baselines.pretraining import CANONICAL_DIM, CanonicalController
from modbench.core.budget import Budget
from modbench.core.episodes import run_episode
from modbench.core.modules import Composer
from modbench.core.registry import make_task, task_spec
from modbench.experiments.filmstrip import FRAME_EVERY, MAX_FRAMES, filmstrips, frame_stride
from modbench.experiments.store import POLICY_FILE
from modbench.learn.agents import TargetRun
from modbench.learn.ddpg import DDPGConfig, DDPGLearner
from modbench.learn.policies import PolicyController, PolicyFileError, load_policy
from modbench.learn.training import eval_seed, train_loop
from modbench.mddpg.agent import ModularController

CONFIG = DDPGConfig(hidden=(16, 16), batch_size=16)
TINY = Budget(epochs=2, cycles=2, updates_per_cycle=3, test_episodes=2)
TASK = "modbench/ToyPush-v0"


def _reward(env):
    return lambda achieved, desired: env.unwrapped.compute_reward(achieved, desired, None)


def _controller(kind, spec, env):
    composer = Composer(spec)
    if kind == "task":
        obs_dim = env.observation_space["observation"].shape[0]
        learner = DDPGLearner(obs_dim, 3, 4, 50, _reward(env), CONFIG, seed=0)
        return MonolithicController(learner)
    if kind == "canonical":
        learner = DDPGLearner(CANONICAL_DIM, 3, 4, 50, _reward(env), CONFIG, seed=0)
        return CanonicalController(learner, spec)
    learners = [
        DDPGLearner(v.obs_dim, v.goal_dim, 4, 50, v.compute_reward, CONFIG, seed=i)
        for i, v in enumerate(composer.views)
    ]
    return ModularController(composer.views, learners)


@pytest.fixture(scope="module", params=["task", "modules", "canonical"])
def trained(request, tmp_path_factory):
    """A controller trained by the shared loop (its learners hold the final state) and its checkpoint."""
    checkpoint = tmp_path_factory.mktemp(request.param)
    spec = task_spec(TASK)
    env, eval_env = make_task(TASK), make_task(TASK)
    controller = _controller(request.param, spec, env)
    run = TargetRun(TASK, spec, TINY, 0, env, eval_env, CONFIG.batch_size, None, checkpoint)
    train_loop(run, Composer(spec), controller)
    return request.param, controller, checkpoint


def _episode(actor, seed):
    env = make_task(TASK)
    try:
        return run_episode(env, Composer(task_spec(TASK)), actor, None, seed=seed)
    finally:
        env.close()


def test_the_kept_policy_acts_exactly_as_the_trained_controller(trained):
    kind, controller, checkpoint = trained
    spec = task_spec(TASK)
    saved = load_policy(checkpoint / POLICY_FILE, spec)
    assert saved.observe == kind and len(saved.policies) == len(controller.learners)
    replay = PolicyController(saved, Composer(spec))
    for seed in (eval_seed(0), 7):
        original, again = _episode(controller, seed), _episode(replay, seed)
        np.testing.assert_array_equal(original.actions, again.actions)
        assert original.success == again.success


def _tampered(tmp_path, checkpoint, change):
    tensors = load_file(str(checkpoint / POLICY_FILE))
    from safetensors import safe_open

    with safe_open(str(checkpoint / POLICY_FILE), framework="numpy") as handle:
        metadata = dict(handle.metadata())
    tensors, metadata = change(tensors, metadata)
    path = tmp_path / POLICY_FILE
    save_file(tensors, str(path), metadata=metadata)
    return path


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda t, m: (t, {**m, "format": "other"}), "not a modbench policy file"),
        (lambda t, m: (t, {**m, "observe": "pixels"}), "unknown observer 'pixels'"),
        (lambda t, m: (t, {**m, "task": "modbench/ToyReach-v0"}), "acts on modbench/ToyReach-v0"),
        (lambda t, m: (t, {**m, "config": "{"}), "malformed DDPG settings"),
        (lambda t, m: ({k: v for k, v in t.items() if "obs_norm" not in k}, m), "does not fit"),
        (
            lambda t, m: ({k: v[:1] if k.endswith("actor.0.weight") else v for k, v in t.items()}, m),
            "does not fit",
        ),
    ],
)
def test_a_tampered_policy_file_is_refused_with_one_line(tmp_path, trained, change, message):
    _, _, checkpoint = trained
    path = _tampered(tmp_path, checkpoint, change)
    with pytest.raises(PolicyFileError) as error:
        load_policy(path, task_spec(TASK))
    assert message in str(error.value) and "\n" not in str(error.value)


def test_a_file_that_is_not_safetensors_is_refused(tmp_path):
    path = tmp_path / POLICY_FILE
    path.write_bytes(b"\x80\x04 not a policy")
    with pytest.raises(PolicyFileError, match="not a readable policy file"):
        load_policy(path, task_spec(TASK))


def test_a_multi_task_actor_is_not_kept_and_the_run_still_finishes(tmp_path):
    from modbench.experiments.matrix import train_spec
    from modbench.experiments.runner import run_one

    settings = {"sources": ["modbench/ToyReach-v0"], "hidden": [16, 16], "batch_size": 16}
    spec = train_spec("mtl_onehot", settings, TASK, TINY, 0)
    rows = run_one(spec, tmp_path / "run", None, **spec.config())
    assert len(rows) == TINY.epochs + 1
    assert (tmp_path / "run" / "DONE").exists() and not (tmp_path / "run" / POLICY_FILE).exists()


def test_frames_are_kept_every_tenth_step_and_at_most_max_frames():
    assert frame_stride(50) == FRAME_EVERY
    assert frame_stride(100) // FRAME_EVERY * FRAME_EVERY == frame_stride(100)
    assert 100 // frame_stride(100) + 1 <= MAX_FRAMES < 100 // (frame_stride(100) - FRAME_EVERY) + 1


def test_the_toy_renders_the_table_from_above():
    env = make_task("modbench/ToyPush-v0", render_mode="rgb_array")
    env.reset(seed=3)
    frame = env.render()
    toy = env.unwrapped
    assert frame.shape == (128, 128, 3) and frame.dtype == np.uint8
    row, column = int((1 - toy._ee[1]) * 128), int(toy._ee[0] * 128)  # the point mass is drawn black
    assert frame[row, column].tolist() == [20, 20, 20]
    plain = make_task("modbench/ToyPush-v0")
    plain.reset(seed=3)
    assert plain.render() is None  # no render mode: no frames


def _run_folder(tmp_path, name, agent="mddpg"):
    from modbench.experiments.matrix import train_spec
    from modbench.experiments.runner import run_one

    spec = train_spec(agent, {"hidden": [16, 16], "batch_size": 16}, TASK, TINY, 0)
    run_one(spec, tmp_path / name, None, **spec.config())
    return tmp_path / name


def test_filmstrips_replay_the_kept_policy_and_say_why_where_they_cannot(tmp_path):
    from PIL import Image

    good = _run_folder(tmp_path, "good")
    without = _run_folder(tmp_path, "without", agent="ddpg_her")
    (without / POLICY_FILE).unlink()
    broken = _run_folder(tmp_path, "broken")
    (broken / POLICY_FILE).write_bytes(b"not safetensors")
    strips = filmstrips([good, without, broken])
    image = Image.open(io.BytesIO(base64.b64decode(strips[good].image.split(",", 1)[1])))
    assert image.width > 5 * image.height  # 6 frames (steps 0, 10, ..., 50) side by side
    assert "every 10th step of 50" in strips[good].note
    assert strips[without].image is None and "no kept policy" in strips[without].note
    assert strips[broken].image is None and "not a readable policy file" in strips[broken].note
    assert json.loads((good / "config.json").read_text())["agent"] == "mddpg"


def _pixels(strip):
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(base64.b64decode(strip.image.split(",", 1)[1]))).convert("RGB"))


def test_a_filmstrip_shows_the_runs_trained_policy_not_an_untrained_one(tmp_path):
    """The report's filmstrip of a run replays its kept ``policy.safetensors`` (README: the
    report's filmstrips): it is, pixel for pixel, the first test episode of the run's evaluation
    seed acted by that policy, and it differs from the filmstrip of an untrained policy of the
    same task, seed and shapes (each strip rendered by its own child process)."""
    import shutil

    import torch

    from modbench.experiments.filmstrip import _FrameRecorder, _strip
    from modbench.learn.ddpg import Policy
    from modbench.learn.policies import save_policy

    spec = task_spec(TASK)
    trained = _run_folder(tmp_path, "trained")
    kept = load_policy(trained / POLICY_FILE, spec)
    untrained = tmp_path / "untrained"
    shutil.copytree(trained, untrained)
    torch.manual_seed(0)
    fresh = [Policy(p.obs_dim, p.goal_dim, p.action_dim, p.config, "cpu") for p in kept.policies]
    save_policy(untrained / POLICY_FILE, spec, kept.observe, fresh)
    (trained_strip,) = filmstrips([trained]).values()
    (untrained_strip,) = filmstrips([untrained]).values()
    assert trained_strip.image and untrained_strip.image, (trained_strip.note, untrained_strip.note)
    a, b = _pixels(trained_strip), _pixels(untrained_strip)
    assert a.shape == b.shape and not np.array_equal(a, b)
    # the trained strip is the kept policy's episode, replayed here
    env = make_task(TASK, render_mode="rgb_array")
    try:
        recorder = _FrameRecorder(env, frame_stride(spec.max_episode_steps))
        composer = Composer(spec)
        run_episode(recorder, composer, PolicyController(kept, composer), None, seed=eval_seed(0))
    finally:
        env.close()
    np.testing.assert_array_equal(a, _pixels(type(trained_strip)(_strip(recorder.frames), "")))
