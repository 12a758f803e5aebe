"""The shipped three-module pick-and-place (reach -> grasp and lift -> place) end to end on Fetch
Pick-and-Place and robosuite Stack at a tiny budget: trained from the command line, run by a
matrix whose arms choose it, and reported with all three modules."""

from __future__ import annotations

import dataclasses
import json

import gymnasium
import pytest

from modbench.cli import main
from modbench.core.decompose import decomposed
from modbench.core.modules import Composer, ModuleView
from modbench.core.registry import task_spec
from modbench.experiments.matrix import load_matrix
from modbench.experiments.runner import run_matrix
from modbench.reporting.build import build_report

MODULES = ["reach_object", "grasp_lift", "place"]
TASKS = {"fetch": "modbench/FetchPickAndPlace-v0", "stack": "modbench/RobosuiteStack-v0"}
MATRIX = """name = "pick-lift-place"
seeds = [0]
[budget]
epochs = 1
cycles = 1
updates_per_cycle = 2
test_episodes = 2
""" + "".join(
    f"""
[scenario.{name}-plp]
description = "{task} with the three-module pick-and-place"
target = "{task}"

[[scenario.{name}-plp.arm]]
name = "three-modules"
agent = "mddpg"
settings = {{ transfer = "none", decomposition = "pick-lift-place" }}
"""
    for name, task in TASKS.items()
)


def test_train_with_the_three_module_decomposition_from_the_command_line(tmp_path):
    out = tmp_path / "run"
    code = main(["train", "--agent", "mddpg", "--task", TASKS["fetch"], "--set", "transfer=none",
                 "--set", "decomposition=pick-lift-place", "--epochs", "1", "--cycles", "2", "--seed", "0",
                 "--out", str(out)])  # fmt: skip
    assert code == 0
    header = next((out / "curve.csv").open()).strip().split(",")
    assert {f"success/{m}" for m in MODULES} <= set(header)


def test_a_matrix_of_pick_lift_place_arms_runs_and_reports_all_three_modules(tmp_path):
    path = tmp_path / "plp.toml"
    path.write_text(MATRIX)
    report = run_matrix(load_matrix(str(path)), tmp_path / "results", workers=1)
    assert len(report.finished) == 2 and not report.failed
    outputs = build_report(tmp_path / "results")
    metrics = json.loads(outputs.metrics.read_text())
    for name in TASKS:  # each module's own success (its hand-over; the last: the task's) in the metrics
        measured = {r["quantity"] for r in metrics["rows"] if r["scenario"] == f"{name}-plp"}
        assert {"task", *MODULES} <= measured, (name, measured)
        (run,) = [r for r in metrics["runs"] if r["scenario"] == f"{name}-plp"]
        assert run["decomposition"].startswith("pick-lift-place ")
        header = next((tmp_path / "results" / run["run"] / "curve.csv").open()).strip().split(",")
        assert {f"success/{m}" for m in MODULES} <= set(header)
    # the hand-over table lists hand-over sides only for modules handing over to a push or slide
    assert metrics["handovers"] == []


def _scripted_grasp(env, composer, seed):
    """Open and go to the object, close on it, lift it: the composer's active module and the
    built-in hand-overs at each phase's end."""
    import numpy as np

    obs, _ = env.reset(seed=seed)
    active = [composer.reset(obs["observation"], obs["desired_goal"])]
    views = {m.name: v for m, v in zip(composer.task.modules, composer.views, strict=True)}
    spec = composer.task
    closed_view = ModuleView(spec, dataclasses.replace(spec.modules[0], handover="object_in_gripper"))
    phases = {}

    def step(action):
        nonlocal obs
        obs, *_ = env.step(np.asarray(action, dtype=np.float64))
        active.append(composer.step(obs["observation"], obs["desired_goal"]))

    def state():
        o, g = obs["observation"], obs["desired_goal"]
        return bool(closed_view.hands_over(o, g)), bool(views["grasp_lift"].hands_over(o, g))

    for _ in range(40):  # over the object, then down to it, gripper open
        rel = obs["observation"][6:9]
        down = rel[2] if np.linalg.norm(rel[:2]) < 0.01 else rel[2] + 0.05
        step([*np.clip(rel[:2] * 10, -1, 1), np.clip(down * 10, -1, 1), 1.0])
    phases["open at the object"] = state()
    for _ in range(10):
        step([0.0, 0.0, 0.0, -1.0])
    phases["closed on it"] = state()
    for _ in range(10):
        step([0.0, 0.0, 1.0, -1.0])
    phases["lifted"] = state()
    return phases, active


@pytest.mark.parametrize("task", TASKS.values())
def test_the_hand_overs_hold_on_a_scripted_grasp_and_lift(task):
    env = gymnasium.make(task)
    spec = decomposed(task_spec(task), "pick-lift-place")
    try:
        phases, active = _scripted_grasp(env.unwrapped, Composer(spec), seed=0)
    finally:
        env.close()
    # (object_in_gripper, object_lifted) at the end of each phase
    assert phases == {
        "open at the object": (False, False),
        "closed on it": (True, False),
        "lifted": (True, True),
    }
    assert active[0] == 0 and 1 in active and active[-1] == 2  # reach -> grasp_lift -> place, in order
    assert active == sorted(active)
