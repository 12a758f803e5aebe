"""The thesis-claims table: its statuses from metric rows, its budget, seeds and citations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from modbench.analysis.claims import (
    FEW_SEEDS,
    HELD,
    NOT_HELD,
    NOT_MEASURED,
    OVERLAP,
    STOPPED,
    indicative,
    thesis_claims,
)
from modbench.analysis.metric_table import MetricRow
from modbench.analysis.results import ArmCurves, ResultSet, ScenarioInfo
from modbench.core.budget import Budget
from modbench.experiments.scenarios import ThesisRole
from modbench.experiments.store import RunRecord

ARMS = (("mddpg-from-reach", "mddpg"), ("ddpg_her-scratch", "ddpg_her"))
S2_ARMS = (("mddpg-from-reach", "mddpg"), ("mddpg-from-pnp", "mddpg"), ("ddpg_her-scratch", "ddpg_her"))
# which scenario stands for which of the thesis', and the arms its claims judge: data of the scenario
ROLES = {
    "thesis-s1": ThesisRole(1, "mddpg-from-reach", "mddpg-from-push"),
    "thesis-s2": ThesisRole(2, "mddpg-from-reach", "mddpg-from-pnp"),
}
BUDGET = {"epochs": 4, "cycles": 50, "test_episodes": 100}


def curves(
    scenario: str, arm: str, agent: str, final: list[float], stopped: list[bool] | None = None
) -> ArmCurves:
    """Runs of 5 evaluations (epochs 0-4) ending at ``final``: 0, then ``final`` four times; a
    stopped run has only its first 2 evaluations of its own (0 and ``final``)."""
    n = len(final)
    success = np.array([[0.0, f, f, f, f] for f in final])
    stops = np.array(stopped or [False] * n)
    return ArmCurves(
        scenario=scenario, arm=arm, agent=agent, task="t", seeds=tuple(range(n)),
        epochs=np.arange(5.0), env_steps=5000.0 * np.arange(5), success=success, returns=-50 + 50 * success,
        modules={}, wall_s=np.ones(n), wall=np.ones((n, 5)), pretraining_steps=np.zeros(n, dtype=int),
        evaluated=np.where(stops, 2, 5), stopped=stops,
        budget=Budget(epochs=4, stop_at_success=0.6, stop_window=3) if stops.any() else Budget(epochs=4),
    )  # fmt: skip


def configs(scenarios: list[ScenarioInfo], budget: dict = BUDGET) -> list[RunRecord]:
    """A finished run of each arm, as far as the claims read it: its scenario, arm and budget."""
    return [
        RunRecord(Path(f"r/{s.name}.{a}"), {"scenario": s.name, "arm": a, "budget": dict(budget)},
                  Budget.from_record(budget), [], {}, {})
        for s in scenarios for a, _ in s.arms
    ]  # fmt: skip


def result_set(finals: dict[str, list[float]], stopped: dict[str, list[bool]] | None = None) -> ResultSet:
    scenarios = [ScenarioInfo(s, "", "t", ARMS, thesis=role) for s, role in ROLES.items()]
    arms = {
        (s.name, a): curves(s.name, a, agent, finals[a], (stopped or {}).get(a))
        for s in scenarios
        for a, agent in ARMS
    }
    return ResultSet(Path("r"), "m", "", BUDGET, (0, 1), scenarios, arms, [], configs(scenarios), [])


def reduction(scenario: str, value: float, note: str = "", n: int = 5) -> MetricRow:
    return MetricRow(scenario, "mddpg-from-reach", "task", "ttt_reduction", value, value, value, n, n, note)


def claim(claims: list, word: str):
    return next(c for c in claims if word in c.claim)


FIVE = {"mddpg-from-reach": [1.0] * 5, "ddpg_her-scratch": [0.2] * 5}


def test_reduction_claims_follow_the_thresholds_and_censoring_bounds():
    results = result_set(FIVE)
    rows = [
        reduction("thesis-s1", 0.85),
        reduction("thesis-s2", 0.6, "a censoring bound (at least this): ..."),
    ]
    claims = thesis_claims(results, rows)
    assert claims[0].status == HELD and "85%, n=5 vs 5" in claims[0].measured  # S1 > 80%
    # S2: a censoring bound of 60% says nothing about "over 70%": neither held nor refuted
    assert claims[1].status == NOT_MEASURED and "≥ 60% (a censoring bound)" in claims[1].measured
    assert "confidence" not in claims[1].measured
    rows = [reduction("thesis-s1", 0.5), reduction("thesis-s2", 0.75)]
    claims = thesis_claims(results, rows)
    assert [c.status for c in claims[:3]] == [NOT_HELD, HELD, NOT_HELD]  # the mean 62.5% < 75%


def test_a_reduction_below_five_seeds_is_indicative():
    results = result_set(FIVE)
    claims = thesis_claims(results, [reduction("thesis-s1", 0.85, n=3), reduction("thesis-s2", 0.9, n=5)])
    assert claims[0].status == indicative(3) == "indicative (n=3)"
    assert claims[1].status == HELD and claims[2].status == indicative(3)  # the average reads both


def test_both_scenarios_needs_both_at_one_protocol():
    only_s2 = [ScenarioInfo("thesis-s2", "", "t", ARMS, thesis=ROLES["thesis-s2"])]
    arms = {("thesis-s2", a): curves("thesis-s2", a, agent, [0.5] * 5) for a, agent in ARMS}
    results = ResultSet(Path("r"), "m", "", BUDGET, (0,), only_s2, arms, [], configs(only_s2), [])
    both = claim(thesis_claims(results, [reduction("thesis-s2", 0.9)]), "Both scenarios")
    assert both.status == NOT_MEASURED and "here: thesis-s2" in both.measured
    two = result_set(FIVE)
    # Scenario 1's transfer arm ran at another protocol
    two.runs[0].config["budget"] = {**BUDGET, "test_episodes": 10}
    rows = [reduction("thesis-s1", 0.85), reduction("thesis-s2", 0.9)]
    assert (
        claim(thesis_claims(two, rows), "Both scenarios").measured
        == "the two scenarios ran at different protocols"
    )
    assert claim(thesis_claims(result_set(FIVE), rows), "Both scenarios").status == HELD


def test_undefined_reduction_is_not_yet_measured():
    results = result_set(FIVE)
    claims = thesis_claims(results, [reduction("thesis-s1", float("nan"), "undefined: ...")])
    assert claims[0].status == NOT_MEASURED and "undefined" in claims[0].measured


def test_a_reduction_without_reference_runs_says_so_not_that_60_percent_was_missed():
    claims = thesis_claims(result_set(FIVE), [])  # the transfer arm ran; no reduction row
    assert claims[0].status == NOT_MEASURED
    assert "no reduction yet (ddpg_her-scratch has no runs here)" in claims[0].measured
    assert "not reached" not in claims[0].measured


def test_fully_learned_and_variance_claims():
    results = result_set({"mddpg-from-reach": [0.95] * 5, "ddpg_her-scratch": [0.2, 0.6, 0.4, 0.2, 0.6]})
    fully = claim(thesis_claims(results, []), "fully learns")
    assert (
        fully.status == HELD and "at epoch 4" in fully.measured and "mddpg-from-reach 0.95" in fully.measured
    )
    variance = claim(thesis_claims(results, []), "variance")
    assert variance.status == HELD  # std 0.0 against 0.18 in both scenarios
    worse = result_set({"mddpg-from-reach": [0.1, 0.9, 0.5, 0.1, 0.9], "ddpg_her-scratch": [0.5] * 5})
    assert claim(thesis_claims(worse, []), "variance").status == NOT_HELD
    three = result_set({"mddpg-from-reach": [0.95] * 3, "ddpg_her-scratch": [0.2, 0.6, 0.4]})
    assert claim(thesis_claims(three, []), "fully learns").status == indicative(3)


def test_asymptote_and_variance_claims_refuse_stopped_runs():
    """The stop rule fires on a high evaluation: a stopped run's end is no asymptote."""
    finals = {"mddpg-from-reach": [0.95] * 5, "ddpg_her-scratch": [0.2, 0.6, 0.4, 0.2, 0.6]}
    results = result_set(finals, {"mddpg-from-reach": [True, False, False, False, False]})
    fully = claim(thesis_claims(results, []), "fully learns")
    assert fully.status == STOPPED == "not measured: runs stopped at the threshold"
    assert "mddpg-from-reach (1 of 5)" in fully.measured
    assert claim(thesis_claims(results, []), "variance").status == STOPPED


def test_variance_claim_needs_five_seeds():
    results = result_set({"mddpg-from-reach": [0.95, 0.95], "ddpg_her-scratch": [0.2, 0.6]})
    variance = claim(thesis_claims(results, []), "variance")
    assert variance.status == FEW_SEEDS == "not measured: needs >= 5 seeds"
    assert "0.000 vs 0.200 (n=2)" in variance.measured  # what was measured is still shown


def ordering(reach: list[float], pnp: list[float], stopped: list[bool] | None = None):
    scenarios = [ScenarioInfo("thesis-s2", "", "t", S2_ARMS, thesis=ROLES["thesis-s2"])]
    finals = {"mddpg-from-reach": reach, "mddpg-from-pnp": pnp, "ddpg_her-scratch": [0.0] * len(reach)}
    arms = {
        ("thesis-s2", a): curves("thesis-s2", a, agent, finals[a], stopped if a == "mddpg-from-pnp" else None)
        for a, agent in S2_ARMS
    }
    results = ResultSet(Path("r"), "m", "", BUDGET, (0, 1), scenarios, arms, [], configs(scenarios), [])
    return claim(thesis_claims(results, []), "slightly worse")


def test_scenario_2_ordering_is_decided_only_when_the_intervals_are_separated():
    # areas over epochs 0-4 of [0, f, f, f, f]: 7/8 f
    held = ordering([0.3, 0.4], [0.6, 0.7])
    assert held.status == indicative(2) and "[0.263, 0.350] (range (n=2))" in held.measured
    assert ordering([0.3] * 5, [0.6] * 5).status == HELD
    assert ordering([0.7, 0.8], [0.5, 0.6]).status == indicative(2)  # not held, at 2 seeds
    assert ordering([0.7] * 5, [0.5] * 5).status == NOT_HELD
    # Reach's mean is lower, but the intervals overlap: not decided
    overlap = ordering([0.3, 0.6], [0.4, 0.7])
    assert overlap.status == OVERLAP == "not decided: intervals overlap"
    single = ordering([0.4], [0.5])
    assert single.status == OVERLAP and "no interval" in single.measured


def test_scenario_2_ordering_reads_only_the_epochs_every_run_evaluated():
    """A stopped run of one arm has epochs 0-1 of its own: both areas are taken over those."""
    claim_ = ordering([0.3] * 5, [0.6] * 5, [True, False, False, False, False])
    assert "over epochs 0-1" in claim_.measured and "0.150 [0.150, 0.150]" in claim_.measured


def test_claims_table_only_for_the_thesis_scenarios_and_cites_the_thesis():
    no_scenarios = ResultSet(Path("r"), "m", "", {}, (0,), [], {}, [], [], [])
    assert thesis_claims(no_scenarios, []) == []
    toy = [ScenarioInfo("toy-push", "", "modbench/ToyPush-v0", ARMS)]
    arms = {("toy-push", a): curves("toy-push", a, agent, [0.5, 0.5]) for a, agent in ARMS}
    toy_results = ResultSet(Path("r"), "m", "", BUDGET, (0, 1), toy, arms, [], [], [])
    assert thesis_claims(toy_results, []) == []
    # a scenario of any name that declares itself the thesis' Scenario 1 is judged as such
    mine = [ScenarioInfo("my-pnp", "", "t", ARMS, thesis=ROLES["thesis-s1"])]
    finals = {"mddpg-from-reach": [0.95] * 5, "ddpg_her-scratch": [0.4] * 5}
    arms = {("my-pnp", a): curves("my-pnp", a, agent, finals[a]) for a, agent in ARMS}
    named = ResultSet(Path("r"), "m", "", BUDGET, (0, 1), mine, arms, [], configs(mine), [])
    assert claim(thesis_claims(named, []), "fully learns").status == HELD
    claims = thesis_claims(result_set({"mddpg-from-reach": [0.5, 0.5], "ddpg_her-scratch": [0.5, 0.5]}), [])
    assert len(claims) == 6
    for c in claims:
        assert c.source.startswith("Chen 2020, ") and "section 5" in c.source
        assert ".md" not in f"{c.claim} {c.measured} {c.source}"
        assert "50 epochs" not in c.measured  # the thesis states no epoch budget: none is cited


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
