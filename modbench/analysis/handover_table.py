"""The hand-over table of a result set: for each arm and module that records its hand-over side
(``behind/<module>``), how often it handed control on, and from behind the object, at epoch 0 and
over its last evaluations (README: "Metrics, the report and the regression gate").
"""

from __future__ import annotations

from dataclasses import dataclass

from modbench.analysis import metrics
from modbench.analysis.results import ResultSet
from modbench.analysis.stats import Interval, interval_label, seed_interval


@dataclass(frozen=True)
class HandoverRow:
    """How one module of one arm handed control on: at epoch 0 and over the last evaluations, the
    fraction of test episodes it handed over in, and in which it did so from behind the object;
    each ``(mean, low, high)`` over seeds with the interval ``interval_label``."""

    scenario: str
    arm: str
    module: str
    handover_first: Interval
    handover_last: Interval
    behind_first: Interval
    behind_last: Interval
    n_runs: int
    interval_label: str


def handover_rows(results: ResultSet) -> list[HandoverRow]:
    """One ``HandoverRow`` per arm and module that records its hand-over side (``behind/<module>``)."""
    out = []
    for (scenario, arm_name), arm in sorted(results.arms.items()):
        for module, behind in arm.behind.items():
            handover = arm.modules[module]
            out.append(
                HandoverRow(
                    scenario,
                    arm_name,
                    module,
                    seed_interval(metrics.initial_performance(handover)),
                    seed_interval(arm.own_last(module)),
                    seed_interval(metrics.initial_performance(behind)),
                    seed_interval(arm.own_last_of(behind)),
                    len(arm.seeds),
                    interval_label(len(arm.seeds)),
                )  # fmt: skip
            )
    return out
