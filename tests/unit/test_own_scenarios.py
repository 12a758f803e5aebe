"""A researcher's own scenario: declared in the matrix ([scenario.NAME]) or in a file it names
(scenario_files), run from a folder outside the repository, reported with its declared twin."""

import json
import subprocess
import sys

import pytest

OWN = """
[scenario.toy-reach-to-push]
description = "ToyPush, its reach module from ToyReach, against the same M-DDPG from scratch and DDPG+HER"
target = "modbench/ToyPush-v0"
compare = [["from-reach", "scratch"], ["scratch", "from-reach"]]

[[scenario.toy-reach-to-push.arm]]
name = "from-reach"
agent = "mddpg"
twin = "scratch"
settings = { transfer = "none", sources = { reach_object = "modbench/ToyReach-v0:reach" } }

[[scenario.toy-reach-to-push.arm]]
name = "scratch"
agent = "mddpg"
settings = { transfer = "none" }

[[scenario.toy-reach-to-push.arm]]
name = "ddpg_her"
agent = "ddpg_her"
"""
MATRIX = """name = "my-study"
seeds = [0, 1]
[budget]
epochs = 1
cycles = 1
updates_per_cycle = 2
test_episodes = 2
"""


def _modbench(cwd, *args):
    return subprocess.run(
        [sys.executable, "-m", "modbench", *args], cwd=cwd, capture_output=True, text=True, timeout=600
    )


@pytest.mark.parametrize("where", ["inline", "file"])
def test_an_own_scenario_runs_outside_the_repository_and_is_reported_against_its_twin(tmp_path, where):
    if where == "inline":
        (tmp_path / "study.toml").write_text(MATRIX + OWN)
    else:
        (tmp_path / "scenarios").mkdir()
        (tmp_path / "scenarios" / "mine.toml").write_text(OWN)
        (tmp_path / "study.toml").write_text('scenario_files = ["scenarios/mine.toml"]\n' + MATRIX)
    listed = _modbench(tmp_path, "scenarios", "--file", "scenarios/mine.toml") if where == "file" else None
    assert listed is None or (
        "toy-reach-to-push: ToyPush" in listed.stdout and "1 scenario(s), valid" in listed.stdout
    )
    run = _modbench(tmp_path, "run", "study.toml", "--workers", "2")
    assert run.returncode == 0, run.stderr
    assert "6 run(s) finished" in run.stdout
    report = _modbench(tmp_path, "report", "results/my-study")
    assert report.returncode == 0, report.stderr
    metrics = json.loads((tmp_path / "results" / "my-study" / "metrics.json").read_text())
    twin_rows = [
        r for r in metrics["rows"] if r["arm"] == "from-reach" and r["metric"] == "jumpstart_vs_twin"
    ]
    assert twin_rows and {r["against"] for r in twin_rows} == {"scratch"}
    assert metrics["claims"] == []  # not a thesis scenario: no thesis claims
    pairs = {
        (r["arm"], r["against"]) for r in metrics["rows"] if r["metric"] == "jumpstart_vs:" + r["against"]
    }
    assert pairs == {("from-reach", "scratch"), ("scratch", "from-reach")}  # the declared pairs, both ways
    html = (tmp_path / "results" / "my-study" / "report.html").read_text()
    assert "The pairs the scenario declares" in html


@pytest.mark.parametrize(
    ("top", "scenarios", "message"),
    [
        ("", OWN.replace("toy-reach-to-push", "thesis-s1"), "'thesis-s1' is a shipped scenario's name"),
        (
            "",
            OWN.replace('target = "modbench/ToyPush-v0"', 'target = "modbench/ToyPush-v0"\ncolour = 1'),
            "colour",
        ),
        ("", OWN.replace('agent = "ddpg_her"', 'agent = "dqn"'), "unknown agent 'dqn'"),
        ('scenario_files = ["nowhere.toml"]\n', OWN, "nowhere.toml: cannot read the scenarios"),
        ('scenario_files = "mine.toml"\n', OWN, "scenario_files must be a list"),
        ('scenarios = ["toy-reach-to-pull"]\n', OWN, "unknown scenario 'toy-reach-to-pull'"),
        (
            "",
            OWN.replace('["scratch", "from-reach"]', '["scratch", "nobody"]'),
            "must name two different arms",
        ),
        (
            "",
            OWN.replace("compare = [", 'reference = "nobody"\ncompare = ['),
            "reference: 'nobody' is not an arm",
        ),
        (
            "",
            OWN.replace('compare = [["from-reach", "scratch"], ', 'compare = ["from-reach", '),
            "[ARM, AGAINST] pairs",
        ),
    ],
)
def test_bad_own_scenarios_are_one_line_and_exit_2(tmp_path, top, scenarios, message):
    (tmp_path / "study.toml").write_text(top + MATRIX + scenarios)
    result = _modbench(tmp_path, "run", "study.toml", "--dry-run")
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and message in lines[0], result.stderr


def test_a_scenario_defined_twice_is_refused(tmp_path):
    (tmp_path / "mine.toml").write_text(OWN)
    (tmp_path / "study.toml").write_text('scenario_files = ["mine.toml"]\n' + MATRIX + OWN)
    result = _modbench(tmp_path, "run", "study.toml", "--dry-run")
    assert result.returncode == 2 and "'toy-reach-to-push' is already defined in" in result.stderr


def test_a_matrix_of_some_of_a_scenarios_arms_keeps_only_the_pairs_among_them(tmp_path):
    """Leaving out an arm that the scenario's ``compare`` or ``reference`` names must not leave a
    matrix.json that the report refuses: the manifest keeps the pairs (and the reference) among
    the arms the matrix runs."""
    from modbench.analysis.results import load_result_set
    from modbench.core.files import write_json
    from modbench.experiments.builtins import load_builtin_agents, load_builtin_tasks
    from modbench.experiments.matrix import load_matrix
    from modbench.experiments.store import MATRIX_FILE

    load_builtin_tasks()
    load_builtin_agents()
    declared = OWN.replace("compare = [", 'reference = "scratch"\ncompare = [["from-reach", "ddpg_her"], ')
    some_arms = MATRIX.replace("seeds = [0, 1]\n", 'seeds = [0, 1]\narms = ["from-reach", "ddpg_her"]\n')
    (tmp_path / "study.toml").write_text(some_arms + declared)
    manifest = load_matrix(str(tmp_path / "study.toml")).manifest()
    (scenario,) = manifest["scenarios"]
    assert [a["name"] for a in scenario["arms"]] == ["from-reach", "ddpg_her"]
    assert scenario["compare"] == [["from-reach", "ddpg_her"]] and "reference" not in scenario
    write_json(tmp_path / "results" / MATRIX_FILE, manifest)
    results = load_result_set(tmp_path / "results")  # no run finished yet: all named missing
    assert len(results.missing) == 4 and results.scenarios[0].reference == "ddpg_her"
