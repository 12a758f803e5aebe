"""The per-task, per-agent CPU cost table that ``modbench run --dry-run`` estimates a first run from
(``modbench/experiments/cpu_estimates.json``), made from the committed thesis campaign's finished runs
(``reports/reference/thesis-campaign/*/*/``: ``config.json`` has the agent, task and budget,
``curve.csv`` the cumulative ``wall_s`` of every epoch).

    python tools/cpu_estimates.py            # writes modbench/experiments/cpu_estimates.json

For each task and agent: the runs and epochs measured, the mean wall seconds per epoch (evaluation
included) at the budget they ran, and the mean wall seconds per env step (the last row's ``wall_s``
over its ``env_steps``, as ``modbench.experiments.runner`` measures finished runs), which the
estimate multiplies by a run's remaining env steps. The seconds are those of the campaign's machine.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN = "reports/reference/thesis-campaign"
OUT = ROOT / "modbench" / "experiments" / "cpu_estimates.json"
COMMAND = "python tools/cpu_estimates.py"
BUDGET_FIELDS = ("cycles", "rollouts_per_cycle", "updates_per_cycle", "test_episodes", "workers_equivalent")


def table(campaign: Path) -> dict[str, dict[str, dict[str, object]]]:
    """task -> agent -> what its finished runs in ``campaign`` cost."""
    runs: dict[tuple[str, str], list[tuple[dict[str, object], list[dict[str, float]]]]] = {}
    for done in sorted(campaign.glob("*/*/DONE")):
        config = json.loads((done.parent / "config.json").read_text())
        with open(done.parent / "curve.csv", newline="") as handle:
            rows = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(handle)]
        if len(rows) > 1 and rows[-1]["env_steps"] > 0:
            runs.setdefault((str(config["task"]), str(config["agent"])), []).append((config["budget"], rows))
    out: dict[str, dict[str, dict[str, object]]] = {}
    for (task, agent), found in sorted(runs.items()):
        per_epoch = [
            b["wall_s"] - a["wall_s"] for _, rows in found for a, b in zip(rows, rows[1:], strict=False)
        ]
        per_step = [rows[-1]["wall_s"] / rows[-1]["env_steps"] for _, rows in found]
        budgets = {
            json.dumps({k: budget.get(k) for k in BUDGET_FIELDS}, sort_keys=True) for budget, _ in found
        }
        out.setdefault(task, {})[agent] = {
            "runs": len(found),
            "epochs": len(per_epoch),
            "seconds_per_epoch": round(sum(per_epoch) / len(per_epoch), 3),
            "seconds_per_env_step": round(sum(per_step) / len(per_step), 6),
            "budget": [json.loads(b) for b in sorted(budgets)],
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=OUT, help=f"the table (default {OUT.relative_to(ROOT)})")
    args = parser.parse_args()
    data = {
        "command": COMMAND,
        "source": f"{CAMPAIGN}/*/*/ (config.json: agent, task, budget; curve.csv: wall_s per epoch)",
        "about": "wall seconds of the thesis campaign's finished runs, on the campaign's machine; "
        "modbench run --dry-run estimates a run of a task and agent with no finished run in its results "
        "folder as its remaining env steps times seconds_per_env_step",
        "estimates": table(ROOT / CAMPAIGN),
    }
    args.out.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    print(f"{args.out}: {sum(len(a) for a in data['estimates'].values())} task/agent pair(s)")


if __name__ == "__main__":
    main()
