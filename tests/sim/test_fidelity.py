"""The committed learner-fidelity results (reports/reference/fidelity) and a fresh rerun."""

import json
import pathlib

import pytest
import torch

from modbench.core.budget import Budget
from modbench.core.provenance import cpu_identity, cpu_model, package_versions, provenance, same_cpu
from modbench.dev.fidelity import summarize
from modbench.experiments.store import read_curve
from modbench.learn.agents import make_agent

FIDELITY = pathlib.Path(__file__).resolve().parents[2] / "reports" / "reference" / "fidelity"
REACH_SEED0 = FIDELITY / "reach" / "FetchReach-v0.ddpg_her.seed0.b06dabe97a"  # make fidelity-reach's run


def test_committed_summary_is_what_the_committed_runs_give():
    """A check of the committed data: its summary.json is what today's summarize reads from its runs
    (the comparison's logic is tested on hand-made runs in tests/unit/test_fidelity_summary.py)."""
    committed = json.loads((FIDELITY / "summary.json").read_text())
    assert summarize(FIDELITY) == json.loads(json.dumps(committed))


def test_the_committed_results_show_ours_never_significantly_below_sb3():
    """What the committed runs say (no code change alters them; the learner itself is checked by
    reproducing a committed run below)."""
    summary = summarize(FIDELITY)
    reach = summary["tasks"]["modbench/FetchReach-v0"]["comparison"]
    assert reach["ours_mean_at_least_reference_at_every_budget"], reach
    push = summary["tasks"]["modbench/FetchPush-v0"]["comparison"]
    assert push["budgets_compared"] == 20
    # both stay near 0.1 for 100k one-worker steps: some budgets have a lower mean, none a CI below
    assert push["budgets_where_ours_ci_is_entirely_below"] == [], push


@pytest.mark.slow
def test_a_committed_reach_run_is_reproduced_by_the_current_code():
    committed = read_curve(REACH_SEED0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as 'modbench train' (--threads 1) made it: other counts sum floats otherwise
    try:
        curve = make_agent("ddpg_her").train("modbench/FetchReach-v0", Budget(epochs=2, cycles=10), seed=0)
    finally:
        torch.set_num_threads(threads)
    assert [p.env_steps for p in curve] == [row["env_steps"] for row in committed]
    assert [p.updates for p in curve] == [row["updates"] for row in committed]
    # The same CPU model and packages give the same floats, so the same curve. Another CPU model
    # sums floats in another order and the trajectories part after a few updates (measured: the
    # committed 0.0/0.4/0.5 reads 0.0/0.6/0.7 on an AMD EPYC), so there the test asks for the same
    # learning within the noise of a 10-episode reading: two binomial standard errors at p = 0.5.
    made = json.loads((REACH_SEED0 / "provenance.json").read_text())
    same = same_cpu(made, provenance()) is True and made["packages"] == package_versions()
    tolerance = 1e-9 if same else 2 * (0.25 / 10) ** 0.5
    for point, row in zip(curve, committed, strict=True):
        where = (made.get("cpu"), cpu_model(), cpu_identity())
        assert abs(point.success_rate - row["success_rate"]) <= tolerance, where
