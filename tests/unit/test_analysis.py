"""From a hand-made results folder to metric rows: runs ended early by the stop rule, twins, floors.

The folder is written with the store's own writer, one toy scenario, three seeds per arm and a
budget of 5 epochs with a stop rule at 60%; every expected value below is computed by hand.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from modbench.analysis.metric_table import find_row, metric_rows
from modbench.analysis.regress import compare, gated_rows
from modbench.analysis.results import load_result_set
from modbench.analysis.run_table import run_rows
from modbench.core.files import write_json
from modbench.experiments import floors as floor_module
from modbench.experiments.store import MATRIX_FILE, write_finished_run

TARGET = "modbench/ToyPush-v0"
BUDGET = {"epochs": 5, "cycles": 1, "rollouts_per_cycle": 2, "updates_per_cycle": 1, "test_episodes": 10,
          "workers_equivalent": 1, "stop_at_success": 0.6}  # fmt: skip
# arm -> (agent, twin, task success per seed); a list shorter than 6 evaluations is a run the stop rule ended
ARMS: dict[str, tuple[str, str | None, list[list[float]]]] = {
    "mddpg-from-reach": ("mddpg", "mddpg-scratch", [
        [0.3, 0.6, 0.8, 0.9],  # means of 3 [., ., 0.57, 0.77]: reached at epoch 3, stopped there
        [0.1, 0.1, 0.2, 0.35, 0.4, 0.5],  # never
        [0.2, 0.2, 0.5, 0.6, 0.9],  # means [., ., 0.3, 0.43, 0.67]: reached at 4, stopped
    ]),
    "mddpg-scratch": ("mddpg", None, [
        [0.0, 0.2, 0.7],  # stopped at epoch 2 by one evaluation at 70%: its mean of 3 is only 0.3
        [0.0, 0.0, 0.1, 0.1, 0.2, 0.2],
        [0.0, 0.1, 0.1, 0.2, 0.3, 0.3],
    ]),
    "ddpg_her-scratch": ("ddpg_her", None, [
        [0.0, 0.0, 0.1, 0.2, 0.3, 0.4],
        [0.1, 0.0, 0.0, 0.1, 0.1, 0.2],
        [0.0, 0.1, 0.2, 0.3, 0.7, 0.9],  # means [..., 0.4, 0.63]: reached at 5
    ]),
    "finetune": ("finetune", None, [[0.3, 0.6, 0.8, 0.9], [0.2, 0.5, 0.9, 0.9], [0.1, 0.7, 0.7, 0.8]]),
}  # fmt: skip


def write_results(root: Path, twins: bool = True) -> Path:
    runs, arms = [], []
    for arm, (agent, twin, seeds) in ARMS.items():
        arms.append({"name": arm, "agent": agent, **({"twin": twin} if twin and twins else {})})
        for seed, success in enumerate(seeds):
            key = f"toy-push.{arm}.seed{seed}.x"
            module = success if (arm, seed) != ("mddpg-scratch", 0) else [0.0, 0.1, 0.2]
            rows = [
                {"epoch": e, "env_steps": 100 * e, "updates": e, "wall_s": 1.0 + e, "success_rate": s,
                 "mean_return": -50 + 50 * s, "success/reach_object": m}
                for e, (s, m) in enumerate(zip(success, module, strict=True))
            ]  # fmt: skip
            config = {"scenario": "toy-push", "arm": arm, "agent": agent, "task": TARGET, "seed": seed,
                      "budget": BUDGET}  # fmt: skip
            write_finished_run(root / key, config, {}, rows, {})
            runs.append({"key": key, "scenario": "toy-push", "arm": arm, "seed": seed})
    manifest = {
        "name": "hand-made", "description": "", "seeds": [0, 1, 2], "budget": BUDGET, "runs": runs,
        "scenarios": [{"name": "toy-push", "description": "", "target": TARGET, "arms": arms}],
    }  # fmt: skip
    write_json(root / MATRIX_FILE, manifest)
    return root


@pytest.fixture
def results(tmp_path):
    return load_result_set(write_results(tmp_path / "results"))


def test_stopped_runs_are_carried_forward_for_drawing_only(results):
    arm = results.arm("toy-push", "mddpg-from-reach")
    assert arm.epochs.tolist() == [0, 1, 2, 3, 4, 5] and arm.env_steps.tolist() == [
        0,
        100,
        200,
        300,
        400,
        500,
    ]
    assert arm.evaluated.tolist() == [4, 6, 5] and arm.stopped.tolist() == [True, False, True]
    assert arm.success[0].tolist() == [0.3, 0.6, 0.8, 0.9, 0.9, 0.9]  # the grid, for the curves only
    assert np.isnan(arm.measured("task")[0, 4:]).all() and not np.isnan(arm.measured("task")[1]).any()
    every_run_stopped = results.arm("toy-push", "finetune")  # the grid goes on to the budget's epoch 5
    assert every_run_stopped.epochs.tolist() == [0, 1, 2, 3, 4, 5]
    assert every_run_stopped.env_steps.tolist() == [0, 100, 200, 300, 400, 500]
    rows = metric_rows(results)
    asymptote = find_row(rows, "toy-push", "mddpg-from-reach", "task", "asymptotic")
    # each run's own last 3 evaluations, never a carried one: (.6 + .8 + .9) / 3, (.35 + .4 + .5) / 3,
    # (.5 + .6 + .9) / 3; 3 seeds: the range
    assert asymptote.value == pytest.approx((2.3 + 1.25 + 2.0) / 9)
    assert (asymptote.low, asymptote.high) == (pytest.approx(1.25 / 3), pytest.approx(2.3 / 3))
    assert asymptote.interval_label == "range (n=3)" and "own last 3 evaluations" in asymptote.note
    # trapezoids over epochs 0-3, the evaluations every run has: seed 0 (.45 + .7 + .85) / 3,
    # seed 1 (.1 + .15 + .275) / 3, seed 2 (.2 + .35 + .55) / 3
    auc = find_row(rows, "toy-push", "mddpg-from-reach", "task", "auc")
    assert (auc.value, auc.low, auc.high) == (
        pytest.approx(3.625 / 9),
        pytest.approx(0.525 / 3),
        pytest.approx(2.0 / 3),
    )
    assert "over epochs 0-3" in auc.note
    # the run table reads the same own evaluations
    run = next(r for r in run_rows(results) if (r.arm, r.seed) == ("mddpg-from-reach", 0))
    assert run.asymptotic == pytest.approx(2.3 / 3) and run.last_evaluations == (0.6, 0.8, 0.9)


def test_fewer_than_three_evaluations_say_how_many(tmp_path):
    """A 2-epoch run has 3 evaluations; its asymptote averages its last 2 (epoch 0 is no asymptote)."""
    root = tmp_path / "short"
    config = {"scenario": "toy-push", "arm": "ddpg_her-scratch", "agent": "ddpg_her", "task": TARGET,
              "seed": 0, "budget": {**BUDGET, "epochs": 2, "stop_at_success": None}}  # fmt: skip
    rows = [{"epoch": e, "env_steps": 100 * e, "updates": e, "wall_s": 1.0 + e, "success_rate": s,
             "mean_return": -50.0} for e, s in enumerate([0.0, 0.2, 0.4])]  # fmt: skip
    write_finished_run(root / "toy-push.ddpg_her-scratch.seed0.x", config, {}, rows, {})
    results = load_result_set(root)
    asymptote = find_row(metric_rows(results), "toy-push", "ddpg_her-scratch", "task", "asymptotic")
    assert asymptote.value == pytest.approx(0.3) and "own last 2 evaluations" in asymptote.note


def test_time_to_threshold_uses_each_runs_own_evaluations(results):
    rows = metric_rows(results)

    def row(arm: str, metric: str, quantity: str = "task"):
        return find_row(rows, "toy-push", arm, quantity, metric)

    # running mean of 3: [3, never, 4]; the restricted mean counts the censored run as epoch 5
    ttt = row("mddpg-from-reach", "ttt_epochs")
    assert ttt.value == pytest.approx(4.0) and ttt.n_censored == 1 and (ttt.low, ttt.high) == (3.0, 5.0)
    assert "1 of 3 censored" in ttt.note
    assert row("mddpg-from-reach", "ttt_env_steps").value == pytest.approx(400.0)
    first = row("mddpg-from-reach", "ttt_epochs_first_crossing")  # one evaluation: [1, never, 3]
    assert first.value == pytest.approx(3.0) and first.n_censored == 1
    km = row("mddpg-from-reach", "ttt_km_median_epochs")  # S: 2/3 after epoch 3, 1/3 after 4
    assert km.value == 4.0 and math.isnan(km.low) and km.interval_label.startswith("no interval")
    # the mean curve over seeds, up to epoch 3 (every run's own): 0.2, 0.3, 0.5, 0.617 -> epoch 3
    assert row("mddpg-from-reach", "ttt_seed_mean_epochs").value == 3.0
    # mddpg-scratch's seed 0 stopped at epoch 2: its mean curve is read only to there
    assert (
        "within 2 epochs (the epochs every run evaluated)"
        in row("mddpg-scratch", "ttt_seed_mean_epochs").note
    )
    # a run the stop rule ended at one evaluation of 60% (the budget's stop_window is 1) has not
    # reached a mean of 3 at 60% (its mean of 3 there is 0.3): censored at its last epoch, not
    # counted as reached (Budget.stop_counts_as_reaching); nor is its module
    scratch = row("mddpg-scratch", "ttt_epochs")
    assert scratch.value == pytest.approx(5.0) and scratch.n_censored == 3
    assert row("mddpg-scratch", "ttt_epochs", "reach_object").n_censored == 3
    assert math.isnan(row("mddpg-scratch", "ttt_km_median_epochs").value)  # none reached
    assert "fewer than half" in row("mddpg-scratch", "ttt_km_median_epochs").note
    everyone = row("ddpg_her-scratch", "ttt_epochs")
    assert everyone.value == pytest.approx(5.0) and everyone.n_censored == 2  # [never, never, 5]


def test_comparisons_with_the_reference_and_with_the_twin(results):
    assert results.scenarios[0].twins == {"mddpg-from-reach": "mddpg-scratch"}
    rows = metric_rows(results)
    vs_reference = find_row(rows, "toy-push", "mddpg-from-reach", "task", "jumpstart")
    # epoch 0: (0.3 + 0.1 + 0.2) / 3 - (0 + 0.1 + 0) / 3; pairs from 0.1 - 0.1 to 0.3 - 0
    assert vs_reference.value == pytest.approx(0.5 / 3) and vs_reference.against == "ddpg_her-scratch"
    assert (vs_reference.low, vs_reference.high) == (pytest.approx(0.0), pytest.approx(0.3))
    assert vs_reference.interval_label == "range (n=3 vs 3)" and vs_reference.n_reference == 3
    vs_twin = find_row(rows, "toy-push", "mddpg-from-reach", "task", "jumpstart_vs_twin")
    assert vs_twin.value == pytest.approx(0.2) and vs_twin.against == "mddpg-scratch"  # the twin starts at 0
    assert (vs_twin.low, vs_twin.high) == (pytest.approx(0.1), pytest.approx(0.3))
    for metric in ("transfer_ratio", "forward_transfer", "ttt_reduction"):
        assert find_row(rows, "toy-push", "mddpg-from-reach", "reach_object", f"{metric}_vs_twin") is not None
    assert not any(r.metric.endswith("_vs_twin") for r in rows if r.arm != "mddpg-from-reach")
    # the reference's own rows compare with nothing
    assert all(r.against == "" and r.n_reference == 0 for r in rows if r.arm == "ddpg_her-scratch")


def test_the_gate_reads_the_same_rows_as_before(results):
    rows = metric_rows(results)
    gated = gated_rows(rows)
    assert gated and not any(r.metric.endswith("_vs_twin") for r in gated)
    assert {r.against for r in gated} <= {"", "ddpg_her-scratch"}
    reference = {"budget": {"test_episodes": 10}, "rows": [r.record() for r in gated]}
    assert {line.status for line in compare(reference, rows)} == {"ok"}  # keys stay unique


def test_floor_adjusted_rows(results):
    rows = metric_rows(results, floors={TARGET: 0.1})
    asymptote = find_row(rows, "toy-push", "mddpg-from-reach", "task", "asymptotic")
    above = find_row(rows, "toy-push", "mddpg-from-reach", "task", "asymptotic_above_floor")
    assert above.value == pytest.approx((asymptote.value - 0.1) / 0.9)
    assert above.low == pytest.approx((asymptote.low - 0.1) / 0.9)
    assert find_row(rows, "toy-push", "mddpg-from-reach", "reach_object", "asymptotic_above_floor") is None
    assert find_row(metric_rows(results), "toy-push", "mddpg-from-reach", "task", "auc_above_floor") is None


def test_one_seed_rows_have_no_interval(tmp_path):
    root = write_results(tmp_path / "results")
    manifest = json.loads((root / MATRIX_FILE).read_text())
    manifest["runs"] = [r for r in manifest["runs"] if r["seed"] == 1]
    write_json(root / MATRIX_FILE, manifest)
    rows = metric_rows(load_result_set(root))
    row = find_row(rows, "toy-push", "mddpg-from-reach", "task", "jumpstart")
    assert row.interval_label == "1 seed: no interval" and row.record()["low"] is None
    assert (
        find_row(rows, "toy-push", "mddpg-from-reach", "task", "auc").interval_label == "1 seed: no interval"
    )


def test_run_rows_are_what_the_arm_rows_pool(results):
    runs = [r for r in run_rows(results) if r.arm == "mddpg-from-reach"]
    assert [r.seed for r in runs] == [0, 1, 2]
    stopped, censored, _ = runs
    # seed 0 stopped at epoch 3 (4 evaluations): its asymptote is the mean of its own last 3
    assert (stopped.evaluations, stopped.last_epoch, stopped.env_steps, stopped.stopped) == (4, 3, 300, True)
    assert stopped.last_evaluations == (0.6, 0.8, 0.9) and stopped.asymptotic == pytest.approx(2.3 / 3)
    assert stopped.ttt_epochs == 3.0 and stopped.wall_s == 4.0 and stopped.stop_at == 0.6
    assert stopped.wall_to_threshold_s == 4.0 and censored.wall_to_threshold_s == 6.0
    assert censored.ttt_epochs == math.inf and censored.horizon_epochs == 5.0 and not censored.stopped
    assert censored.record()["ttt_epochs"] is None  # JSON has no infinity
    arm = find_row(metric_rows(results), "toy-push", "mddpg-from-reach", "task", "asymptotic")
    assert arm.value == pytest.approx(np.mean([r.asymptotic for r in runs]))


def test_where_each_run_ran_reads_its_own_provenance_and_resume(tmp_path):
    from modbench.experiments.store import read_run
    from modbench.reporting.tables import where_table

    root = write_results(tmp_path / "results")
    run_dir = root / "toy-push.mddpg-scratch.seed1.x"
    record = read_run(run_dir)
    provenance = {"cpu": "AMD EPYC", "cpu_id": "AuthenticAMD family 26 model 2", "torch_threads": 1,
                  "git": {"commit": "c6ece667e2788da8", "dirty": True}}  # fmt: skip
    config = {**record.config, "resumed_from_epoch": 2}
    write_finished_run(run_dir, config, provenance, record.rows, {})
    first_run = root / "toy-push.mddpg-from-reach.seed0.x"
    record = read_run(first_run)
    write_finished_run(first_run, {**record.config, "resumed_from_epoch": None}, {}, record.rows, {})
    table = where_table(load_result_set(root), "toy-push")
    # the run table's order: the scenario's arms, then seeds
    expected = [["mddpg-from-reach", seed] for seed in "012"] + [["mddpg-scratch", "0"]]
    assert [cells[:2] for cells in table[:4]] == expected
    by_run = {(cells[0], cells[1]): cells[2:] for cells in table}
    # seed 1 of the twin ran 6 evaluations, epochs 0-5, in 6 wall seconds: 1.2 s an epoch
    assert by_run["mddpg-scratch", "1"] == [
        "c6ece66 (uncommitted changes)", "AMD EPYC (AuthenticAMD family 26 model 2)", "1", "after epoch 2",
        "1 s",
    ]  # fmt: skip
    assert by_run["mddpg-from-reach", "0"][3] == "no (from epoch 0)"
    assert by_run["mddpg-from-reach", "1"][:4] == ["unknown", "unknown CPU", "?", "not recorded"]


def test_tables_md_holds_each_run_and_each_arm(tmp_path):
    from modbench.reporting.build import build_report

    root = write_results(tmp_path / "results")
    out = build_report(root, tmp_path / "report")
    lines = out.tables.read_text(encoding="utf-8").splitlines()
    assert (
        "| `mddpg-from-reach` | 0 | 0.77 | 0.60, 0.80, 0.90 | 3 | 3 (stopped at 60%) | 300 | 4 s | 4 s |"
        in lines
    )
    assert (
        "| `mddpg-from-reach` | 1 | 0.42 | 0.35, 0.40, 0.50 | not reached by 5 | 5 | 500 | (6 s) | 6 s |"
        in lines
    )
    arm = next(
        line for line in lines if line.startswith("| `mddpg-from-reach` | centre ") and "| 0, 1, 2 |" in line
    )
    assert (
        "range (n=3)" in arm and "≥ 4.0 [3.0, 5.0]; 1 of 3 censored" in arm and "(vs `mddpg-scratch`)" in arm
    )
    reference = next(
        line for line in lines if line.startswith("| `ddpg_her-scratch` |") and "| 0, 1, 2 |" in line
    )
    assert "(the reference)" in reference
    document = json.loads(out.metrics.read_text())
    assert len(document["runs"]) == sum(len(seeds) for _, _, seeds in ARMS.values())
    html = out.html.read_text(encoding="utf-8")
    assert "Each run" in html and "Resumed from a checkpoint (its last resume)" in html
    assert "| `ddpg_her-scratch` | 2 | unknown | unknown CPU | ? | not recorded | 1 s |" in lines


def test_report_shows_floor_twins_and_interval_kinds(tmp_path, monkeypatch):
    from modbench.reporting.build import build_report

    root = write_results(tmp_path / "results")
    floor_module.measure_floors([TARGET], root)  # what the runner does before training
    out = build_report(root, tmp_path / "report")
    html = out.html.read_text(encoding="utf-8")
    assert "Thesis claims vs measured" not in html  # no thesis scenario here
    assert "Against the untransferred twin" in html and "mddpg-scratch" in html
    assert "range (n=3)" in html and "range (n=3 vs 3)" in html and "95% CI (n=3" not in html
    assert "Trivial floor" in html and "0 of 1000 seeded resets" in html
    document = json.loads(out.metrics.read_text())
    assert document["floors"][0]["task"] == TARGET and document["floors"][0]["floor"] == 0.0
    assert document["floors"][0]["resets"] == 1000 and document["floors"][0]["scenarios"] == ["toy-push"]
    assert {r["interval_label"] for r in document["rows"]} >= {"range (n=3)", "range (n=3 vs 3)"}
    assert any(
        r["metric"] == "jumpstart_vs_twin" and r["against"] == "mddpg-scratch" for r in document["rows"]
    )
    cached = json.loads((root / floor_module.FLOORS_FILE).read_text())
    assert list(cached) == [f"{TARGET}|resets=1000|seed=0"]

    def measured_again(*args, **kwargs):
        raise AssertionError("the report reads floors.json: it measures nothing")

    monkeypatch.setattr(floor_module, "trivial_floor", measured_again)
    assert "0 of 1000 seeded resets" in build_report(root, tmp_path / "again").html.read_text(
        encoding="utf-8"
    )


def test_handover_rows_read_the_handover_rate_and_side_of_each_module(tmp_path):
    from modbench.analysis.handover_table import handover_rows

    runs = []
    for seed, (handed, behind) in enumerate([([1.0, 0.8, 0.9, 1.0], [0.1, 0.4, 0.5, 0.6]),
                                             ([0.8, 1.0, 1.0, 1.0], [0.3, 0.6, 0.6, 0.9])]):  # fmt: skip
        key = f"toy-push.mddpg.seed{seed}.x"
        rows = [
            {"epoch": e, "env_steps": 100 * e, "updates": e, "wall_s": 1.0, "success_rate": 0.0,
             "mean_return": -50.0, "success/reach_object": h, "success/push": 0.0, "behind/reach_object": b}
            for e, (h, b) in enumerate(zip(handed, behind, strict=True))
        ]  # fmt: skip
        config = {"scenario": "toy-push", "arm": "mddpg", "agent": "mddpg", "task": TARGET, "seed": seed,
                  "budget": {**BUDGET, "epochs": 3, "stop_at_success": None}}  # fmt: skip
        write_finished_run(tmp_path / key, config, {}, rows, {})
        runs.append({"key": key, "scenario": "toy-push", "arm": "mddpg", "seed": seed})
    scenario = {"name": "toy-push", "target": TARGET, "arms": [{"name": "mddpg", "agent": "mddpg"}]}
    manifest = {"name": "t", "seeds": [0, 1], "budget": BUDGET, "runs": runs, "scenarios": [scenario]}
    write_json(tmp_path / MATRIX_FILE, manifest)
    (row,) = handover_rows(load_result_set(tmp_path))
    assert (row.arm, row.module, row.interval_label) == ("mddpg", "reach_object", "range (n=2)")
    assert row.handover_first == pytest.approx((0.9, 0.8, 1.0))
    assert row.behind_first == pytest.approx((0.2, 0.1, 0.3))
    # the last 3 evaluations: seed 0 (0.4 + 0.5 + 0.6) / 3 = 0.5, seed 1 0.7
    assert row.behind_last == pytest.approx((0.6, 0.5, 0.7))
    assert row.handover_last[0] == pytest.approx((0.9 + 1.0) / 2)


def test_a_declared_reference_and_declared_pairs_are_compared(tmp_path):
    root = write_results(tmp_path / "results")
    manifest = json.loads((root / MATRIX_FILE).read_text())
    manifest["scenarios"][0]["reference"] = "mddpg-scratch"
    manifest["scenarios"][0]["compare"] = [["mddpg-from-reach", "finetune"]]
    write_json(root / MATRIX_FILE, manifest)
    rows = metric_rows(load_result_set(root))
    # every comparison without a suffix is now against the declared reference, not DDPG+HER
    assert {r.against for r in rows if r.metric == "jumpstart"} == {"mddpg-scratch"}
    pair = find_row(rows, "toy-push", "mddpg-from-reach", "task", "jumpstart_vs:finetune")
    # epoch 0: (0.3 + 0.1 + 0.2) / 3 - (0.3 + 0.2 + 0.1) / 3
    assert pair is not None and pair.against == "finetune" and pair.value == pytest.approx(0.0)
    assert find_row(rows, "toy-push", "finetune", "task", "jumpstart_vs:mddpg-from-reach") is None  # one way


def test_the_sequential_decision_asks_for_seeds_then_decides(tmp_path):
    """3 seeds per arm: every pair continues, asking for 2 more of each; with 5 seeds of an arm that
    reaches 60% at epoch 3 against a reference that never does (censored at its cap, 5), the pair is
    decided at the first interim: faster."""
    from modbench.analysis.decision_table import decision_family, decision_rows

    results = load_result_set(write_results(tmp_path / "three"))
    scenario = results.scenarios[0]
    family = decision_family(results, scenario)  # not a thesis scenario: every arm is judged
    assert ("mddpg-from-reach", "ddpg_her-scratch", "reference") in family
    assert ("mddpg-from-reach", "mddpg-scratch", "twin") in family
    rows = decision_rows(results)
    assert all(r.status == "continue" and (r.more_first, r.more_second) == (2, 2) for r in rows)

    root = tmp_path / "five"
    runs, quick, never = [], [0.0, 0.7, 0.7, 0.7, 0.7, 0.7], [0.0, 0.1, 0.1, 0.2, 0.1, 0.1]
    for arm, agent, success in (("fast", "mddpg", quick), ("ddpg_her-scratch", "ddpg_her", never)):
        for seed in range(5):
            key = f"toy-push.{arm}.seed{seed}.x"
            rows_ = [{"epoch": e, "env_steps": 100 * e, "updates": e, "wall_s": 1.0 + e, "success_rate": s,
                      "mean_return": -50.0} for e, s in enumerate(success)]  # fmt: skip
            config = {"scenario": "toy-push", "arm": arm, "agent": agent, "task": TARGET, "seed": seed,
                      "budget": {**BUDGET, "stop_at_success": None}}  # fmt: skip
            write_finished_run(root / key, config, {}, rows_, {})
            runs.append({"key": key, "scenario": "toy-push", "arm": arm, "seed": seed})
    arms = [{"name": "fast", "agent": "mddpg"}, {"name": "ddpg_her-scratch", "agent": "ddpg_her"}]
    scenarios = [{"name": "toy-push", "target": TARGET, "arms": arms}]
    manifest = {
        "name": "five",
        "seeds": list(range(5)),
        "budget": BUDGET,
        "runs": runs,
        "scenarios": scenarios,
    }
    write_json(root / MATRIX_FILE, manifest)
    (decided,) = decision_rows(load_result_set(root))
    assert (decided.first, decided.second, decided.status, decided.verdict) == (
        "fast", "ddpg_her-scratch", "decided", "faster",
    )  # fmt: skip
    assert decided.censored_second == 5 and "interim 1 of 2" in decided.reason


def test_modules_are_compared_only_with_the_same_module(tmp_path):
    """An arm whose reach module hands over within 0.03 m of a point behind the puck (``behind``)
    and a twin whose reach module aims at its centre (``centre``) share the name ``reach_object``,
    not the module: no module row compares them, the report lists the module as unmatched, each
    gets its own curve panel, and the module aggregate gives no probability of improvement."""
    import modbench.tasks  # noqa: F401  (registers ToyPush, whose decompositions identify the modules)
    from modbench.analysis.aggregate_table import MODULE_SCORE, aggregates
    from modbench.reporting import tables

    root = write_results(tmp_path / "results")
    for run in root.glob("toy-push.mddpg-from-reach.*"):
        config = json.loads((run / "config.json").read_text())
        config["settings"] = {"decomposition": "behind"}
        (run / "config.json").write_text(json.dumps(config))
        (run / "run_info.json").write_text(json.dumps({"decomposition": "behind"}))  # as training records it
    results = load_result_set(root)
    behind, twin = results.arm("toy-push", "mddpg-from-reach"), results.arm("toy-push", "mddpg-scratch")
    assert behind.decomposition == "behind" and twin.decomposition == "centre"
    assert behind.module_id("reach_object") != twin.module_id("reach_object")
    rows = metric_rows(results)
    assert find_row(rows, "toy-push", "mddpg-from-reach", "task", "jumpstart_vs_twin") is not None
    assert find_row(rows, "toy-push", "mddpg-from-reach", "reach_object", "jumpstart_vs_twin") is None
    assert (
        find_row(rows, "toy-push", "mddpg-from-reach", "reach_object", "jumpstart") is None
    )  # DDPG+HER: centre
    assert find_row(rows, "toy-push", "mddpg-scratch", "reach_object", "jumpstart") is not None  # same module
    unmatched = tables.metric_tables(results, rows, results.scenarios[0])["unmatched"]
    assert {(u["arm"], u["module"], u["against"]) for u in unmatched} >= {
        ("mddpg-from-reach", "reach_object", "mddpg-scratch"),
        ("mddpg-from-reach", "reach_object", "ddpg_her-scratch"),
    }
    assert "behind " in unmatched[0]["note"] and "centre " in unmatched[0]["note"]
    module_score = next(
        a for a in aggregates(results) if a.arm == "mddpg-from-reach" and a.score == MODULE_SCORE
    )
    assert module_score.improvement is None
    same = next(a for a in aggregates(results) if a.arm == "mddpg-scratch" and a.score == MODULE_SCORE)
    assert same.improvement is not None
