"""Soft copy: parameter averaging or distillation? A measurement, run with:

    .venv/bin/python reports/reference/design/soft_transfer.py > reports/reference/design/soft_transfer.txt

For the reach_object module of Push and of PickAndPlace, the two most similar compatible modules of
the shipped repository (other tasks' reach modules) are combined, weighted by similarity, by
parameter averaging or by distillation, and the result is evaluated before any update (epoch 0,
50 test episodes, 3 seeds) next to the hard copy of the single most similar module.
"""

import numpy as np
import torch

import modbench.tasks  # noqa: F401
from modbench.learn.agents import Budget, make_agent
from modbench.core.registry import load_builtin_agents

ARMS = {
    "hard": {"transfer": "hard"},
    "soft-average": {"transfer": "soft", "soft_k": 2, "soft_method": "average"},
    "soft-distill": {"transfer": "soft", "soft_k": 2, "soft_method": "distill"},
}


def main() -> None:
    torch.set_num_threads(1)
    load_builtin_agents()
    for target in ("modbench/FetchPush-v0", "modbench/FetchPickAndPlace-v0"):
        for arm, settings in ARMS.items():
            rates, sources = [], None
            for seed in (0, 1, 2):
                agent = make_agent("mddpg", **settings)
                curve = agent.train(target, Budget(epochs=0, test_episodes=50), seed)
                rates.append(curve[0].module_success["reach_object"])
                sources = next(c for c in agent.run_info()["transfer"] if c["module"] == "reach_object")["sources"]
            print(f"{target} {arm:13} epoch-0 reach_object success {np.round(rates, 2).tolist()} mean {np.mean(rates):.2f}")
            print(f"    sources (id, weight): {sources}")


if __name__ == "__main__":
    main()
