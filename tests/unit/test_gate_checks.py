"""The gate refuses a reference that would let anything pass, before anything runs: nothing left to
compare after ``--scenarios`` / ``--arms``, values or bounds outside their metric's range or out of
order, rows of the wrong type or repeated, and a reference measured at another budget or on other
seeds than the matrix it is compared with (README, "The regression gate"; ``modbench.analysis.regress``).

The command-line tests use a toy matrix of their own: every refusal comes before anything trains,
so none of them trains (the results folder is never created).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from modbench.analysis.metric_table import MetricRow
from modbench.analysis.regress import (
    compare,
    keep_rows,
    read_reference,
    reference_document,
    refuse_other_protocol,
)
from modbench.analysis.results import ResultSet
from modbench.cli import main
from modbench.core.errors import ModbenchError
from modbench.experiments.matrix import load_matrix
from modbench.experiments.store import MATRIX_FILE

MATRIX = """\
name = "gate-toy"
scenarios = ["toy-push", "toy-reach-alone"]
arms = ["mddpg-from-reach", "ddpg_her-scratch"]
seeds = [0]

[budget]
epochs = 1
cycles = 1
updates_per_cycle = 1
test_episodes = 2

[scenario.toy-reach-alone]
description = "ToyReach with DDPG+HER alone: no transfer arm, so no gated row"
target = "modbench/ToyReach-v0"

[[scenario.toy-reach-alone.arm]]
name = "ddpg_her-scratch"
agent = "ddpg_her"
"""


def row(metric: str = "jumpstart", value: float = 0.8, low: float | None = 0.6, high: float | None = 1.0,
        **changes) -> dict:  # fmt: skip
    return {"scenario": "toy-push", "arm": "mddpg-from-reach", "quantity": "reach_object", "metric": metric,
            "value": value, "low": low, "high": high, "n_runs": 1, "against": "ddpg_her-scratch",
            **changes}  # fmt: skip


def document(matrix: Path | None = None, **changes) -> dict:
    """A sound reference of the toy matrix (its budget and seeds), with ``changes``."""
    budget = load_matrix(str(matrix)).budget.record() if matrix else {"test_episodes": 2}
    return {"format": 1, "matrix": "gate-toy", "command": "modbench regress ...", "seeds": [0],
            "budget": budget, "rows": [row(), row("auc", 0.9, 0.8, 1.0, against="")], **changes}  # fmt: skip


def write(path: Path, data: dict) -> Path:
    path.write_text(json.dumps(data), encoding="utf-8")
    return path


@pytest.fixture
def toy(tmp_path):
    """The toy matrix file and a sound reference for it."""
    matrix = tmp_path / "gate-toy.toml"
    matrix.write_text(MATRIX, encoding="utf-8")
    return matrix, write(tmp_path / "ref.json", document(matrix))


def regress(matrix: Path, reference: Path, results: Path, *extra: str) -> int:
    return main(["regress", "--profile", str(matrix), "--reference", str(reference), "--results",
                 str(results), "--workers", "1", *extra])  # fmt: skip


def refused(capsys, code: int) -> str:
    """The one line a refusal prints (exit 2)."""
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("modbench: error: "), err
    return err


# --- nothing left to compare --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("option", "names", "message"),
    [
        ("--arms", ["ddpg_her-scratch"], "no reference row has arm ddpg_her-scratch"),
        ("--scenarios", ["toy-reach-alone"], "no reference row has scenario toy-reach-alone"),
    ],
)
def test_a_selection_that_leaves_no_reference_row_is_refused_before_anything_runs(
    toy, tmp_path, capsys, option, names, message
):
    # the reference arm has no gated row (its own comparisons are the other arms'), and the scenario
    # without a transfer arm has none either: today's gate ran them and "passed: 0 metric(s)"
    matrix, reference = toy
    err = refused(capsys, regress(matrix, reference, tmp_path / "results", option, *names))
    assert message in err and "the gate would compare nothing" in err
    assert not (tmp_path / "results").exists()


def test_keep_rows_and_compare_refuse_an_empty_selection():
    reference = document()
    assert [r["metric"] for r in keep_rows(reference, "arm", ["mddpg-from-reach"], Path("r"))["rows"]] == [
        "jumpstart",
        "auc",
    ]
    with pytest.raises(ModbenchError, match="no reference row has scenario other: the gate would compare"):
        keep_rows(reference, "scenario", ["other"], Path("r"))
    with pytest.raises(ModbenchError, match="the gate would compare nothing"):
        compare({**reference, "rows": []}, [])


# --- values and bounds of the metric's range, in order ----------------------------------------


def test_a_bound_outside_the_range_would_pass_a_drop_from_one_to_zero():
    """Why a reference's bounds are checked: the tolerance is at least ``value - low``."""
    nonsense = {"budget": {"test_episodes": 1000}, "rows": [row("auc", 1.0, -5.0, 1.0)]}
    measured = MetricRow("toy-push", "mddpg-from-reach", "reach_object", "auc", 0.0, 0.0, 0.0, 1, 1)
    assert compare(nonsense, [measured])[0].status == "ok"  # tolerance 6: anything passes


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (row("auc", 1.0, -5.0, 1.0), "rows[0].low = -5.0 is outside the range of auc ([0, 1])"),
        (row("auc", 1.5, None, None), "rows[0].value = 1.5 is outside the range of auc ([0, 1])"),
        (row("asymptotic", 0.9, 0.8, 1.2), "rows[0].high = 1.2 is outside the range of asymptotic ([0, 1])"),
        (row("asymptotic", -0.1, None, None), "rows[0].value = -0.1 is outside the range of asymptotic"),
        (row("jumpstart", -1.5, None, None), "rows[0].value = -1.5 is outside the range of jumpstart"),
        (row("jumpstart", 0.5, -2.0, 1.0), "rows[0].low = -2.0 is outside the range of jumpstart ([-1, 1])"),
        (row("forward_transfer", 1.2, None, None), "value = 1.2 is outside the range of forward_transfer"),
        (row("auc", 0.5, 0.6, 0.9), "rows[0] has low 0.6, value 0.5, high 0.9: an interval must hold"),
        (row("jumpstart", 0.5, 0.1, 0.4), "rows[0] has low 0.1, value 0.5, high 0.4: an interval must hold"),
    ],
)  # fmt: skip
def test_a_row_outside_its_metrics_range_or_out_of_order_is_refused(tmp_path, bad, message):
    path = write(tmp_path / "ref.json", document(rows=[bad]))
    with pytest.raises(ModbenchError) as error:
        read_reference(path, "gate-toy")
    assert message in str(error.value) and str(error.value).startswith(str(path))


@pytest.mark.parametrize(
    "good",
    [
        row("forward_transfer", -1.25, -2.0, -0.5),  # (0.1 - 0.6) / (1 - 0.6): unbounded below
        row("auc", 1.0 + 1e-12, None, None),  # an area's rounding
        row("asymptotic", 0.1 + 0.1 + 0.1 - 0.2, 0.1, 0.1),  # a mean's rounding above its maximum
        row("jumpstart", -1.0, -1.0, -1.0),
        row("auc", 0.5, None, 0.7),  # a bound may be null
    ],
)
def test_rows_within_range_up_to_rounding_are_accepted(tmp_path, good):
    assert read_reference(write(tmp_path / "ref.json", document(rows=[good])), "gate-toy")["rows"] == [good]


def test_the_shipped_gate_reference_is_within_range():
    shipped = Path(__file__).resolve().parents[2] / "reports" / "reference" / "gate" / "ci.json"
    reference = read_reference(shipped, "ci")
    refuse_other_protocol(reference, shipped, load_matrix("ci").manifest())  # and at the ci protocol


# --- rows of the wrong type, repeated rows -------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"rows": [row(scenario=["toy-push"])]},
         "rows[0].scenario must be a non-empty string, got ['toy-push']"),
        ({"rows": [row(arm=3)]}, "rows[0].arm must be a non-empty string, got 3"),
        ({"rows": [row(quantity=None)]}, "rows[0].quantity must be a non-empty string, got None"),
        ({"rows": [row(metric=["auc"])]}, "rows[0].metric must be a non-empty string, got ['auc']"),
        ({"rows": [row(value=[0.5])]}, "rows[0].value must be a finite number, got [0.5]"),
        ({"rows": [row(high="1.0")]}, "rows[0].high must be a finite number, got '1.0'"),
        ({"budget": [10]}, "budget must be an object of budget fields, got [10]"),
        ({"rows": [row(), row("auc", 0.9, 0.8, 1.0), row(value=0.7)]},
         "rows[2] repeats rows[0] (toy-push mddpg-from-reach reach_object jumpstart)"),
    ],
)  # fmt: skip
def test_rows_of_the_wrong_type_and_repeated_rows_are_refused_in_one_line(tmp_path, changes, message):
    path = write(tmp_path / "ref.json", document(**changes))
    with pytest.raises(ModbenchError) as error:
        read_reference(path, "gate-toy")
    assert message in str(error.value) and "\n" not in str(error.value)


@pytest.mark.parametrize(
    "changes",
    [{"rows": [row(scenario=["toy-push"])]}, {"budget": [10]}, {"rows": [row(), row(value=0.7)]}],
)
def test_the_gate_command_refuses_a_malformed_reference_with_one_line(toy, tmp_path, capsys, changes):
    matrix, _ = toy
    reference = write(tmp_path / "bad.json", document(matrix, **changes))
    refused(capsys, regress(matrix, reference, tmp_path / "results"))  # not a traceback
    assert not (tmp_path / "results").exists()


# --- another protocol ----------------------------------------------------------------------------


def _with_budget(matrix: Path, **fields) -> dict:
    return {**load_matrix(str(matrix)).budget.record(), **fields}


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (lambda m: {"budget": _with_budget(m, epochs=2)}, "budget.epochs 2 (reference) vs 1"),
        (lambda m: {"budget": _with_budget(m, test_episodes=10)}, "budget.test_episodes 10 (reference) vs 2"),
        (lambda m: {"budget": _with_budget(m, stop_window=3)}, "budget.stop_window 3 (reference) vs 1"),
        (lambda m: {"seeds": [0, 1]}, "seeds [0, 1] (reference) vs [0]"),
        (lambda m: {"seeds": [1]}, "seeds [1] (reference) vs [0]"),
        (lambda m: {"arm_seeds": {"ddpg_her-scratch": [0, 1]}},
         "arm_seeds.ddpg_her-scratch [0, 1] (reference) vs [0]"),
        (lambda m: {"arm_budget": {"ddpg_her-scratch": _with_budget(m, epochs=4)}},
         "arm_budget.ddpg_her-scratch.epochs 4 (reference) vs 1"),
    ],
)  # fmt: skip
def test_a_reference_of_another_budget_or_other_seeds_is_refused_before_anything_runs(
    toy, tmp_path, capsys, changes, message
):
    matrix, _ = toy
    reference = write(tmp_path / "other.json", document(matrix, **changes(matrix)))
    err = refused(capsys, regress(matrix, reference, tmp_path / "results"))
    assert "the reference was measured at another protocol than matrix 'gate-toy' runs" in err
    assert message in err
    assert not (tmp_path / "results").exists()


def test_the_protocol_check_reads_seeds_in_any_order_and_an_unset_stop_window_as_one(toy):
    matrix, _ = toy
    manifest = load_matrix(str(matrix)).manifest()
    same = document(matrix, budget={**manifest["budget"], "stop_window": 1})
    refuse_other_protocol(same, Path("r"), manifest)  # stop_window 1 is what a budget leaves unrecorded
    two = {**manifest, "seeds": [1, 0]}
    refuse_other_protocol(document(matrix, seeds=[0, 1]), Path("r"), two)
    with pytest.raises(
        ModbenchError, match="seeds must be the list of seeds the reference was measured with"
    ):
        refuse_other_protocol({**document(matrix), "seeds": None}, Path("r"), manifest)  # an old reference
    with pytest.raises(ModbenchError, match="arm_seeds must map each arm to its own seeds"):
        refuse_other_protocol(document(matrix, arm_seeds={"a": "0"}), Path("r"), manifest)


def test_a_reference_records_the_arms_own_seeds_and_budgets_and_is_checked_against_them(tmp_path):
    budget = {"epochs": 1, "cycles": 1, "test_episodes": 2}
    manifest = {"name": "m", "budget": budget, "seeds": [0], "arm_seeds": {"b": [0, 1]},
                "arm_budget": {"b": {**budget, "epochs": 3}}}  # fmt: skip
    (tmp_path / MATRIX_FILE).write_text(json.dumps(manifest), encoding="utf-8")
    results = ResultSet(tmp_path, "m", "", budget, (0,), [], {}, [], [], [])
    reference = reference_document([], results, "modbench regress ...")
    assert reference["arm_seeds"] == {"b": [0, 1]} and reference["arm_budget"]["b"]["epochs"] == 3
    refuse_other_protocol(reference, Path("r"), manifest)
    with pytest.raises(ModbenchError, match=r"arm_budget\.b\.epochs 3 \(reference\) vs 1"):
        refuse_other_protocol(reference, Path("r"), {**manifest, "arm_budget": {}})
    (tmp_path / MATRIX_FILE).write_text(json.dumps({**manifest, "arm_seeds": {}, "arm_budget": {}}))
    plain = reference_document([], results, "modbench regress ...")
    assert "arm_seeds" not in plain and "arm_budget" not in plain  # the ci reference keeps its shape
