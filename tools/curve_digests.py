"""Curves and final-state digests of three fixed runs, to show that a change keeps the arithmetic:
toy DDPG+HER, toy M-DDPG with hard transfer from the shipped modules, and FetchReach seed 0 (the
fidelity protocol, 2 epochs of 10 cycles). One torch thread, the same CPU and packages.

    python tools/curve_digests.py before.json [--site DIR]   # DIR: an installed copy of another commit
    python tools/curve_digests.py after.json
    cmp before.json after.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("out", type=Path, help="JSON file the curves and digests are written to")
    parser.add_argument(
        "--site", help="import modbench from this folder (an installed copy of another commit)"
    )
    args = parser.parse_args()
    if args.site:
        here = str(Path(__file__).resolve().parents[1])
        sys.path[:] = [args.site] + [p for p in sys.path if p not in ("", here)]
    import torch
    from safetensors.numpy import load_file

    import modbench.tasks  # noqa: F401  (registers the tasks)
    from modbench.core.budget import Budget
    from modbench.experiments.builtins import load_builtin_agents
    from modbench.learn.agents import make_agent

    load_builtin_agents()
    torch.set_num_threads(1)
    toy = Budget(epochs=2, cycles=3, updates_per_cycle=10, test_episodes=5)
    runs = {
        "toy-ddpg_her": ("ddpg_her", "modbench/ToyPush-v0", toy, {"hidden": (64, 64)}),
        "toy-mddpg-hard": ("mddpg", "modbench/ToyPush-v0", toy, {"hidden": (64, 64), "transfer": "hard"}),
        "fetchreach-seed0": ("ddpg_her", "modbench/FetchReach-v0", Budget(epochs=2, cycles=10), {}),
    }
    found: dict[str, dict[str, object]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (agent, task, budget, settings) in runs.items():
            checkpoint = Path(tmp) / name
            curve = make_agent(agent, **settings).train(task, budget, 0, checkpoint=checkpoint)
            arrays = load_file(checkpoint / "state.safetensors")
            digest = hashlib.sha256(b"".join(arrays[k].tobytes() for k in sorted(arrays))).hexdigest()
            rows = [{k: v for k, v in point.row().items() if k != "wall_s"} for point in curve]
            found[name] = {"curve": rows, "state_sha256": digest}
            print(name, [point.success_rate for point in curve], digest[:12], flush=True)
    args.out.write_text(json.dumps(found, indent=1, sort_keys=True))


if __name__ == "__main__":
    main()
