"""The gate's comparison: tolerances from the reference's interval and the sampling noise, regressions,
missing rows."""

from __future__ import annotations

import copy
import math

import pytest

from modbench.analysis.metric_table import MetricRow
from modbench.analysis.regress import compare, gated_rows, sampling_noise, tolerance


def row(metric: str, value: float, low: float, high: float, quantity: str = "reach_object") -> MetricRow:
    return MetricRow("s", "mddpg", quantity, metric, value, low, high, 2, 2)


def reference(*rows: MetricRow, test_episodes: int = 1000) -> dict:
    return {"format": 1, "budget": {"test_episodes": test_episodes}, "rows": [r.record() for r in rows]}


def test_sampling_noise_is_two_standard_errors_of_a_difference_of_rates_at_one_half():
    assert sampling_noise(20) == pytest.approx(2 * math.sqrt(0.25 / 20 + 0.25 / 20))  # 0.316
    assert sampling_noise(80) == pytest.approx(sampling_noise(20) / 2)  # 4x the episodes: half the noise


def test_tolerance_is_the_largest_of_the_lower_half_interval_the_floor_and_the_noise():
    assert tolerance(0.9, 0.5, 2000) == pytest.approx(0.4)  # a wide reference interval
    assert tolerance(0.9, 0.9, 2000) == pytest.approx(0.05)  # a point interval, many episodes: the floor
    assert tolerance(0.9, 0.85, 20) == pytest.approx(sampling_noise(20))  # the ci budget: the noise


def test_compare_flags_a_drop_beyond_the_tolerance_only():
    ref = reference(row("jumpstart", 0.9, 0.8, 1.0), row("auc", 0.5, 0.5, 0.5))
    ok = compare(ref, [row("jumpstart", 0.81, 0.7, 0.9), row("auc", 0.46, 0.4, 0.5)])
    assert [line.status for line in ok] == ["ok", "ok"]
    bad = compare(ref, [row("jumpstart", 0.79, 0.7, 0.9), row("auc", 0.7, 0.7, 0.7)])
    assert [line.status for line in bad] == ["REGRESSED", "improved"]
    assert bad[0].tolerance == pytest.approx(0.1)


def test_at_few_test_episodes_a_drop_within_the_noise_passes_and_a_broken_transfer_fails():
    # the ci budget: 10 test episodes x 2 seeds; a baseline's module success moving by two episodes in
    # twenty is another CPU's draw, the reach module's jumpstart falling from 0.9 to 0 is not
    ref = reference(row("asymptotic", 0.125, 0.05, 0.2), row("jumpstart", 0.9, 0.8, 1.0), test_episodes=10)
    lines = compare(ref, [row("asymptotic", 0.025, 0.0, 0.05), row("jumpstart", 0.0, -0.1, 0.1)])
    assert [line.status for line in lines] == ["ok", "REGRESSED"]


def test_a_missing_or_undefined_measurement_fails():
    ref = reference(row("jumpstart", 0.9, 0.8, 1.0))
    assert compare(ref, [])[0].status == "missing"
    assert compare(ref, [row("jumpstart", float("nan"), float("nan"), float("nan"))])[0].status == "REGRESSED"


def test_only_defined_higher_is_better_transfer_metrics_are_gated():
    rows = [
        row("jumpstart", 0.9, 0.8, 1.0),
        row("ttt_epochs", 3.0, 2.0, 4.0),  # lower is better, and censored at times: not gated
        row("transfer_ratio", 10.0, 5.0, 20.0),  # a ratio of areas, its denominator at the floor: not gated
        row("forward_transfer", float("nan"), float("nan"), float("nan")),  # undefined in the reference
        MetricRow("s", "ddpg_her", "task", "auc", 0.1, 0.0, 0.2, 2, 0),  # the reference arm itself
    ]
    assert [r.metric for r in gated_rows(rows)] == ["jumpstart"]


def _reference_row(**changes) -> dict:
    return {"scenario": "s", "arm": "a", "quantity": "task", "metric": "auc", "value": 0.5, "low": 0.4,
            "high": None, "n_runs": 2, **changes}  # fmt: skip


def _reference_file(tmp_path, **changes):
    import json

    document = {"format": 1, "matrix": "ci", "command": "modbench regress ...",
                "budget": {"test_episodes": 10}, "rows": [_reference_row()]}  # fmt: skip
    document.update(changes)
    path = tmp_path / "ref.json"
    path.write_text(json.dumps(document).replace('"NaN"', "NaN"))
    return path


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"rows": []}, "has no rows: the gate would compare nothing"),
        ({"rows": [_reference_row(value="NaN")]}, "rows[0].value must be a finite number, got nan"),
        ({"rows": [_reference_row(value="0.5")]}, "rows[0].value must be a finite number, got '0.5'"),
        ({"rows": [_reference_row(low=True)]}, "rows[0].low must be a finite number, got True"),
        ({"rows": [_reference_row(n_runs=0)]}, "rows[0].n_runs must be a positive integer, got 0"),
        ({"rows": [_reference_row(metric="transfer_ratio")]}, "rows[0].metric 'transfer_ratio' is not gated"),
        ({"budget": {"epochs": 2}}, "budget.test_episodes must be a positive integer, got None"),
        ({"matrix": "smoke"}, "this reference is for matrix 'smoke', not 'ci'"),
    ],
)
def test_a_reference_that_would_let_anything_pass_is_refused(tmp_path, changes, message):
    from modbench.analysis.regress import read_reference
    from modbench.core.errors import ModbenchError

    with pytest.raises(ModbenchError) as error:
        read_reference(_reference_file(tmp_path, **changes), "ci")
    assert message in str(error.value)
    assert read_reference(_reference_file(tmp_path), "ci")["rows"][0]["value"] == 0.5


def test_regress_refuses_another_matrix_reference_before_running_anything(tmp_path):
    import subprocess
    import sys

    reference = _reference_file(tmp_path)
    result = subprocess.run(
        [sys.executable, "-m", "modbench", "regress", "--profile", "smoke", "--reference", str(reference),
         "--results", str(tmp_path / "results")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 2 and "this reference is for matrix 'ci', not 'smoke'" in result.stderr
    assert not (tmp_path / "results").exists()


def test_the_gates_control_arms_transfer_nothing_as_each_agent_says(monkeypatch):
    """``--without-transfer``: an M-DDPG arm learns from scratch (transfer none, no sources); an
    agent that transfers nothing, or a plain factory function (a plugin's), keeps its settings."""
    from modbench.experiments.builtins import load_builtin_agents
    from modbench.learn.agents import register_agent, untransferred_settings

    load_builtin_agents()
    mine = {"transfer": "hard", "sources": {"reach_object": "modbench/FetchReach-v0:reach"}, "soft_k": 3}
    assert untransferred_settings("mddpg", mine) == {"transfer": "none", "sources": {}, "soft_k": 3}
    assert untransferred_settings("ddpg_her", {"lr_actor": 0.01}) == {"lr_actor": 0.01}
    from modbench.learn import agents

    monkeypatch.setattr(agents, "_AGENTS", copy.deepcopy(agents._AGENTS))  # the registry as it was after
    register_agent("gate-test-factory", lambda **settings: None)  # type: ignore[arg-type,return-value]
    assert untransferred_settings("gate-test-factory", {"sources": [1]}) == {"sources": [1]}
