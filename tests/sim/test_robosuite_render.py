"""robosuite tasks render frames (robosuite's offscreen renderer), so the report's filmstrips show them."""

import base64
import io

import numpy as np
import robosuite  # noqa: F401  (a missing install fails these tests; it does not skip them)

from modbench.core.registry import task_spec
from modbench.experiments.filmstrip import filmstrips
from modbench.experiments.store import POLICY_FILE, write_finished_run
from modbench.learn.ddpg import DDPGConfig, Policy
from modbench.learn.policies import save_policy

TASK = "modbench/RobosuiteReach-v0"


def test_a_robosuite_run_gets_a_filmstrip(tmp_path):
    """A kept (here: untrained) policy of a robosuite task is replayed and drawn offscreen, in the
    filmstrip's child process (MUJOCO_GL=egl, else osmesa)."""
    from PIL import Image

    from modbench.core.modules import Composer
    from modbench.experiments.filmstrip import run_key

    spec = task_spec(TASK)
    run = tmp_path / "run"
    run.mkdir()
    config = {"agent": "mddpg", "task": TASK, "seed": 0, "budget": {"epochs": 1},
              "resolved_settings": {"decomposition": "centre"}}  # fmt: skip
    rows = [{"epoch": e, "env_steps": 100 * e, "updates": 0, "wall_s": 0.0, "success_rate": 0.0,
             "mean_return": 0.0} for e in (0, 1)]  # fmt: skip
    write_finished_run(run, config, {}, rows, {})  # a finished run of 2 evaluations
    hidden = DDPGConfig(hidden=(8,))
    policies = [Policy(v.obs_dim, v.goal_dim, 4, hidden, "cpu") for v in Composer(spec).views]
    save_policy(run / POLICY_FILE, spec, "modules", policies, run=run_key(config))
    (strip,) = filmstrips([run]).values()
    assert strip.image is not None, strip.note
    assert "every 10th step of 50" in strip.note
    image = np.asarray(Image.open(io.BytesIO(base64.b64decode(strip.image.split(",", 1)[1]))).convert("RGB"))
    assert image.shape[1] > 5 * image.shape[0]  # 6 frames (steps 0, 10, ..., 50) side by side
    first = image[16:, :150]
    assert first.std() > 10  # a scene, not a blank frame
