"""Agents and tasks of one's own, as plugins (README: "Plugins"): a Python file outside the repository
registers them, a matrix names it (``plugins``) or the command line does (``--plugin``); its runs
train in spawned workers that import it again, its content is part of their keys (editing it makes
them pending) while the runs of the shipped agents keep theirs, and a bad plugin is one line, exit 2."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from modbench.cli import main
from modbench.core.errors import ModbenchError
from modbench.experiments.matrix import load_matrix
from modbench.experiments.runner import plan, run_matrix
from modbench.reporting.build import build_report

#: The worked example: a user's agent, Stable-Baselines3 SAC with its HerReplayBuffer, evaluated
#: with modbench's protocol (deterministic test episodes after every epoch; epoch 0 before training).
AGENT_PLUGIN = '''"""My agent: Stable-Baselines3 SAC + HerReplayBuffer, with modbench's evaluation."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from modbench.core.modules import Composer
from modbench.core.registry import task_spec
from modbench.core.budget import Budget, EvalPoint
from modbench.learn.agents import Agent, TargetRun, register_agent
from modbench.learn.base import AgentSettings
from modbench.learn.training import eval_seed, evaluate


@dataclass(frozen=True)
class SACHerSettings(AgentSettings):  # typed fields with defaults: what --set and a matrix take
    learning_rate: float = 1e-3
    hidden: int = 64
    n_sampled_goal: int = 4


class _Deterministic:  # how modbench's evaluation drives the SB3 model
    def __init__(self, model: Any) -> None:
        self.model = model

    def act(self, obs: dict[str, np.ndarray], active: int, rng: Any) -> np.ndarray:
        return np.asarray(self.model.predict(obs, deterministic=True)[0], dtype=np.float32)


class SACHerAgent(Agent):
    """SB3 SAC + HerReplayBuffer (a plugin's agent)"""

    Settings = SACHerSettings  # what 'modbench agents' lists

    def __init__(self, device: str = "cpu", **settings: Any) -> None:
        self.device, self.own, self.info = device, SACHerSettings(**settings), {}
        self.own.check("sac_her")  # a bad type or value: one line naming the setting

    def settings(self) -> dict[str, Any]:  # recorded as the run's resolved_settings
        return {**self.own.record(), "device": self.device}

    def batch_size(self, budget: Budget) -> int:
        return 256 * budget.workers_equivalent

    def fit(self, run: TargetRun) -> list[EvalPoint]:
        from stable_baselines3 import SAC, HerReplayBuffer

        spec, budget = task_spec(run.task_id), run.budget
        horizon, episodes = spec.max_episode_steps, budget.episodes_per_cycle
        her = {"n_sampled_goal": self.own.n_sampled_goal, "goal_selection_strategy": "future"}
        model = SAC(
            "MultiInputPolicy", run.env, replay_buffer_class=HerReplayBuffer, replay_buffer_kwargs=her,
            learning_rate=self.own.learning_rate, batch_size=run.batch_size, gamma=1 - 1 / horizon,
            train_freq=(episodes, "episode"), gradient_steps=budget.updates_per_cycle,
            learning_starts=episodes * horizon - 1, policy_kwargs={"net_arch": [self.own.hidden] * 2},
            seed=run.seed, device=self.device, verbose=0,
        )
        composer, actor = Composer(spec), _Deterministic(model)
        run.eval_env.reset(seed=eval_seed(run.seed))
        start, curve = time.perf_counter(), []
        for epoch in range(budget.epochs + 1):  # epoch 0: before training
            if epoch > 0:
                model.learn(budget.cycles * episodes * horizon, reset_num_timesteps=epoch == 1)
            result = evaluate(run.eval_env, composer, actor, budget.test_episodes)
            curve.append(EvalPoint(
                epoch, int(model.num_timesteps), int(model._n_updates), time.perf_counter() - start,
                result.success_rate, result.mean_return, result.module_success, result.handover_behind,
            ))
            if run.on_epoch is not None:
                run.on_epoch(curve[-1])
            if budget.stops_after(curve):
                break
        return curve


register_agent("sac_her", SACHerAgent)
'''

#: A user's task: a dot on a unit table reaching a goal, with one reach module.
TASK_PLUGIN = '''"""My task: a dot reaches a goal on a unit table (one reach module)."""

from __future__ import annotations

import numpy as np

from modbench.core.registry import register_task
from modbench.core.spec import ModuleSpec, TaskSpec
from modbench.core.task import GoalTask

SPEC = TaskSpec(
    id="mylab/DotReach-v0", simulator="numpy", robot="dot", max_episode_steps=20,
    features=("ee_pos", "ee_velp"), distance_threshold=0.05, description="a dot reaches a goal",
    modules=(ModuleSpec("reach", "reach", ("ee_pos", "ee_velp"), "ee_pos", "task_goal"),),
)


class DotReach(GoalTask):
    metadata = {"render_modes": []}

    def __init__(self, render_mode=None):
        super().__init__(SPEC)
        self.render_mode = render_mode
        self._ee, self._vel, self._goal = np.zeros(3), np.zeros(3), np.zeros(3)

    def _point(self):
        return np.array([*self.np_random.uniform(0.2, 0.8, size=2), 0.0])

    def _obs(self):
        return {"observation": np.concatenate([self._ee, self._vel]), "achieved_goal": self._ee.copy(),
                "desired_goal": self._goal.copy()}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._ee, self._vel, self._goal = self._point(), np.zeros(3), self._point()
        while np.linalg.norm(self._goal - self._ee) < 0.1:
            self._goal = self._point()
        obs = self._obs()
        return obs, {"is_success": np.float32(self.compute_success(self._ee, self._goal))}

    def step(self, action):
        old = self._ee
        self._ee = np.clip(old + np.r_[np.clip(np.asarray(action, float)[:2], -1, 1) * 0.05, 0.0], 0, 1)
        self._vel = self._ee - old
        obs = self._obs()
        info = {"is_success": np.float32(self.compute_success(self._ee, self._goal))}
        return obs, float(self.compute_reward(self._ee, self._goal, info)), False, False, info


register_task(SPEC, f"{__name__}:DotReach")
'''

BUDGET = """
[budget]
epochs = 2
cycles = 3
updates_per_cycle = 10
test_episodes = 5
"""

#: The user's agent beside the shipped M-DDPG (its reach module from ToyReach) and DDPG+HER, on
#: ToyPush, in a scenario of the matrix's own.
SCENARIO = """
[scenario.toy-push-mine]
description = "ToyPush: my SAC+HER beside M-DDPG from ToyReach and DDPG+HER"
target = "modbench/ToyPush-v0"
"""
COMPARE = 'compare = [["sac_her", "mddpg-from-reach"]]\n'  # the user's agent against M-DDPG: a declared pair
MINE = """
[[scenario.toy-push-mine.arm]]
name = "sac_her"
agent = "sac_her"
settings = { hidden = 32 }
"""
SHIPPED = """
[[scenario.toy-push-mine.arm]]
name = "mddpg-from-reach"
agent = "mddpg"
settings = { transfer = "none", sources = { reach_object = "modbench/ToyReach-v0:reach" } }

[[scenario.toy-push-mine.arm]]
name = "ddpg_her"
agent = "ddpg_her"
"""
MATRIX = (
    'name = "my-agent"\nplugins = ["my_agents.py"]\nseeds = [0]\n'
    + BUDGET
    + SCENARIO
    + COMPARE
    + MINE
    + SHIPPED
)


#: The user's task (``TASK_PLUGIN`` in ``my_task.py``) as a scenario's target.
DOT_MATRIX = """name = "dot"
plugins = ["my_task.py"]
seeds = [0]

[budget]
epochs = 1
cycles = 2
updates_per_cycle = 2
test_episodes = 2

[scenario.dot-reach]
description = "my task: M-DDPG from scratch against DDPG+HER"
target = "mylab/DotReach-v0"

[[scenario.dot-reach.arm]]
name = "mddpg-scratch"
agent = "mddpg"
settings = { transfer = "none" }

[[scenario.dot-reach.arm]]
name = "ddpg_her"
agent = "ddpg_her"
"""


def _modbench(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "modbench", *args], cwd=cwd, capture_output=True, text=True, timeout=600
    )


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder outside the repository: the plugin, the matrix, and its results run with 2 workers."""
    folder = tmp_path_factory.mktemp("study")
    (folder / "my_agents.py").write_text(AGENT_PLUGIN)
    (folder / "study.toml").write_text(MATRIX)
    report = run_matrix(load_matrix(str(folder / "study.toml")), folder / "results", workers=2)
    assert not report.failed, report.failed
    assert len(report.finished) == 3
    return folder


def test_a_plugin_agent_runs_beside_the_shipped_arms_and_is_reported(study):
    results = study / "results"
    configs = {p.parent.name: json.loads(p.read_text()) for p in results.glob("*/config.json")}
    mine = [c for c in configs.values() if c["arm"] == "sac_her"]
    assert len(mine) == 1 and set(mine[0]["plugins"]) == {"my_agents.py"}
    assert mine[0]["resolved_settings"]["hidden"] == 32
    assert all("plugins" not in c for c in configs.values() if c["arm"] != "sac_her")
    key = next(k for k, c in configs.items() if c["arm"] == "sac_her")
    provenance = json.loads((results / key / "provenance.json").read_text())
    assert provenance["plugins"]["my_agents.py"] == {
        "where": str(study / "my_agents.py"),
        "sha256": mine[0]["plugins"]["my_agents.py"],
    }
    build_report(results)
    metrics = json.loads((results / "metrics.json").read_text())
    assert "sac_her" in {r["arm"] for r in metrics["rows"]}
    declared = {
        (r["arm"], r["against"]) for r in metrics["rows"] if r["metric"].endswith(":mddpg-from-reach")
    }
    assert declared == {("sac_her", "mddpg-from-reach")}  # compared as the scenario's declared pair


def test_editing_the_plugin_makes_its_runs_pending_and_no_other(study):
    matrix, plugin = study / "study.toml", study / "my_agents.py"
    before = {p.spec.arm: p for p in plan(load_matrix(str(matrix)), study / "results")}
    assert {arm: p.status for arm, p in before.items()} == dict.fromkeys(before, "finished")
    try:
        plugin.write_text(AGENT_PLUGIN + "# tuned\n")
        after = {p.spec.arm: p for p in plan(load_matrix(str(matrix)), study / "results")}
        with pytest.raises(ModbenchError, match="changed since the run's key was made"):
            before["sac_her"].spec.load_plugins()  # a worker handed the old key refuses the new content
    finally:
        plugin.write_text(AGENT_PLUGIN)
    assert after["sac_her"].status == "to run" and after["sac_her"].spec.key != before["sac_her"].spec.key
    for arm in ("mddpg-from-reach", "ddpg_her"):
        assert after[arm].status == "finished" and after[arm].spec.key == before[arm].spec.key


def test_a_matrix_with_plugins_keeps_the_keys_of_the_shipped_arms(study, tmp_path):
    (tmp_path / "plain.toml").write_text('name = "my-agent"\nseeds = [0]\n' + BUDGET + SCENARIO + SHIPPED)
    keys = {r.arm: r.key for r in load_matrix(str(tmp_path / "plain.toml")).runs()}
    with_plugin = {r.arm: r.key for r in load_matrix(str(study / "study.toml")).runs()}
    assert keys == {arm: with_plugin[arm] for arm in ("mddpg-from-reach", "ddpg_her")}


def test_a_plugin_task_is_checked_listed_and_trained(tmp_path):
    (tmp_path / "my_task.py").write_text(TASK_PLUGIN)
    listed = _modbench(tmp_path, "tasks", "--plugin", "my_task.py")
    assert listed.returncode == 0, listed.stderr
    assert "mylab/DotReach-v0" in listed.stdout
    checked = _modbench(tmp_path, "check", "mylab/DotReach-v0", "--plugin", "my_task.py")
    assert checked.returncode == 0, checked.stdout + checked.stderr
    assert "8/8 checks passed" in checked.stdout
    args = ["--agent", "ddpg_her", "--task", "mylab/DotReach-v0", "--plugin", "my_task.py", "--out", "run"]
    budget = ["--epochs", "1", "--cycles", "2", "--updates-per-cycle", "2", "--test-episodes", "2"]
    trained = _modbench(tmp_path, "train", *args, *budget)
    assert trained.returncode == 0, trained.stderr
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["task"] == "mylab/DotReach-v0" and set(config["plugins"]) == {"my_task.py"}
    again = _modbench(tmp_path, "train", *args, *budget)  # finished: nothing trained
    assert again.returncode == 0, again.stderr
    (tmp_path / "dot.toml").write_text(DOT_MATRIX)  # a matrix on the task: run, then reported
    ran = _modbench(tmp_path, "run", "dot.toml", "--workers", "1")
    assert ran.returncode == 0, ran.stdout + ran.stderr
    reported = _modbench(tmp_path, "report", "results/dot", "--plugin", "my_task.py")
    assert reported.returncode == 0, reported.stderr
    metrics = json.loads((tmp_path / "results" / "dot" / "metrics.json").read_text())
    assert {r["arm"] for r in metrics["rows"]} >= {"mddpg-scratch"}
    (tmp_path / "my_task.py").write_text(TASK_PLUGIN + "# edited\n")
    edited = _modbench(tmp_path, "train", *args, *budget)  # another key: another configuration
    assert edited.returncode == 2 and "another configuration" in edited.stderr


def test_plugin_agents_are_listed(tmp_path, capsys):
    (tmp_path / "listed_agents.py").write_text(AGENT_PLUGIN.replace('"sac_her"', '"sac_her_listed"'))
    assert main(["agents", "--plugin", str(tmp_path / "listed_agents.py")]) == 0
    out = capsys.readouterr().out
    assert "sac_her_listed: SB3 SAC + HerReplayBuffer (a plugin's agent)" in out
    assert "learning_rate" in out


@pytest.mark.parametrize(
    ("source", "message"),
    [
        (None, "no such file"),
        ("def broken(:\n", "SyntaxError at line 1"),
        (
            "import math\nraise RuntimeError('no licence')\n",
            "RuntimeError at line 2 when imported: no licence",
        ),
        (
            "from modbench.learn.agents import register_agent\nregister_agent('ddpg_her', dict)\n",
            "agent 'ddpg_her' is already registered by modbench; give yours another name",
        ),
        (
            TASK_PLUGIN.replace("mylab/DotReach-v0", "modbench/ToyPush-v0"),
            "task 'modbench/ToyPush-v0' is already registered by modbench",
        ),
        ("x = 1\n", "registers nothing"),
    ],
)
def test_a_bad_plugin_is_one_line_and_exit_2(tmp_path, capsys, source, message):
    plugin = tmp_path / "bad_plugin.py"
    if source is not None:
        plugin.write_text(source)
    assert main(["agents", "--plugin", str(plugin)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert f"--plugin: plugin {str(plugin)!r}" in err and message in err, err


def test_a_bad_plugin_of_a_matrix_names_the_matrix_file(tmp_path, capsys):
    (tmp_path / "study.toml").write_text(MATRIX.replace("my_agents.py", "nowhere.py"))
    assert main(["run", str(tmp_path / "study.toml"), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert (
        f"{tmp_path / 'study.toml'}: plugins: plugin 'nowhere.py' ({tmp_path / 'nowhere.py'}): no such file"
        in err
    )


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ("{ hiden = 32 }", "agent 'sac_her': bad setting"),
        ('{ hidden = "wide" }', "sac_her: hidden"),
    ],
)
def test_a_plugin_agent_s_settings_are_checked_when_the_matrix_loads(study, capsys, settings, message):
    bad = study / "bad-settings.toml"
    bad.write_text(MATRIX.replace("{ hidden = 32 }", settings))
    assert main(["run", str(bad), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "scenario toy-push-mine, arm sac_her" in err and message in err, err


def test_a_plugin_may_be_a_dotted_module_name(tmp_path, monkeypatch, capsys):
    package = tmp_path / "mylab"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "dot_task.py").write_text(TASK_PLUGIN.replace("mylab/DotReach-v0", "mylab/DotReachModule-v0"))
    monkeypatch.syspath_prepend(str(tmp_path))
    assert main(["tasks", "--plugin", "mylab.dot_task"]) == 0
    assert "mylab/DotReachModule-v0" in capsys.readouterr().out
    assert main(["tasks", "--plugin", "mylab.no_such_module"]) == 2
    assert "--plugin: plugin 'mylab.no_such_module': no such module" in capsys.readouterr().err
