"""The regression gate can fail: the ci matrix with transfer disabled regresses against the reference."""

from __future__ import annotations

from pathlib import Path

import pytest

from modbench.analysis.regress import read_reference
from modbench.cli import main

REFERENCE = Path(__file__).resolve().parents[2] / "reports" / "reference" / "gate" / "ci.json"

pytestmark = pytest.mark.slow


def test_reference_was_made_by_the_projects_own_command():
    reference = read_reference(REFERENCE)
    assert reference["command"].startswith("modbench regress --profile ci ")
    assert "--update-reference" in reference["command"]
    jumpstarts = [
        r for r in reference["rows"]
        if (r["arm"], r["quantity"], r["metric"]) == ("mddpg-from-reach", "reach_object", "jumpstart")
    ]  # fmt: skip
    assert len(jumpstarts) == 2 and all(r["value"] > 0.5 for r in jumpstarts)  # the reach module transfers


def test_gate_fails_with_transfer_disabled_and_names_the_metric(tmp_path, capsys):
    code = main(
        ["regress", "--profile", "ci", "--reference", str(REFERENCE), "--without-transfer",
         "--scenarios", "thesis-s2",  # one scenario shows it: 4 runs, not 8
         "--results", str(tmp_path / "results"), "--workers", "2"]
    )  # fmt: skip
    out = capsys.readouterr().out
    assert code == 1
    assert "reference metric(s) of scenarios thesis-s2 only" in out
    failed = [line for line in out.splitlines() if line.startswith("regress: FAILED")]
    assert failed and "jumpstart (thesis-s2 mddpg-from-reach reach_object)" in failed[0]
    assert "thesis-s1" not in failed[0]
