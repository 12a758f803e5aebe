"""The sequential decision over seeds of a result set: each scenario's family of pairs decided
together by AdaStop (``modbench.analysis.sequential``) on each run's epochs to the threshold, in
interims of the thesis' 5 seeds (README: "The sequential decision over seeds").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from modbench.analysis import metrics
from modbench.analysis.measures import arm_ttt
from modbench.analysis.results import TASK, ResultSet, ScenarioInfo
from modbench.analysis.sequential import sequential_decision

SEEDS_PER_INTERIM = 5  # the thesis' seed count: one interim
MAX_INTERIMS = 2  # so at most 10 seeds per arm before a pair is called equal


@dataclass(frozen=True)
class DecisionRow:
    """The sequential decision (``modbench.analysis.sequential``) of one pair of a scenario on
    epochs to the threshold, each run entered at its own horizon (cap) when it never got there."""

    scenario: str
    first: str
    second: str
    why: str  # "reference", "twin" or "declared": what puts the pair in the scenario's family
    status: str  # "decided" or "continue"
    verdict: str  # "faster" / "slower" (first against second) / "equal"; "" while it continues
    reason: str
    n_first: int
    n_second: int
    censored_first: int
    censored_second: int
    more_first: int  # seeds of first the next interim needs (0: decided, or waits for other arms)
    more_second: int


def decision_family(results: ResultSet, scenario: ScenarioInfo) -> list[tuple[str, str, str]]:
    """The pairs a scenario's sequential decision covers, as ``(first, second, why)``: each arm it
    judges against the reference and against its twin, and the declared pairs, among the arms with
    runs. The arms it judges: a thesis scenario's two transfer arms (its claims'), else every arm."""
    present = [a for a, _ in scenario.arms if results.arm(scenario.name, a) is not None]
    judged = present
    if scenario.thesis is not None:
        judged = [a for a in (scenario.thesis.from_reach, scenario.thesis.from_other) if a in present]
    family: list[tuple[str, str, str]] = []

    def add(first: str, second: str | None, why: str) -> None:
        if (
            second
            and second in present
            and first != second
            and not any({first, second} == {a, b} for a, b, _ in family)
        ):
            family.append((first, second, why))

    for arm in judged:
        add(arm, scenario.reference, "reference")
    for arm in judged:
        add(arm, scenario.twins.get(arm), "twin")
    for first, second in scenario.compare:
        if first in present:
            add(first, second, "declared")
    return family


def decision_rows(results: ResultSet, threshold: float = metrics.THRESHOLD) -> list[DecisionRow]:
    """Each scenario's family of pairs (``decision_family``) decided together by AdaStop over
    seeds, family-wise error 0.05, in interims of ``SEEDS_PER_INTERIM`` seeds (at most
    ``MAX_INTERIMS``), on each run's epochs to ``threshold`` (a censored run at its arm's cap)."""
    out = []
    for scenario in results.scenarios:
        family = decision_family(results, scenario)
        if not family:
            continue
        scores, censored = {}, {}
        for arm_name in dict.fromkeys(a for first, second, _ in family for a in (first, second)):
            arm = results.arm(scenario.name, arm_name)
            assert arm is not None
            ttt = arm_ttt(arm, TASK, arm.epochs, threshold, metrics.TTT_WINDOW)
            scores[arm_name] = np.minimum(ttt, float(arm.epochs[-1]))
            censored[arm_name] = int(metrics.censored_count(ttt))
        decided = sequential_decision(
            scores, [(a, b) for a, b, _ in family], SEEDS_PER_INTERIM, MAX_INTERIMS
        )  # fmt: skip
        for (first, second, why), c in zip(family, decided, strict=True):
            out.append(
                DecisionRow(
                    scenario.name, first, second, why, c.status, c.verdict, c.reason, len(scores[first]),
                    len(scores[second]), censored[first], censored[second], c.more_first, c.more_second,
                )
            )  # fmt: skip
    return out
