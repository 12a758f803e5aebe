"""Bad input (README: "Bad input"): one line naming the file and the key, exit code 2, nothing
written outside its folder, and never a traceback or a hang (a FIFO is refused, not read)."""

import json
import os
import subprocess
import sys
import time

import pytest

from modbench.cli import main
from modbench.core.budget import Budget
from modbench.core.errors import ModbenchError
from modbench.core.validate import is_plain_name
from modbench.learn.agents import make_agent
from modbench.learn.ddpg import DDPGConfig

TOP = 'name = "bad"\nseeds = [0]\n'
BUDGET = "[budget]\nepochs = 1\ncycles = 1\nupdates_per_cycle = 1\ntest_episodes = 1\n"
SCENARIO = """
[scenario.mine]
description = "M-DDPG from scratch and DDPG+HER on the toy push"
target = "modbench/ToyPush-v0"

[[scenario.mine.arm]]
name = "scratch"
agent = "mddpg"
settings = { transfer = "none" }

[[scenario.mine.arm]]
name = "ddpg_her"
agent = "ddpg_her"
"""
DECOMPOSITION = """
[[decomposition]]
name = "near"
description = "reach the puck, then push it"
tasks = ["modbench/ToyPush-v0"]

[[decomposition.module]]
name = "approach"
skill = "reach"
features = "reach"
achieved = "ee_pos"
subgoal = "object_pos"

[[decomposition.module]]
name = "shove"
skill = "push"
features = ["ee_pos", "object_pos", "object_rel_pos", "object_velp", "ee_velp"]
achieved = "object_pos"
subgoal = "task_goal"
"""


def _refused(capsys, *argv: str, message: str = "") -> str:
    """Run the CLI; it must exit 2 with one line on stderr that holds ``message``."""
    code = main(list(argv))
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and message in lines[0], (code, lines)
    return lines[0]


def _matrix(tmp_path, top: str = "", budget: str = BUDGET, scenario: str = SCENARIO):
    path = tmp_path / "study.toml"
    path.write_text(TOP + top + budget + scenario)
    return path


# --- 1. names that would leave their folder ----------------------------------------------------


def test_a_trailing_newline_is_not_a_plain_name():
    assert is_plain_name("abc") and is_plain_name("a.b-c_1")
    for name in ("abc\n", "a/b", "..", ".hidden", "", "a\nb", 5):
        assert not is_plain_name(name), name


@pytest.mark.parametrize("name", ["a/../../../escaped", "scratch\\n", "..", ".hidden"])
def test_an_arm_name_that_is_not_a_plain_name_is_refused(tmp_path, capsys, name):
    path = _matrix(tmp_path, scenario=SCENARIO.replace('name = "scratch"', f'name = "{name}"'))
    results = tmp_path / "inside" / "results"
    line = _refused(capsys, "run", str(path), "--results", str(results), message="arm[0].name")
    assert str(path) in line and "plain name" in line
    assert [p.name for p in tmp_path.iterdir()] == ["study.toml"]  # nothing written, inside or out
    (tmp_path / "mine.toml").write_text(SCENARIO.replace('name = "scratch"', f'name = "{name}"'))
    _refused(capsys, "scenarios", "--file", str(tmp_path / "mine.toml"), message="plain name")


# --- 2. one name twice --------------------------------------------------------------------------

TWICE = {
    "two arms, one name": (
        "",
        SCENARIO.replace('name = "ddpg_her"', 'name = "scratch"'),
        "arm[1].name: arm[0] has the name 'scratch' too",
    ),
    "an arm listed twice in arms": (
        'arms = ["scratch", "ddpg_her", "scratch"]\n',
        SCENARIO,
        "arms: 'scratch' listed more than once",
    ),
    "a compared pair twice": (
        "",
        SCENARIO.replace(
            'target = "modbench/ToyPush-v0"',
            'target = "modbench/ToyPush-v0"\ncompare = [["scratch", "ddpg_her"], ["scratch", "ddpg_her"]]',
        ),
        "compare: ['scratch', 'ddpg_her'] listed more than once",
    ),
}


@pytest.mark.parametrize(("top", "scenario", "message"), TWICE.values(), ids=TWICE.keys())
def test_a_name_given_twice_is_refused(tmp_path, capsys, top, scenario, message):
    path = _matrix(tmp_path, top=top, scenario=scenario)
    line = _refused(capsys, "run", str(path), "--dry-run", message=message)
    assert str(path) in line


@pytest.mark.parametrize("setting", ["force", "frozen"])
def test_a_module_named_twice_in_force_or_frozen_is_refused(setting):
    with pytest.raises(ModbenchError, match=f"mddpg: {setting}: .*'push'.* more than once"):
        make_agent("mddpg", **{setting: ["push", "reach_object", "push"]})
    make_agent("mddpg", **{setting: ["push", "reach_object"]})  # each once: accepted


# --- 3. smaller ones ----------------------------------------------------------------------------

SMALLER = {
    "scenario description a number": (
        "",
        BUDGET,
        SCENARIO.replace(
            'description = "M-DDPG from scratch and DDPG+HER on the toy push"', "description = 5"
        ),
        "scenario.mine.description: must be a string, got 5",
    ),
    "matrix description a number": ("description = 5\n", BUDGET, SCENARIO, "description: must be a string"),
    "twins in a cycle": (
        "",
        BUDGET,
        SCENARIO.replace('agent = "mddpg"', 'agent = "mddpg"\ntwin = "ddpg_her"').replace(
            'agent = "ddpg_her"', 'agent = "ddpg_her"\ntwin = "scratch"'
        ),
        "twin: the twins 'scratch' -> 'ddpg_her' -> 'scratch' form a cycle",
    ),
    "an arm its own twin": (
        "",
        BUDGET,
        SCENARIO.replace('agent = "mddpg"', 'agent = "mddpg"\ntwin = "scratch"'),
        "arm[0].twin: 'scratch' is not another arm",
    ),
    "an unknown setting in [settings]": ("", BUDGET + "[settings]\ncolour = 3\n", SCENARIO, "colour"),
    "an unknown arm setting": (
        "",
        BUDGET,
        SCENARIO.replace('{ transfer = "none" }', '{ transfer = "none", colour = 3 }'),
        "scenario mine, arm scratch: settings: agent 'mddpg': bad setting: unknown key(s) ['colour']",
    ),
    "epochs 0": ("", BUDGET.replace("epochs = 1", "epochs = 0"), SCENARIO, "budget: epochs must be"),
    "epochs 1e300": ("", BUDGET.replace("epochs = 1", "epochs = 1e300"), SCENARIO, "budget: epochs must be"),
    "cycles 1e300": ("", BUDGET.replace("cycles = 1", "cycles = 1e300"), SCENARIO, "budget: cycles must be"),
    "rollouts 1e300": ("", BUDGET + "rollouts_per_cycle = 1e300\n", SCENARIO, "rollouts_per_cycle must be"),
    "updates 1e300": (
        "",
        BUDGET.replace("updates_per_cycle = 1", "updates_per_cycle = 1e300"),
        SCENARIO,
        "updates_per_cycle must be",
    ),
    "test episodes 1e300": (
        "",
        BUDGET.replace("test_episodes = 1", "test_episodes = 1e300"),
        SCENARIO,
        "test_episodes must be",
    ),
    "stop_window without stop_at_success": (
        "",
        BUDGET + "stop_window = 3\n",
        SCENARIO,
        "stop_window needs stop_at_success",
    ),
}


@pytest.mark.parametrize(("top", "budget", "scenario", "message"), SMALLER.values(), ids=SMALLER.keys())
def test_a_bad_matrix_is_one_line_naming_the_file_and_the_key(
    tmp_path, capsys, top, budget, scenario, message
):
    path = _matrix(tmp_path, top=top, budget=budget, scenario=scenario)
    line = _refused(capsys, "run", str(path), "--dry-run", message=message)
    assert str(path) in line and "budget: budget:" not in line and "__init__()" not in line


def test_a_bad_setting_is_refused_before_anything_runs(tmp_path, capsys):
    path = _matrix(tmp_path, budget=BUDGET + "[settings]\ngamma = 1.5\n")
    results = tmp_path / "results"
    line = _refused(capsys, "run", str(path), "--results", str(results), "--workers", "1", message="gamma")
    assert str(path) in line and "([settings])" in line and not results.exists()


def test_budget_errors_name_the_budget_once(tmp_path, capsys):
    for budget in (
        '[budget]\nepochs = "x"\n',
        "[budget]\nepochs = -1\n",
        "[arm_budget.scratch]\ncycles = 0\n",
    ):
        line = _refused(capsys, "run", str(_matrix(tmp_path, budget=budget)), "--dry-run", message="budget")
        assert "budget: budget" not in line and "budget.scratch: budget" not in line, line


def test_a_budget_keeps_its_ranges():
    assert Budget(epochs=0, test_episodes=1).epochs == 0  # evaluation only: what the Python API allows
    for field in ("epochs", "cycles", "rollouts_per_cycle", "updates_per_cycle", "test_episodes"):
        with pytest.raises(ModbenchError, match=f"budget: {field} must be an integer"):
            Budget(**{field: 1e300})
        Budget(**{field: 100_000})
    with pytest.raises(ModbenchError, match="stop_window needs stop_at_success"):
        Budget(stop_window=3)
    assert Budget(stop_at_success=0.6, stop_window=3).stop_window == 3


DECOMPOSITION_EDITS = {
    "unknown skill": (('skill = "push"', 'skill = "pusj"'), "module[1].skill: unknown skill 'pusj'"),
    "a name that is a path": (('name = "near"', 'name = "../x"'), "decomposition[0].name: "),
    "a module name with a slash": (('name = "shove"', 'name = "sh/ove"'), "module[1]"),
    "description a number": (
        ('description = "reach the puck, then push it"', "description = 5"),
        "description: must be a string",
    ),
}


@pytest.mark.parametrize(("edit", "message"), DECOMPOSITION_EDITS.values(), ids=DECOMPOSITION_EDITS.keys())
def test_a_bad_decomposition_file_is_refused(tmp_path, capsys, edit, message):
    path = tmp_path / "mine.toml"
    path.write_text(DECOMPOSITION.replace(*edit, 1))
    line = _refused(capsys, "decompositions", "--file", str(path), message=message)
    assert str(path) in line
    path.write_text(DECOMPOSITION)
    assert main(["decompositions", "--file", str(path)]) == 0  # the file unedited is valid
    capsys.readouterr()


def test_a_decomposition_choice_with_nothing_after_the_colon_is_refused(tmp_path, capsys):
    (tmp_path / "mine.toml").write_text(DECOMPOSITION)
    path = _matrix(tmp_path, budget=BUDGET + '[settings]\ndecomposition = "mine.toml:"\n')
    line = _refused(capsys, "run", str(path), "--dry-run", message="no name after ':'")
    assert str(path) in line and "decomposition 'mine.toml:'" in line
    (tmp_path / "study.toml").write_text(
        TOP + BUDGET + '[settings]\ndecomposition = "mine.toml:near"\n' + SCENARIO
    )
    assert main(["run", str(path), "--dry-run", "--results", str(tmp_path / "results")]) == 0
    capsys.readouterr()


# --- 4. out-of-range agent settings -------------------------------------------------------------

RANGES = {
    "gamma above 1": ({"gamma": 1.5}, "gamma must lie in (0, 1)"),
    "gamma 1": ({"gamma": 1}, "gamma must lie in (0, 1)"),
    "gamma 0": ({"gamma": 0}, "gamma must lie in (0, 1)"),
    "max_u 0": ({"max_u": 0}, "max_u must be > 0"),
    "norm_eps 0": ({"norm_eps": 0}, "norm_eps must be > 0"),
    "a layer too wide": ({"hidden": (100_000_000,)}, "hidden: a layer of 100000000 units"),
    "too many parameters": ({"hidden": (8192,) * 4}, "hidden: .* has 201,351,168 parameters"),
}


@pytest.mark.parametrize(("settings", "message"), RANGES.values(), ids=RANGES.keys())
def test_agent_settings_out_of_range_are_refused(settings, message):
    pattern = "ddpg config: " + message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")
    with pytest.raises(ModbenchError, match=pattern):
        DDPGConfig(**settings)
    with pytest.raises(ModbenchError, match="ddpg config"):
        make_agent("ddpg_her", **settings)


def test_agent_settings_in_range_are_accepted():
    assert DDPGConfig(gamma=0.98, max_u=0.5, norm_eps=1e-4, hidden=(8192,)).gamma == 0.98
    assert DDPGConfig().gamma is None


def test_an_out_of_range_setting_from_the_command_line_is_one_line(tmp_path, capsys):
    out = tmp_path / "run"
    line = _refused(
        capsys, "train", "--agent", "ddpg_her", "--task", "modbench/ToyReach-v0", "--epochs", "1", "--cycles",
        "1", "--out", str(out), "--set", "gamma=1", message="gamma must lie in (0, 1)",
    )  # fmt: skip
    assert "ZeroDivisionError" not in line and not out.exists()


# --- 5. what used to be a traceback -------------------------------------------------------------


def test_arm_settings_that_are_not_a_table_are_one_line(tmp_path, capsys):
    for settings in ("5", '"transfer"', "[1, 2]"):
        path = _matrix(tmp_path, scenario=SCENARIO.replace('{ transfer = "none" }', settings))
        line = _refused(
            capsys, "run", str(path), "--dry-run", message="scenario.mine.arm[0].settings: must be a table"
        )
        assert str(path) in line
    for arms in ("[5]", '"scratch"'):
        scenario = f'[scenario.mine]\ntarget = "modbench/ToyPush-v0"\narm = {arms}\n'
        _refused(
            capsys, "run", str(_matrix(tmp_path, scenario=scenario)), "--dry-run", message="scenario.mine.arm"
        )


def test_a_reference_whose_budget_is_a_string_is_one_line(tmp_path, capsys):
    reference = tmp_path / "ref.json"
    reference.write_text(json.dumps({"format": 1, "matrix": "smoke", "budget": "x", "rows": []}))
    line = _refused(capsys, "regress", "--profile", "smoke", "--reference", str(reference), message="budget")
    assert str(reference) in line


def test_deeply_nested_toml_and_json_are_one_line(tmp_path, capsys):
    path = tmp_path / "study.toml"
    for depth in (100, 2000):
        path.write_text(TOP + f"x = {'[' * depth}{']' * depth}\n" + BUDGET + SCENARIO)
        line = _refused(capsys, "run", str(path), "--dry-run", message="nested")
        assert str(path) in line
    path.write_text(TOP + BUDGET + "[settings]\nhidden = " + "[" * 80 + "]" * 80 + "\n" + SCENARIO)
    line = _refused(capsys, "run", str(path), "--dry-run", message="settings.hidden")
    decomposition = tmp_path / "deep.toml"
    decomposition.write_text(DECOMPOSITION + "x = " + "[" * 2000 + "]" * 2000 + "\n")
    _refused(capsys, "decompositions", "--file", str(decomposition), message=str(decomposition))
    reference = tmp_path / "ref.json"
    reference.write_text("[" * 100_000 + "]" * 100_000)
    line = _refused(capsys, "regress", "--profile", "smoke", "--reference", str(reference), message="nested")
    assert str(reference) in line
    nested = "[" * 100_000 + "]" * 100_000
    out = str(tmp_path / "r")
    _refused(
        capsys, "train", "--agent", "ddpg_her", "--task", "modbench/ToyReach-v0", "--out", out,
        "--set", f"hidden={nested}", message="--set hidden",
    )  # fmt: skip


def test_reading_json_of_any_depth_never_raises(tmp_path):
    from modbench.core.files import read_json

    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    assert read_json(path) is None
    os.mkfifo(tmp_path / "fifo.json")
    assert read_json(tmp_path / "fifo.json") is None  # refused, not read: no writer, no wait


# --- 6. FIFOs -----------------------------------------------------------------------------------


def _modbench(cwd, *args: str) -> subprocess.CompletedProcess[str]:
    start = time.monotonic()
    result = subprocess.run(
        [sys.executable, "-m", "modbench", *args], cwd=cwd, capture_output=True, text=True, timeout=20
    )
    assert time.monotonic() - start < 20
    return result


@pytest.mark.parametrize("what", ["matrix", "scenario file", "scenario_files", "decomposition file",
                                  "decomposition setting", "reference"])  # fmt: skip
def test_a_fifo_is_refused_not_read(tmp_path, what):
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    (tmp_path / "study.toml").write_text(TOP + BUDGET + SCENARIO)
    args = {
        "matrix": ["run", "fifo.toml", "--dry-run"],
        "scenario file": ["scenarios", "--file", "fifo.toml"],
        "scenario_files": ["run", "study.toml", "--dry-run"],
        "decomposition file": ["decompositions", "--file", "fifo.toml"],
        "decomposition setting": ["run", "study.toml", "--dry-run"],
        "reference": ["regress", "--profile", "smoke", "--reference", "fifo.toml"],
    }[what]
    if what == "scenario_files":
        (tmp_path / "study.toml").write_text('scenario_files = ["fifo.toml"]\n' + TOP + BUDGET + SCENARIO)
    if what == "decomposition setting":
        (tmp_path / "study.toml").write_text(
            TOP + BUDGET + '[settings]\ndecomposition = "fifo.toml"\n' + SCENARIO
        )
    result = _modbench(tmp_path, *args)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1, result.stderr
    assert "fifo.toml" in lines[0] and "not a regular file" in lines[0], lines


def test_matrix_settings_are_checked_for_every_arm_the_matrix_runs(tmp_path, capsys):
    path = tmp_path / "m.toml"
    path.write_text(
        'name = "m"\nscenarios = ["toy-push"]\n' + BUDGET + '[settings]\ndecomposition = "behind"\n'
    )
    line = _refused(
        capsys, "run", str(path), "--dry-run", message="arm finetune ([settings]): agent 'finetune'"
    )
    assert str(path) in line and "decomposition" in line
    arms = 'arms = ["mddpg-from-reach", "ddpg_her-scratch"]\n'  # both take a decomposition
    path.write_text(
        'name = "m"\nscenarios = ["toy-push"]\n' + arms + BUDGET + '[settings]\ndecomposition = "behind"\n'
    )
    assert main(["run", str(path), "--dry-run", "--results", str(tmp_path / "results")]) == 0
    capsys.readouterr()
