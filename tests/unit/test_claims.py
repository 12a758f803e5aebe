"""The thesis-claims table: its statuses from metric rows, its budget, seeds and citations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from modbench.analysis.claims import (
    AT_BUDGET,
    FEW_SEEDS,
    HELD,
    NOT_HELD,
    NOT_MEASURED,
    OVERLAP,
    thesis_claims,
)
from modbench.analysis.results import ArmCurves, ResultSet, ScenarioInfo
from modbench.analysis.rows import MetricRow
from modbench.experiments.scenarios import ThesisRole

ARMS = (("mddpg-from-reach", "mddpg"), ("ddpg_her-scratch", "ddpg_her"))
S2_ARMS = (("mddpg-from-reach", "mddpg"), ("mddpg-from-pnp", "mddpg"), ("ddpg_her-scratch", "ddpg_her"))
# which scenario stands for which of the thesis', and the arms its claims judge: data of the scenario
ROLES = {
    "thesis-s1": ThesisRole(1, "mddpg-from-reach", "mddpg-from-push"),
    "thesis-s2": ThesisRole(2, "mddpg-from-reach", "mddpg-from-pnp"),
}


def curves(scenario: str, arm: str, agent: str, final: list[float]) -> ArmCurves:
    n = len(final)
    success = np.array([[0.0, f] for f in final])
    return ArmCurves(
        scenario, arm, agent, "t", tuple(range(n)), np.array([0.0, 1.0]), np.array([0.0, 5000.0]),
        success, -50 + 50 * success, {}, np.ones(n), np.zeros(n, dtype=int), np.full(n, 2),
        np.zeros(n, dtype=bool),
    )  # fmt: skip


def result_set(finals: dict[str, list[float]], epochs: int = 50) -> ResultSet:
    scenarios = [ScenarioInfo(s, "", "t", ARMS, thesis=role) for s, role in ROLES.items()]
    arms = {(s.name, a): curves(s.name, a, agent, finals[a]) for s in scenarios for a, agent in ARMS}
    return ResultSet(Path("r"), "m", "", {"epochs": epochs}, (0, 1), scenarios, arms, [], [], [])


def reduction(scenario: str, value: float, note: str = "") -> MetricRow:
    return MetricRow(scenario, "mddpg-from-reach", "task", "ttt_reduction", value, value, value, 2, 2, note)


def asymptote(scenario: str, arm: str, value: float) -> MetricRow:
    return MetricRow(scenario, arm, "task", "asymptotic", value, value, value, 2, 2)


def claim(claims: list, word: str):
    return next(c for c in claims if word in c.claim)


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
    # the variance claim needs 5 seeds per arm (it did not before): 5 seeds here
    results = result_set({"mddpg-from-reach": [0.95] * 5, "ddpg_her-scratch": [0.2, 0.6, 0.4, 0.2, 0.6]})
    rows = [asymptote("thesis-s1", "mddpg-from-reach", 0.95), asymptote("thesis-s1", "ddpg_her-scratch", 0.4)]
    fully = claim(thesis_claims(results, rows), "fully learns")
    assert fully.status == HELD and "after 50 epochs" in fully.measured
    variance = claim(thesis_claims(results, rows), "variance")
    assert variance.status == HELD  # std 0.0 against 0.18 in both scenarios
    worse = result_set({"mddpg-from-reach": [0.1, 0.9, 0.5, 0.1, 0.9], "ddpg_her-scratch": [0.5] * 5})
    assert claim(thesis_claims(worse, rows), "variance").status == NOT_HELD


def test_variance_claim_needs_five_seeds():
    results = result_set({"mddpg-from-reach": [0.95, 0.95], "ddpg_her-scratch": [0.2, 0.6]})
    variance = claim(thesis_claims(results, []), "variance")
    assert variance.status == FEW_SEEDS == "not measured: needs >= 5 seeds"
    assert "0.000 vs 0.200 (n=2)" in variance.measured  # what was measured is still shown


def test_below_the_thesis_budget_nothing_is_decided():
    results = result_set({"mddpg-from-reach": [0.95] * 5, "ddpg_her-scratch": [0.2, 0.6, 0.4, 0.2, 0.6]}, 10)
    rows = [
        reduction("thesis-s1", 0.85), reduction("thesis-s2", 0.9),
        asymptote("thesis-s1", "mddpg-from-reach", 0.95), asymptote("thesis-s1", "ddpg_her-scratch", 0.4),
    ]  # fmt: skip
    claims = thesis_claims(results, rows)
    ordering = claim(claims, "slightly worse")  # its arms are not in these results: that is said first
    assert ordering.status == NOT_MEASURED and "not both in these results" in ordering.measured
    assert {c.status for c in claims if c is not ordering} == {AT_BUDGET}
    assert AT_BUDGET == "not measured at this budget"
    assert "85%" in claims[0].measured and "after 10 of the thesis' 50 epochs" in claims[0].measured


def ordering(reach: tuple[float, float, float], pnp: tuple[float, float, float], label: str):
    scenarios = [ScenarioInfo("thesis-s2", "", "t", S2_ARMS, thesis=ROLES["thesis-s2"])]
    arms = {("thesis-s2", a): curves("thesis-s2", a, agent, [0.5, 0.5]) for a, agent in S2_ARMS}
    results = ResultSet(Path("r"), "m", "", {"epochs": 50}, (0, 1), scenarios, arms, [], [], [])
    rows = [
        MetricRow("thesis-s2", arm, "task", "auc", *stats, 2, 2, "", label)
        for arm, stats in (("mddpg-from-reach", reach), ("mddpg-from-pnp", pnp))
    ]
    return claim(thesis_claims(results, rows), "slightly worse")


def test_scenario_2_ordering_is_decided_only_when_the_intervals_are_separated():
    held = ordering((0.30, 0.25, 0.35), (0.50, 0.45, 0.55), "range (n=2)")
    assert held.status == HELD and "[0.250, 0.350] (range (n=2))" in held.measured
    assert ordering((0.60, 0.55, 0.65), (0.50, 0.45, 0.52), "range (n=2)").status == NOT_HELD
    # Reach's mean is lower, but the intervals overlap: not decided
    overlap = ordering((0.40, 0.30, 0.50), (0.45, 0.35, 0.55), "range (n=2)")
    assert overlap.status == OVERLAP == "not decided: intervals overlap"
    nan = float("nan")
    single = ordering((0.40, nan, nan), (0.50, nan, nan), "1 seed: no interval")
    assert single.status == OVERLAP and "no interval" in single.measured


def test_claims_table_only_for_the_thesis_scenarios_and_cites_the_thesis():
    no_scenarios = ResultSet(Path("r"), "m", "", {}, (0,), [], {}, [], [], [])
    assert thesis_claims(no_scenarios, []) == []
    toy = [ScenarioInfo("toy-push", "", "modbench/ToyPush-v0", ARMS)]
    arms = {("toy-push", a): curves("toy-push", a, agent, [0.5, 0.5]) for a, agent in ARMS}
    toy_results = ResultSet(Path("r"), "m", "", {"epochs": 50}, (0, 1), toy, arms, [], [], [])
    assert thesis_claims(toy_results, []) == []
    # a scenario of any name that declares itself the thesis' Scenario 1 is judged as such
    mine = [ScenarioInfo("my-pnp", "", "t", ARMS, thesis=ROLES["thesis-s1"])]
    arms = {("my-pnp", a): curves("my-pnp", a, agent, [0.95, 0.95]) for a, agent in ARMS}
    named = ResultSet(Path("r"), "m", "", {"epochs": 50}, (0, 1), mine, arms, [], [], [])
    rows = [asymptote("my-pnp", "mddpg-from-reach", 0.95), asymptote("my-pnp", "ddpg_her-scratch", 0.4)]
    assert claim(thesis_claims(named, rows), "fully learns").status == HELD
    claims = thesis_claims(result_set({"mddpg-from-reach": [0.5, 0.5], "ddpg_her-scratch": [0.5, 0.5]}), [])
    assert len(claims) == 6
    for c in claims:
        assert c.source.startswith("Chen 2020, ") and "section 5" in c.source
        assert ".md" not in f"{c.claim} {c.measured} {c.source}"


@pytest.mark.parametrize(("status", "css"), [(HELD, "held"), (NOT_HELD, "not-held"), (OVERLAP, "undecided")])
def test_status_classes(status, css):
    from modbench.analysis.claims import Claim

    assert Claim("c", "m", status).css == css


SCENARIO_FILE = """[scenario.my-pnp]
target = "modbench/ToyPush-v0"
thesis = THESIS
[[scenario.my-pnp.arm]]
name = "from-reach"
agent = "mddpg"
[[scenario.my-pnp.arm]]
name = "from-push"
agent = "mddpg"
"""


def test_the_thesis_role_is_read_from_the_scenario_file_and_checked(tmp_path):
    from modbench.core.errors import ModbenchError
    from modbench.experiments.scenarios import load_scenarios

    path = tmp_path / "s.toml"
    path.write_text(
        SCENARIO_FILE.replace(
            "THESIS", '{ scenario = 1, from_reach = "from-reach", from_other = "from-push" }'
        )
    )
    assert load_scenarios(path)["my-pnp"].thesis == ThesisRole(1, "from-reach", "from-push")
    for bad, message in (
        ('{ scenario = 3, from_reach = "from-reach", from_other = "from-push" }', "Scenarios 1 and 2"),
        ('{ scenario = 1, from_reach = "nobody", from_other = "from-push" }', "'nobody' is not an arm"),
        ('{ scenario = 1, from_reach = "from-reach", from_other = "from-push", year = 2020 }', "year"),
        ('"Scenario 1"', "must be a table"),
    ):
        path.write_text(SCENARIO_FILE.replace("THESIS", bad))
        with pytest.raises(ModbenchError, match=message):
            load_scenarios(path)


def test_the_shipped_thesis_scenarios_declare_their_roles_and_the_manifest_records_them():
    from modbench.experiments.matrix import scenario_matrix
    from modbench.experiments.scenarios import load_scenarios

    shipped = load_scenarios()
    assert (
        shipped["thesis-s1"].thesis == ROLES["thesis-s1"]
        and shipped["thesis-s2"].thesis == ROLES["thesis-s2"]
    )
    assert shipped["toy-push"].thesis is None
    manifest = scenario_matrix("thesis-s2", [0], {"epochs": 1}).manifest()
    assert manifest["scenarios"][0]["thesis"] == {"scenario": 2, "from_reach": "mddpg-from-reach",
                                                  "from_other": "mddpg-from-pnp"}  # fmt: skip
