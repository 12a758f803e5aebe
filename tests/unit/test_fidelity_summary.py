"""``modbench fidelity``'s comparison of our DDPG+HER with SB3's, on hand-made runs whose answer is
computed by hand (the committed fidelity results are read by tests/sim/test_fidelity.py)."""

from modbench.dev.fidelity import summarize
from modbench.experiments.store import write_finished_run

TASK = "modbench/FetchPush-v0"
# agent -> success per seed at env steps 0, 100, 200, 300
CURVES = {
    "ddpg_her": [[0.0, 0.1, 0.5, 0.28], [0.0, 0.1, 0.6, 0.30]],
    "sb3_ddpg_her": [[0.0, 0.5, 0.4, 0.20], [0.0, 0.6, 0.5, 0.40]],
}


def _write(root):
    for agent, seeds in CURVES.items():
        for seed, success in enumerate(seeds):
            rows = [{"epoch": e, "env_steps": 100 * e, "updates": e, "wall_s": 0.0, "success_rate": s,
                     "mean_return": 0.0} for e, s in enumerate(success)]  # fmt: skip
            config = {"agent": agent, "task": TASK, "seed": seed, "budget": {"epochs": 3}}
            write_finished_run(root / f"{agent}-seed{seed}", config, {}, rows, {})
    return root


def test_the_comparison_flags_lower_means_and_intervals_entirely_below(tmp_path):
    summary = summarize(_write(tmp_path))
    agents = summary["tasks"][TASK]["agents"]
    assert agents["ddpg_her"]["curve"]["100"]["mean"] == 0.1
    sb3_at_100 = agents["sb3_ddpg_her"]["curve"]["100"]
    assert (sb3_at_100["ci_low"], sb3_at_100["ci_high"]) == (0.5, 0.6)  # 2 seeds: the bootstrap is the range
    assert agents["ddpg_her"]["first_steps_at"]["0.5"] == {"0": 200.0, "1": 200.0}
    assert agents["sb3_ddpg_her"]["first_steps_at"]["0.5"] == {"0": 100.0, "1": 100.0}
    comparison = summary["tasks"][TASK]["comparison"]
    # step 0 is not compared; at 100 ours [0.1, 0.1] lies below [0.5, 0.6]; at 300 the mean 0.29 is
    # lower than 0.30 but [0.28, 0.30] overlaps [0.20, 0.40]; at 200 ours is ahead
    assert comparison == {
        "budgets_compared": 3,
        "ours_mean_at_least_reference_at_every_budget": False,
        "budgets_where_ours_mean_is_lower": ["100", "300"],
        "budgets_where_ours_ci_is_entirely_below": ["100"],
    }
