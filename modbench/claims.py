"""The thesis' claims (DESIGN.md, "Thesis results to reproduce"), checked against measured metrics.

Each claim is marked ``held``, ``not held`` or ``not yet measured`` (with the reason: the scenario
is not in the results, or the metric is undefined at this budget, e.g. nobody reached 60%).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from modbench.analysis import TASK, MetricRow, ResultSet, find_row

HELD, NOT_HELD, NOT_MEASURED = "held", "not held", "not yet measured"
SCENARIO_1, SCENARIO_2 = "thesis-s1", "thesis-s2"
FULLY_LEARNED, STAYED_BELOW = 0.9, 0.7


@dataclass(frozen=True)
class Claim:
    claim: str
    measured: str
    status: str


def _transfer_arms(results: ResultSet, scenario: str) -> list[str]:
    info = next((s for s in results.scenarios if s.name == scenario), None)
    if info is None:
        return []
    return [arm for arm, agent in info.arms if agent == "mddpg" and results.arm(scenario, arm) is not None]


def _reduction_claim(
    results: ResultSet, rows: list[MetricRow], scenarios: list[str], at_least: float, text: str
) -> Claim:
    found = [
        (s, arm, find_row(rows, s, arm, TASK, "ttt_reduction"))
        for s in scenarios
        for arm in _transfer_arms(results, s)
    ]
    if not found:
        return Claim(text, f"{' and '.join(scenarios)} not in these results", NOT_MEASURED)
    parts, values, undefined, bounds = [], [], False, []
    for s, arm, row in found:
        if row is None or not np.isfinite(row.value):
            undefined = True
            parts.append(f"{s} {arm}: undefined (60% not reached within the budget)")
            continue
        kind = "≥ " if "lower bound" in row.note else "≤ " if "upper bound" in row.note else ""
        bounds.append(kind)
        values.append(row.value)
        parts.append(f"{s} {arm}: {kind}{row.value:.0%}")
    measured = "; ".join(parts)
    if undefined:
        return Claim(text, measured, NOT_MEASURED)
    mean = float(np.mean(values))
    if len(values) > 1:
        measured += f"; mean {mean:.0%}"
    if all(b == "" for b in bounds):
        status = HELD if mean > at_least else NOT_HELD
    elif mean > at_least and all(b in ("", "≥ ") for b in bounds):
        status = HELD
    elif mean <= at_least and all(b in ("", "≤ ") for b in bounds):
        status = NOT_HELD
    else:
        status = NOT_MEASURED
    return Claim(text, measured, status)


def _fully_learned(results: ResultSet, rows: list[MetricRow]) -> Claim:
    text = (
        f"Scenario 1: M-DDPG fully learns Pick-and-Place (asymptotic success ≥ {FULLY_LEARNED:.0%}) "
        f"while DDPG+HER stays below {STAYED_BELOW:.0%}"
    )
    info = next((s for s in results.scenarios if s.name == SCENARIO_1), None)
    arms = _transfer_arms(results, SCENARIO_1)
    scratch = (
        find_row(rows, SCENARIO_1, info.reference, TASK, "asymptotic") if info and info.reference else None
    )
    if not arms or scratch is None:
        return Claim(text, f"{SCENARIO_1} with M-DDPG and DDPG+HER arms not in these results", NOT_MEASURED)
    mddpg = [find_row(rows, SCENARIO_1, a, TASK, "asymptotic") for a in arms]
    values = {a: r.value for a, r in zip(arms, mddpg, strict=True) if r is not None}
    epochs = results.budget.get("epochs", "?")
    measured = (
        ", ".join(f"{a} {v:.2f}" for a, v in values.items())
        + f"; DDPG+HER {scratch.value:.2f} (after {epochs} epochs)"
    )
    held = all(v >= FULLY_LEARNED for v in values.values()) and scratch.value < STAYED_BELOW
    return Claim(text, measured, HELD if held else NOT_HELD)


def _with_ci(row: MetricRow) -> str:
    return f"{row.value:.3f} [{row.low:.3f}, {row.high:.3f}]"


def _reach_worse_in_s2(results: ResultSet, rows: list[MetricRow]) -> Claim:
    text = (
        "Scenario 2: transfer from Reach is slightly worse than from Pick-and-Place "
        "(area under the success curve)"
    )
    reach = find_row(rows, SCENARIO_2, "mddpg-from-reach", TASK, "auc")
    pnp = find_row(rows, SCENARIO_2, "mddpg-from-pnp", TASK, "auc")
    if reach is None or pnp is None:
        return Claim(
            text,
            f"{SCENARIO_2} arms mddpg-from-reach and mddpg-from-pnp not both in these results",
            NOT_MEASURED,
        )
    measured = f"from Reach {_with_ci(reach)}, from PnP {_with_ci(pnp)}"
    if reach.value == pnp.value:
        return Claim(text, measured + " (equal: no difference to judge)", NOT_MEASURED)
    return Claim(text, measured, HELD if reach.value < pnp.value else NOT_HELD)


def _lower_variance(results: ResultSet) -> Claim:
    text = "M-DDPG has lower variance across seeds than DDPG+HER (std of the final task success)"
    pairs = []
    for s in (SCENARIO_1, SCENARIO_2):
        info = next((x for x in results.scenarios if x.name == s), None)
        scratch = results.arm(s, info.reference) if info and info.reference else None
        if scratch is None or len(scratch.seeds) < 2:
            continue
        for arm in _transfer_arms(results, s):
            curves = results.arm(s, arm)
            if curves is not None and len(curves.seeds) >= 2:
                pairs.append(
                    (s, arm, float(curves.success[:, -1].std()), float(scratch.success[:, -1].std()))
                )
    if not pairs:
        return Claim(text, "needs both arms with at least 2 seeds in thesis-s1 or thesis-s2", NOT_MEASURED)
    measured = "; ".join(f"{s} {arm}: {a:.3f} vs {b:.3f}" for s, arm, a, b in pairs)
    if all(a == 0 and b == 0 for _, _, a, b in pairs):
        return Claim(text, measured + " (no spread on either side)", NOT_MEASURED)
    return Claim(text, measured, HELD if all(a < b for _, _, a, b in pairs) else NOT_HELD)


def thesis_claims(results: ResultSet, rows: list[MetricRow]) -> list[Claim]:
    checks: list[Callable[[], Claim]] = [
        lambda: _reduction_claim(results, rows, [SCENARIO_1], 0.8,
                                 "Scenario 1 (target Pick-and-Place): transfer cuts the epochs to 60% "
                                 "success by over 80%"),
        lambda: _reduction_claim(results, rows, [SCENARIO_2], 0.7,
                                 "Scenario 2 (target Push): transfer cuts the epochs to 60% success "
                                 "by over 70%"),
        lambda: _reduction_claim(results, rows, [SCENARIO_1, SCENARIO_2], 0.75,
                                 "Both scenarios: 75% fewer epochs to 60% success on average"),
        lambda: _fully_learned(results, rows),
        lambda: _reach_worse_in_s2(results, rows),
        lambda: _lower_variance(results),
    ]  # fmt: skip
    return [check() for check in checks]
