"""The claims of Chen's thesis (2020, chapter 5), checked against the measured metrics.

Each claim cites where the thesis makes it and is marked with one status:

- ``held`` / ``not held``: decided by the measured metrics;
- ``not yet measured``: the scenario or its arms are not in these results, or the metric is
  undefined here (e.g. nobody reached 60% success);
- ``not measured at this budget``: the results ran fewer epochs than the thesis' 50, so a claim
  about what happens within 50 epochs cannot be judged (what was measured is still shown);
- ``not decided: intervals overlap``: the Scenario 2 ordering claim, when the two arms'
  intervals (``modbench.analysis.stats``) overlap or are missing (1 seed);
- ``not measured: needs >= 5 seeds``: the variance claim, which a spread over 2-4 seeds cannot
  support.

Which scenario of the results stands for which of the thesis', and which of its arms the claims
judge, is data: the scenario's ``thesis`` table (``modbench.experiments.scenarios``). ``thesis_claims``
returns no claim at all when the results hold neither thesis scenario.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from modbench.analysis.results import TASK, ResultSet, ScenarioInfo
from modbench.analysis.rows import MetricRow, find_row
from modbench.analysis.stats import MIN_SEEDS_FOR_CI

HELD, NOT_HELD, NOT_MEASURED = "held", "not held", "not yet measured"
AT_BUDGET = "not measured at this budget"
OVERLAP = "not decided: intervals overlap"
FEW_SEEDS = f"not measured: needs >= {MIN_SEEDS_FOR_CI} seeds"
THESIS_EPOCHS = 50  # the thesis trained every arm for up to 50 epochs
FULLY_LEARNED, STAYED_BELOW = 0.9, 0.7
SCENARIOS_SOURCE = "Chen 2020, section 5.2"  # the transfer scenarios and their results
HEADLINE_SOURCE = "Chen 2020, abstract and section 5.2"  # the 75% average reduction


@dataclass(frozen=True)
class Claim:
    claim: str
    measured: str
    status: str
    source: str = SCENARIOS_SOURCE

    @property
    def css(self) -> str:
        """The report's class for the status: ``held``, ``not-held`` or ``undecided``."""
        return {HELD: "held", NOT_HELD: "not-held"}.get(self.status, "undecided")


def _judged(
    results: ResultSet, text: str, measured: str, status: str, source: str = SCENARIOS_SOURCE
) -> Claim:
    """A claim whose scenario is in the results, with the budget it was measured at: ``not
    measured at this budget`` below the thesis' 50 epochs."""
    epochs = results.budget.get("epochs")
    if isinstance(epochs, int) and epochs >= THESIS_EPOCHS:
        return Claim(text, f"{measured} (after {epochs} epochs)", status, source)
    shown = "an unknown number" if epochs is None else epochs
    return Claim(text, f"{measured} (after {shown} of the thesis' {THESIS_EPOCHS} epochs)", AT_BUDGET, source)


def _thesis_scenario(results: ResultSet, number: int) -> ScenarioInfo | None:
    """The scenario of the results that stands for the thesis' Scenario ``number`` (1 or 2)."""
    return next((s for s in results.scenarios if s.thesis is not None and s.thesis.scenario == number), None)


def _transfer_arms(results: ResultSet, info: ScenarioInfo) -> list[str]:
    """The thesis' transfer arms of ``info`` (from Reach, from the other task) that have results:
    M-DDPG in the thesis' own decomposition. The scenario's other arms (from scratch, frozen,
    other decompositions) are in the metric tables, not in the claims."""
    assert info.thesis is not None
    arms = (info.thesis.from_reach, info.thesis.from_other)
    return [arm for arm in arms if results.arm(info.name, arm) is not None]


def _reduction_claim(
    results: ResultSet, rows: list[MetricRow], numbers: list[int], at_least: float, text: str, source: str
) -> Claim:
    infos = [info for n in numbers if (info := _thesis_scenario(results, n)) is not None]
    found = [
        (info.name, arm, find_row(rows, info.name, arm, TASK, "ttt_reduction"))
        for info in infos
        for arm in _transfer_arms(results, info)
    ]
    if not found:
        wanted = " and ".join(f"thesis Scenario {n}" for n in numbers)
        return Claim(text, f"{wanted} not in these results", NOT_MEASURED, source)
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
        return _judged(results, text, measured, NOT_MEASURED, source)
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
    return _judged(results, text, measured, status, source)


def _fully_learned(results: ResultSet, rows: list[MetricRow]) -> Claim:
    text = (
        f"Scenario 1: M-DDPG fully learns Pick-and-Place (asymptotic success ≥ {FULLY_LEARNED:.0%}) "
        f"while DDPG+HER stays below {STAYED_BELOW:.0%}"
    )
    info = _thesis_scenario(results, 1)
    arms = _transfer_arms(results, info) if info else []
    scratch = (
        find_row(rows, info.name, info.reference, TASK, "asymptotic") if info and info.reference else None
    )
    if info is None or not arms or scratch is None:
        return Claim(
            text, "thesis Scenario 1 with M-DDPG and DDPG+HER arms not in these results", NOT_MEASURED
        )
    mddpg = [find_row(rows, info.name, a, TASK, "asymptotic") for a in arms]
    values = {a: r.value for a, r in zip(arms, mddpg, strict=True) if r is not None}
    measured = ", ".join(f"{a} {v:.2f}" for a, v in values.items()) + f"; DDPG+HER {scratch.value:.2f}"
    held = all(v >= FULLY_LEARNED for v in values.values()) and scratch.value < STAYED_BELOW
    return _judged(results, text, measured, HELD if held else NOT_HELD)


def _with_interval(row: MetricRow) -> str:
    if not (math.isfinite(row.low) and math.isfinite(row.high)):
        return f"{row.value:.3f} ({row.interval_label or 'no interval'})"
    return f"{row.value:.3f} [{row.low:.3f}, {row.high:.3f}] ({row.interval_label})"


def _reach_worse_in_s2(results: ResultSet, rows: list[MetricRow]) -> Claim:
    text = (
        "Scenario 2: transfer from Reach is slightly worse than from Pick-and-Place "
        "(area under the success curve)"
    )
    info = _thesis_scenario(results, 2)
    if info is None or info.thesis is None:
        return Claim(text, "thesis Scenario 2 not in these results", NOT_MEASURED)
    role = info.thesis
    reach = find_row(rows, info.name, role.from_reach, TASK, "auc")
    pnp = find_row(rows, info.name, role.from_other, TASK, "auc")
    if reach is None or pnp is None:
        return Claim(
            text,
            f"{info.name} arms {role.from_reach} and {role.from_other} not both in these results",
            NOT_MEASURED,
        )
    measured = f"from Reach {_with_interval(reach)}, from PnP {_with_interval(pnp)}"
    bounds = (reach.low, reach.high, pnp.low, pnp.high)
    if not all(math.isfinite(b) for b in bounds):
        return _judged(results, text, measured + " (1 seed: no interval to separate)", OVERLAP)
    if reach.high < pnp.low:
        return _judged(results, text, measured, HELD)
    if reach.low > pnp.high:
        return _judged(results, text, measured, NOT_HELD)
    return _judged(results, text, measured, OVERLAP)


def _lower_variance(results: ResultSet) -> Claim:
    text = "M-DDPG has lower variance across seeds than DDPG+HER (std of the final task success)"
    pairs = []
    for info in filter(None, (_thesis_scenario(results, 1), _thesis_scenario(results, 2))):
        s = info.name
        scratch = results.arm(s, info.reference) if info.reference else None
        if scratch is None or len(scratch.seeds) < 2:
            continue
        for arm in _transfer_arms(results, info):
            curves = results.arm(s, arm)
            if curves is not None and len(curves.seeds) >= 2:
                pairs.append(
                    (s, arm, curves.success[:, -1].std(), scratch.success[:, -1].std(),
                     min(len(curves.seeds), len(scratch.seeds)))
                )  # fmt: skip
    if not pairs:
        return Claim(text, "needs both arms with at least 2 seeds in a thesis scenario", NOT_MEASURED)
    measured = "; ".join(f"{s} {arm}: {a:.3f} vs {b:.3f} (n={n})" for s, arm, a, b, n in pairs)
    if any(n < MIN_SEEDS_FOR_CI for *_, n in pairs):
        return _judged(results, text, measured, FEW_SEEDS)
    if all(a == 0 and b == 0 for _, _, a, b, _ in pairs):
        return _judged(results, text, measured + " (no spread on either side)", NOT_MEASURED)
    return _judged(results, text, measured, HELD if all(a < b for _, _, a, b, _ in pairs) else NOT_HELD)


def thesis_claims(results: ResultSet, rows: list[MetricRow]) -> list[Claim]:
    """The thesis' claims, each with its status; none when neither thesis scenario is in the results."""
    if not any(s.thesis is not None for s in results.scenarios):
        return []
    checks: list[Callable[[], Claim]] = [
        lambda: _reduction_claim(results, rows, [1], 0.8,
                                 "Scenario 1 (target Pick-and-Place): transfer cuts the epochs to 60% "
                                 "success by over 80%", SCENARIOS_SOURCE),
        lambda: _reduction_claim(results, rows, [2], 0.7,
                                 "Scenario 2 (target Push): transfer cuts the epochs to 60% success "
                                 "by over 70%", SCENARIOS_SOURCE),
        lambda: _reduction_claim(results, rows, [1, 2], 0.75,
                                 "Both scenarios: 75% fewer epochs to 60% success on average",
                                 HEADLINE_SOURCE),
        lambda: _fully_learned(results, rows),
        lambda: _reach_worse_in_s2(results, rows),
        lambda: _lower_variance(results),
    ]  # fmt: skip
    return [check() for check in checks]
