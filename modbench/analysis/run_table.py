"""The run table of a result set: each finished run's own task-level numbers (its evaluations,
steps, wall time, stop, asymptote and time to threshold), which the arm's rows of
``modbench.analysis.metric_table`` pool over its seeds; the report's per-run table and the replay
comparison (``modbench.analysis.replay``) read it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from modbench.analysis import metrics
from modbench.analysis.measures import arm_ttt, decomposition_label
from modbench.analysis.results import TASK, ResultSet


@dataclass(frozen=True)
class RunRow:
    """One finished run's own task-level numbers: the arm's rows (``metric_rows``) pool these over
    its seeds."""

    scenario: str
    arm: str
    seed: int
    run: str  # the run's folder name
    evaluations: int  # its own evaluations, epoch 0 included
    last_epoch: int  # of its last evaluation
    env_steps: int  # target-task env steps at its last evaluation
    wall_s: float  # wall seconds of its target phase
    stopped: bool  # ended by the stop rule before the budget's last epoch
    stop_at: float | None  # the stop rule's test success level (None: no stop rule)
    asymptotic: float  # what the arm's "asymptotic" averages: the mean of its own last evaluations
    last_evaluations: tuple[float, ...]  # those evaluations (``ArmCurves.own_window``: up to 3)
    ttt_epochs: float  # epochs to the threshold by the running mean; inf: not reached (censored)
    horizon_epochs: float  # the arm's budget in epochs: where a censored run is counted
    wall_to_threshold_s: float  # wall seconds to the epoch it reached the threshold (not reached: to its end)
    decomposition: str = ""  # its arm's decomposition and its content digest: "centre 0672a59e"

    def record(self) -> dict[str, Any]:
        return {
            k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in asdict(self).items()
        }


def run_rows(results: ResultSet, threshold: float = metrics.THRESHOLD) -> list[RunRow]:
    """One ``RunRow`` per finished run, by scenario, arm (in the scenario's order) and seed."""
    out = []
    for scenario in results.scenarios:
        for arm_name, _ in scenario.arms:
            arm = results.arm(scenario.name, arm_name)
            if arm is None:
                continue
            asymptote, window = arm.own_last(TASK), arm.own_window()
            ttt = arm_ttt(arm, TASK, arm.epochs, threshold, metrics.TTT_WINDOW)
            for i, seed in enumerate(arm.seeds):
                n = int(arm.evaluated[i])
                own = arm.success[i, n - int(window[i]) : n]
                at = int(np.searchsorted(arm.epochs, ttt[i])) if np.isfinite(ttt[i]) else n - 1
                out.append(
                    RunRow(
                        scenario.name,
                        arm_name,
                        seed,
                        arm.run_dirs[i].name if arm.run_dirs else "",
                        n,
                        int(arm.epochs[n - 1]),
                        int(arm.env_steps[n - 1]),
                        float(arm.wall_s[i]),
                        bool(arm.stopped[i]),
                        arm.stop_at,
                        float(asymptote[i]),
                        tuple(float(v) for v in own),
                        float(ttt[i]),
                        float(arm.epochs[-1]),
                        float(arm.wall[i, min(at, n - 1)]),
                        decomposition_label(arm),
                    )
                )
    return out
