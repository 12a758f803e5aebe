"""The documented Python API: modbench.run_matrix, modbench.load_results, modbench.report."""

import pytest

import modbench
from modbench.core.errors import ModbenchError

MATRIX = """name = "api"
scenarios = ["toy-push"]
arms = ["mddpg-from-reach", "ddpg_her-scratch"]
seeds = [0]
[budget]
epochs = 1
cycles = 1
updates_per_cycle = 2
test_episodes = 2
"""


def test_run_load_and_report_from_python(tmp_path):
    path = tmp_path / "api.toml"
    path.write_text(MATRIX)
    report = modbench.run_matrix(path, tmp_path / "results", workers=2)
    assert len(report.finished) == 2 and not report.failed
    again = modbench.run_matrix(str(path), tmp_path / "results")
    assert len(again.skipped) == 2 and not again.finished
    frame = modbench.load_results(tmp_path / "results")
    assert (
        set(frame["arm"]) == {"mddpg-from-reach", "ddpg_her-scratch"} and len(frame) == 4
    )  # 2 runs x 2 epochs
    assert {"run", "scenario", "seed", "epoch", "success_rate"} <= set(frame.columns)
    outputs = modbench.report(tmp_path / "results", tmp_path / "report")
    assert outputs.html.exists() and outputs.pdf.exists() and outputs.metrics.exists()


def test_bad_input_raises_the_one_line_error(tmp_path):
    with pytest.raises(ModbenchError, match="no matrix file or profile 'nope'"):
        modbench.run_matrix("nope", tmp_path / "results")
    with pytest.raises(ModbenchError, match="no such results folder"):
        modbench.report(tmp_path / "missing")
