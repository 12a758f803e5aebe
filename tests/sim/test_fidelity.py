"""The committed learner-fidelity results (reports/reference/fidelity, issue 3) and a fresh rerun."""

import json
import pathlib

import pytest
import torch

from modbench.agents import Budget, make_agent
from modbench.fidelity import summarize
from modbench.store import read_curve

FIDELITY = pathlib.Path(__file__).resolve().parents[2] / "reports" / "reference" / "fidelity"


def test_committed_summary_is_what_the_committed_runs_give():
    committed = json.loads((FIDELITY / "summary.json").read_text())
    assert summarize(FIDELITY) == json.loads(json.dumps(committed))


def test_ours_is_never_significantly_below_sb3():
    summary = summarize(FIDELITY)
    reach = summary["tasks"]["modbench/FetchReach-v0"]["comparison"]
    assert reach["ours_mean_at_least_reference_at_every_budget"], reach
    push = summary["tasks"]["modbench/FetchPush-v0"]["comparison"]
    assert push["budgets_compared"] == 20
    # both stay near 0.1 for 100k one-worker steps: some budgets have a lower mean, none a CI below
    assert push["budgets_where_ours_ci_is_entirely_below"] == [], push


@pytest.mark.slow
def test_a_committed_reach_run_is_reproduced_by_the_current_code():
    committed = read_curve(FIDELITY / "reach" / "ddpg_her-seed0")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as 'modbench train' (--threads 1) made it: other counts sum floats otherwise
    try:
        curve = make_agent("ddpg_her").train("modbench/FetchReach-v0", Budget(epochs=2, cycles=10), seed=0)
    finally:
        torch.set_num_threads(threads)
    assert [p.env_steps for p in curve] == [row["env_steps"] for row in committed]
    assert [p.updates for p in curve] == [row["updates"] for row in committed]
    # the same machine type and torch build give the same floats; allow other CPUs one test episode
    for point, row in zip(curve, committed, strict=True):
        assert abs(point.success_rate - row["success_rate"]) <= 0.1 + 1e-9
