"""The thesis-claims table: held / not held / not yet measured, from metric rows."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from modbench.analysis import ArmCurves, MetricRow, ResultSet, ScenarioInfo
from modbench.claims import HELD, NOT_HELD, NOT_MEASURED, thesis_claims

ARMS = (("mddpg-from-reach", "mddpg"), ("ddpg_her-scratch", "ddpg_her"))


def curves(scenario: str, arm: str, agent: str, final: list[float]) -> ArmCurves:
    success = np.array([[0.0, f] for f in final])
    return ArmCurves(
        scenario, arm, agent, "t", tuple(range(len(final))), np.array([0.0, 1.0]), np.array([0.0, 5000.0]),
        success, -50 + 50 * success, {}, np.ones(len(final)), np.zeros(len(final), dtype=int),
    )  # fmt: skip


def result_set(finals: dict[str, list[float]]) -> ResultSet:
    scenarios = [ScenarioInfo(s, "", "t", ARMS) for s in ("thesis-s1", "thesis-s2")]
    arms = {(s.name, a): curves(s.name, a, agent, finals[a]) for s in scenarios for a, agent in ARMS}
    return ResultSet(Path("r"), "m", "", {"epochs": 50}, (0, 1), scenarios, arms, [], [], [])


def reduction(scenario: str, value: float, note: str = "") -> MetricRow:
    return MetricRow(scenario, "mddpg-from-reach", "task", "ttt_reduction", value, value, value, 2, 2, note)


def asymptote(scenario: str, arm: str, value: float) -> MetricRow:
    return MetricRow(scenario, arm, "task", "asymptotic", value, value, value, 2, 2)


def test_reduction_claims_follow_the_thresholds_and_bounds():
    results = result_set({"mddpg-from-reach": [1.0, 0.9], "ddpg_her-scratch": [0.2, 0.6]})
    rows = [reduction("thesis-s1", 0.85), reduction("thesis-s2", 0.6, "a lower bound: ...")]
    claims = thesis_claims(results, rows)
    assert claims[0].status == HELD and "85%" in claims[0].measured  # S1 > 80%
    # S2: a lower bound of 60% says nothing about "over 70%": neither held nor refuted
    assert claims[1].status == NOT_MEASURED and "≥ 60%" in claims[1].measured
    rows = [reduction("thesis-s1", 0.5), reduction("thesis-s2", 0.75)]
    claims = thesis_claims(results, rows)
    assert [c.status for c in claims[:3]] == [NOT_HELD, HELD, NOT_HELD]  # the mean 62.5% < 75%


def test_undefined_reduction_is_not_yet_measured():
    results = result_set({"mddpg-from-reach": [0.1, 0.1], "ddpg_her-scratch": [0.0, 0.1]})
    claims = thesis_claims(results, [reduction("thesis-s1", float("nan"), "undefined: ...")])
    assert claims[0].status == NOT_MEASURED and "undefined" in claims[0].measured


def test_fully_learned_and_variance_claims():
    results = result_set({"mddpg-from-reach": [0.95, 0.95], "ddpg_her-scratch": [0.2, 0.6]})
    rows = [asymptote("thesis-s1", "mddpg-from-reach", 0.95), asymptote("thesis-s1", "ddpg_her-scratch", 0.4)]
    fully = next(c for c in thesis_claims(results, rows) if "fully learns" in c.claim)
    assert fully.status == HELD and "after 50 epochs" in fully.measured
    variance = next(c for c in thesis_claims(results, rows) if "variance" in c.claim)
    assert variance.status == HELD  # std 0.0 against 0.2 in both scenarios
    no_scenarios = ResultSet(Path("r"), "m", "", {}, (0,), [], {}, [], [], [])
    assert {c.status for c in thesis_claims(no_scenarios, [])} == {NOT_MEASURED}
    worse = result_set({"mddpg-from-reach": [0.1, 0.9], "ddpg_her-scratch": [0.5, 0.5]})
    assert next(c for c in thesis_claims(worse, rows) if "variance" in c.claim).status == NOT_HELD
