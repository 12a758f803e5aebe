"""The claims of Chen's thesis (2020, chapter 5), checked against the measured metrics.

Each claim cites where the thesis makes it and is marked with one status:

- ``held`` / ``not held``: decided by the measured metrics, with at least ``MIN_SEEDS_FOR_CI`` (5,
  the thesis' count) seeds on each side;
- ``indicative (n=k)``: the same reading with fewer seeds (k: the fewest of any arm it reads);
- ``not yet measured``: the scenario or its arms are not in these results, the metric is undefined
  here (nobody reached 60% success), a censoring bound points the wrong way, or "both scenarios"
  without both of them at one protocol;
- ``not measured: runs stopped at the threshold``: an asymptote or variance claim on arms whose runs
  did not all go, without the stop rule, to one common horizon (the stop rule fires on a high
  evaluation, so a stopped run's end says nothing about its asymptote);
- ``not decided: intervals overlap``: the Scenario 2 ordering claim, when the two arms' intervals
  (``modbench.analysis.stats``) overlap or are missing (1 seed);
- ``not measured: needs >= 5 seeds``: the variance claim, which a spread over 2-4 seeds cannot
  support.

The thesis states no epoch budget (section 5.1 gives the epoch, the test episodes and the 5 seeds),
so no claim cites one; each says the horizon its arms were measured at. A bound on a reduction that
comes from runs that never reached 60% (counted at their cap) is a censoring bound, not a
confidence bound.

Which scenario of the results stands for which of the thesis', and which of its arms the claims
judge, is data: the scenario's ``thesis`` table (``modbench.experiments.scenarios``). ``thesis_claims``
returns no claim at all when the results hold neither thesis scenario.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from modbench.analysis.measures import own_auc
from modbench.analysis.metric_table import MetricRow, find_row
from modbench.analysis.results import TASK, ArmCurves, ResultSet, ScenarioInfo
from modbench.analysis.stats import MIN_SEEDS_FOR_CI, interval_label, seed_interval

HELD, NOT_HELD, NOT_MEASURED = "held", "not held", "not yet measured"
STOPPED = "not measured: runs stopped at the threshold"
OVERLAP = "not decided: intervals overlap"
FEW_SEEDS = f"not measured: needs >= {MIN_SEEDS_FOR_CI} seeds"
FULLY_LEARNED, STAYED_BELOW = 0.9, 0.7
SCENARIOS_SOURCE = "Chen 2020, section 5.2"  # the transfer scenarios and their results
HEADLINE_SOURCE = "Chen 2020, abstract and section 5.2"  # the 75% average reduction


def indicative(n: int) -> str:
    """The status of a claim read at ``n`` < 5 seeds."""
    return f"indicative (n={n})"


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


def _seeds_status(status: str, fewest: int) -> str:
    """``status`` when the fewest seeds of any arm read is at least 5, else ``indicative (n=k)``."""
    return status if fewest >= MIN_SEEDS_FOR_CI else indicative(fewest)


def _horizon_problem(arms: list[ArmCurves]) -> str | None:
    """Why the asymptotes of ``arms`` cannot be compared (None: they can): a run the stop rule
    ended, or runs that went to different horizons."""
    stopped = [f"{a.arm} ({int(a.stopped.sum())} of {len(a.seeds)})" for a in arms if a.stopped.any()]
    if stopped:
        return f"stopped at the threshold: {', '.join(stopped)}"
    horizons = sorted({float(a.epochs[int(n) - 1]) for a in arms for n in a.evaluated})
    if len(horizons) > 1:
        return f"runs went to different horizons ({', '.join(f'{h:g}' for h in horizons)} epochs)"
    return None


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


LOWER_BOUND, UPPER_BOUND = "(at least this)", "(at most this)"  # in ttt_reduction notes (rows)


def _protocol(results: ResultSet, scenario: str, arms: list[str]) -> set[str]:
    """The budgets (without their epochs: arms may have caps of their own) ``arms`` ran at."""
    return {
        repr(sorted((k, v) for k, v in run.config["budget"].items() if k != "epochs"))
        for run in results.runs
        if run.scenario == scenario and run.arm in arms
    }


def _reduction_claim(
    results: ResultSet, rows: list[MetricRow], numbers: list[int], at_least: float, text: str, source: str
) -> Claim:
    infos = [info for n in numbers if (info := _thesis_scenario(results, n)) is not None]
    if len(numbers) > 1:  # "both scenarios": both in these results, at one protocol
        if len(infos) < len(numbers):
            here = ", ".join(i.name for i in infos) or "neither"
            wanted = f"needs thesis Scenarios 1 and 2 in these results (here: {here})"
            return Claim(text, wanted, NOT_MEASURED, source)
        protocols = set().union(*(_protocol(results, i.name, _transfer_arms(results, i)) for i in infos))
        if len(protocols) > 1:
            return Claim(text, "the two scenarios ran at different protocols", NOT_MEASURED, source)
    found = [
        (info, arm, find_row(rows, info.name, arm, TASK, "ttt_reduction"))
        for info in infos
        for arm in _transfer_arms(results, info)
    ]
    if not found:
        wanted = " and ".join(f"thesis Scenario {n}" for n in numbers)
        if infos:
            arms = ", ".join(a for i in infos if i.thesis for a in (i.thesis.from_reach, i.thesis.from_other))
            return Claim(
                text, f"{wanted}: its transfer arms ({arms}) have no runs here", NOT_MEASURED, source
            )
        return Claim(text, f"{wanted} not in these results", NOT_MEASURED, source)
    parts, values, undefined, bounds, fewest = [], [], False, [], math.inf
    for info, arm, row in found:
        s = info.name
        if row is None:  # no reduction to compute: the reference arm has no runs in these results
            undefined = True
            parts.append(
                f"{s} {arm}: no reduction yet ({info.reference or 'its reference arm'} has no runs here)"
            )
            continue
        if not np.isfinite(row.value):
            undefined = True
            parts.append(f"{s} {arm}: undefined (60% not reached within the caps)")
            continue
        kind = "≥ " if LOWER_BOUND in row.note else "≤ " if UPPER_BOUND in row.note else ""
        bounds.append(kind)
        values.append(row.value)
        fewest = min(fewest, row.n_runs, row.n_reference)
        censoring = " (a censoring bound)" if kind else ""
        parts.append(f"{s} {arm}: {kind}{row.value:.0%}{censoring}, n={row.n_runs} vs {row.n_reference}")
    measured = "; ".join(parts)
    if undefined:
        return Claim(text, measured, NOT_MEASURED, source)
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
        return Claim(text, measured + "; the censoring bounds cannot decide it", NOT_MEASURED, source)
    return Claim(text, measured, _seeds_status(status, int(fewest)), source)


def _fully_learned(results: ResultSet, rows: list[MetricRow]) -> Claim:
    text = (
        f"Scenario 1: M-DDPG fully learns Pick-and-Place (asymptotic success ≥ {FULLY_LEARNED:.0%}) "
        f"while DDPG+HER stays below {STAYED_BELOW:.0%}"
    )
    info = _thesis_scenario(results, 1)
    arms = _transfer_arms(results, info) if info else []
    reference = results.arm(info.name, info.reference) if info and info.reference else None
    if info is None or not arms or reference is None:
        return Claim(
            text, "thesis Scenario 1 with M-DDPG and DDPG+HER arms not in these results", NOT_MEASURED
        )
    curves = [c for a in arms if (c := results.arm(info.name, a)) is not None]
    problem = _horizon_problem([*curves, reference])
    if problem is not None:
        return Claim(text, problem, STOPPED)
    values = {c.arm: float(c.own_last(TASK).mean()) for c in curves}
    scratch = float(reference.own_last(TASK).mean())
    horizon = float(reference.epochs[int(reference.evaluated[0]) - 1])
    measured = ", ".join(f"{a} {v:.2f}" for a, v in values.items()) + f"; DDPG+HER {scratch:.2f}"
    measured += f" (own last evaluations at epoch {horizon:g})"
    held = all(v >= FULLY_LEARNED for v in values.values()) and scratch < STAYED_BELOW
    fewest = min(len(c.seeds) for c in [*curves, reference])
    return Claim(text, measured, _seeds_status(HELD if held else NOT_HELD, fewest))


def _with_interval(stats: tuple[float, float, float], label: str) -> str:
    value, low, high = stats
    if not (math.isfinite(low) and math.isfinite(high)):
        return f"{value:.3f} ({label})"
    return f"{value:.3f} [{low:.3f}, {high:.3f}] ({label})"


def _reach_worse_in_s2(results: ResultSet, rows: list[MetricRow]) -> Claim:
    text = (
        "Scenario 2: transfer from Reach is slightly worse than from Pick-and-Place "
        "(area under the success curve)"
    )
    info = _thesis_scenario(results, 2)
    if info is None or info.thesis is None:
        return Claim(text, "thesis Scenario 2 not in these results", NOT_MEASURED)
    role = info.thesis
    reach, pnp = results.arm(info.name, role.from_reach), results.arm(info.name, role.from_other)
    if reach is None or pnp is None:
        return Claim(
            text,
            f"{info.name} arms {role.from_reach} and {role.from_other} not both in these results",
            NOT_MEASURED,
        )
    points = min(reach.own_points(), pnp.own_points())  # the epochs every run of both evaluated
    reach_auc = seed_interval(own_auc(reach, TASK, points))
    pnp_auc = seed_interval(own_auc(pnp, TASK, points))
    measured = (
        f"from Reach {_with_interval(reach_auc, interval_label(len(reach.seeds)))}, "
        f"from PnP {_with_interval(pnp_auc, interval_label(len(pnp.seeds)))}, "
        f"over epochs 0-{reach.epochs[points - 1]:g}"
    )
    bounds = (*reach_auc[1:], *pnp_auc[1:])
    if not all(math.isfinite(b) for b in bounds):
        return Claim(text, measured + " (1 seed: no interval to separate)", OVERLAP)
    fewest = min(len(reach.seeds), len(pnp.seeds))
    if reach_auc[2] < pnp_auc[1]:
        return Claim(text, measured, _seeds_status(HELD, fewest))
    if reach_auc[1] > pnp_auc[2]:
        return Claim(text, measured, _seeds_status(NOT_HELD, fewest))
    return Claim(text, measured, OVERLAP)


def _lower_variance(results: ResultSet) -> Claim:
    text = "M-DDPG has lower variance across seeds than DDPG+HER (std of the final task success)"
    pairs, problems = [], []
    for info in filter(None, (_thesis_scenario(results, 1), _thesis_scenario(results, 2))):
        s = info.name
        scratch = results.arm(s, info.reference) if info.reference else None
        if scratch is None or len(scratch.seeds) < 2:
            continue
        for arm in _transfer_arms(results, info):
            curves = results.arm(s, arm)
            if curves is None or len(curves.seeds) < 2:
                continue
            problem = _horizon_problem([curves, scratch])
            if problem is not None:
                problems.append(f"{s}: {problem}")
                continue
            pairs.append(
                (s, arm, curves.own_last(TASK).std(), scratch.own_last(TASK).std(),
                 min(len(curves.seeds), len(scratch.seeds)))
            )  # fmt: skip
    if problems and not pairs:
        return Claim(text, "; ".join(problems), STOPPED)
    if not pairs:
        return Claim(text, "needs both arms with at least 2 seeds in a thesis scenario", NOT_MEASURED)
    measured = "; ".join(f"{s} {arm}: {a:.3f} vs {b:.3f} (n={n})" for s, arm, a, b, n in pairs)
    if problems:
        measured += "; " + "; ".join(problems)
    if any(n < MIN_SEEDS_FOR_CI for *_, n in pairs):
        return Claim(text, measured, FEW_SEEDS)
    if all(a == 0 and b == 0 for _, _, a, b, _ in pairs):
        return Claim(text, measured + " (no spread on either side)", NOT_MEASURED)
    return Claim(text, measured, HELD if all(a < b for _, _, a, b, _ in pairs) else NOT_HELD)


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
