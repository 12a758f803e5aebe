"""A run the stop rule ended before its cap stands for the same run at a higher cap: raising a
cap (100 -> 200 epochs for DDPG+HER, say) leaves the runs that stopped before the old cap valid."""

from __future__ import annotations

from modbench.analysis.results import load_result_set
from modbench.core.files import write_json
from modbench.core.records import config_digest
from modbench.experiments.store import MATRIX_FILE, stand_in, write_finished_run

BUDGET = {"epochs": 5, "cycles": 1, "rollouts_per_cycle": 2, "updates_per_cycle": 1, "test_episodes": 10,
          "workers_equivalent": 1, "stop_at_success": 0.6, "stop_window": 3}  # fmt: skip
TASK = "modbench/ToyPush-v0"
CONFIG = {"scenario": "toy-push", "arm": "ddpg_her-scratch", "agent": "ddpg_her", "task": TASK,
          "seed": 0, "budget": BUDGET, "settings": {"lr_actor": 0.001}}  # fmt: skip
PREFIX = "toy-push.ddpg_her-scratch.seed0."


def capped(config: dict, epochs: int) -> dict:
    return {**config, "budget": {**config["budget"], "epochs": epochs}}


def key(config: dict) -> str:
    return PREFIX + config_digest(config)


def write(root, config: dict, successes: list[float]) -> str:
    rows = [{"epoch": e, "env_steps": 100 * e, "updates": e, "wall_s": 1.0 + e, "success_rate": s,
             "mean_return": -50.0} for e, s in enumerate(successes)]  # fmt: skip
    write_finished_run(root / key(config), {**config, "matrix": "m", "resolved_settings": {}}, {}, rows, {})
    return key(config)


def test_a_run_stopped_before_its_cap_stands_for_it_at_a_higher_cap(tmp_path):
    stopped = write(tmp_path, CONFIG, [0.0, 0.7, 0.7, 0.7])  # stopped at epoch 3 of 5
    assert stand_in(tmp_path, key(capped(CONFIG, 10)), 10) == tmp_path / stopped
    assert stand_in(tmp_path, stopped, 5) is None  # a run does not stand for itself
    assert stand_in(tmp_path, key(capped(CONFIG, 2)), 2) is None  # a lower cap: it ran past it
    other = {**CONFIG, "settings": {"lr_actor": 0.01}}
    assert stand_in(tmp_path, key(capped(other, 10)), 10) is None  # another configuration


def test_a_run_that_went_to_its_cap_stands_for_nothing(tmp_path):
    write(tmp_path, CONFIG, [0.0, 0.1, 0.1, 0.2, 0.2, 0.3])  # censored at its cap 5
    assert stand_in(tmp_path, key(capped(CONFIG, 10)), 10) is None


def test_the_report_reads_the_standing_run_and_says_so(tmp_path):
    stopped = write(tmp_path, CONFIG, [0.0, 0.7, 0.7, 0.7])
    wanted = key(capped(CONFIG, 10))
    write_json(tmp_path / MATRIX_FILE, {
        "name": "m", "seeds": [0], "budget": BUDGET,
        "arm_budget": {"ddpg_her-scratch": {**BUDGET, "epochs": 10}},
        "runs": [{"key": wanted, "scenario": "toy-push", "arm": "ddpg_her-scratch", "seed": 0}],
        "scenarios": [{"name": "toy-push", "target": "modbench/ToyPush-v0",
                       "arms": [{"name": "ddpg_her-scratch", "agent": "ddpg_her"}]}],
    })  # fmt: skip
    results = load_result_set(tmp_path)
    assert not results.missing and results.arm("toy-push", "ddpg_her-scratch").run_dirs == (
        tmp_path / stopped,
    )
    assert any(f"{wanted}: the finished run {stopped} stands for it" in note for note in results.notes)


ARM_SEEDS = """
name = "m"
scenarios = ["toy-push"]
arms = ["mddpg-from-reach", "ddpg_her-scratch"]
seeds = [0, 1, 2, 3, 4]
[budget]
epochs = 1
[arm_seeds]
ARM_SEEDS
"""


def test_an_arm_may_have_seeds_of_its_own(tmp_path):
    import pytest

    from modbench.core.errors import ModbenchError
    from modbench.experiments.builtins import load_builtin_agents, load_builtin_tasks
    from modbench.experiments.matrix import load_matrix

    load_builtin_tasks()
    load_builtin_agents()
    path = tmp_path / "m.toml"
    path.write_text(ARM_SEEDS.replace("ARM_SEEDS", "ddpg_her-scratch = [0, 1, 2]"))
    matrix = load_matrix(str(path))
    seeds = {
        a: [r.seed for r in matrix.runs() if r.arm == a] for a in ("mddpg-from-reach", "ddpg_her-scratch")
    }
    assert seeds == {"mddpg-from-reach": [0, 1, 2, 3, 4], "ddpg_her-scratch": [0, 1, 2]}
    assert matrix.manifest()["arm_seeds"] == {"ddpg_her-scratch": [0, 1, 2]}
    for bad, message in (
        ("nobody = [0]", "arm_seeds: unknown arm 'nobody'"),
        ("ddpg_her-scratch = [0, 0]", "repeats a seed"),
        ('ddpg_her-scratch = "0"', "arm_seeds.ddpg_her-scratch must be a non-empty list"),
    ):
        path.write_text(ARM_SEEDS.replace("ARM_SEEDS", bad))
        with pytest.raises(ModbenchError, match=message):
            load_matrix(str(path))


def test_a_dry_run_counts_a_run_stood_for_as_finished(tmp_path, capsys):
    """Seed 0 of the campaign's mddpg-from-reach ran at the old cap of 60 and stopped at 60%: at
    the matrix's cap of 100 it stands for the run, which is finished, not to do."""
    from pathlib import Path

    from modbench.cli import main
    from modbench.experiments.builtins import load_builtin_agents, load_builtin_tasks
    from modbench.experiments.matrix import load_matrix
    from modbench.experiments.runner import plan

    campaign = Path(__file__).resolve().parents[2] / "reports" / "reference" / "thesis-campaign"
    narrowed = tmp_path / "s2-seed0.toml"
    text = (campaign / "s2.toml").read_text()
    narrowed.write_text(
        "\n".join(
            'arms = ["mddpg-from-reach"]'
            if line.startswith("arms = ")
            else "seeds = [0]"
            if line.startswith("seeds = ")
            else line
            for line in text.splitlines()
        )  # fmt: skip
    )
    load_builtin_tasks()
    load_builtin_agents()
    (run,) = plan(load_matrix(str(narrowed)), campaign / "s2")
    assert run.status.startswith("finished: thesis-s2.mddpg-from-reach.seed0.") and run.finished
    assert main(["run", str(narrowed), "--results", str(campaign / "s2"), "--dry-run"]) == 0
    assert "1 finished, 0 to do" in capsys.readouterr().out
