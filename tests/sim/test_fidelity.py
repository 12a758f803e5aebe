"""The committed learner-fidelity results (reports/reference/fidelity, issue 3) and a fresh rerun."""

import json
import pathlib

import pytest

from modbench.agents import Budget, make_agent
from modbench.fidelity import summarize
from modbench.store import read_curve

FIDELITY = pathlib.Path(__file__).resolve().parents[2] / "reports" / "reference" / "fidelity"


def test_committed_summary_is_what_the_committed_runs_give():
    committed = json.loads((FIDELITY / "summary.json").read_text())
    assert summarize(FIDELITY) == json.loads(json.dumps(committed))


def test_ours_is_at_least_sb3_at_every_equal_budget():
    summary = summarize(FIDELITY)
    for task in ("modbench/FetchReach-v0", "modbench/FetchPush-v0"):
        comparison = summary["tasks"][task]["comparison"]
        assert comparison["budgets_compared"] >= 2
        assert comparison["ours_mean_at_least_reference_at_every_budget"], (task, comparison)


@pytest.mark.slow
def test_a_committed_reach_run_is_reproduced_by_the_current_code():
    committed = read_curve(FIDELITY / "reach" / "ddpg_her-seed0")
    curve = make_agent("ddpg_her").train("modbench/FetchReach-v0", Budget(epochs=2, cycles=10), seed=0)
    assert [p.env_steps for p in curve] == [row["env_steps"] for row in committed]
    assert [p.updates for p in curve] == [row["updates"] for row in committed]
    # the same machine type and torch build give the same floats; allow other CPUs one test episode
    for point, row in zip(curve, committed, strict=True):
        assert abs(point.success_rate - row["success_rate"]) <= 0.1 + 1e-9
