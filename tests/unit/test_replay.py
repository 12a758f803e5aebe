"""Replays of committed runs: the row-by-row comparison, and a toy matrix replaying another end to end."""

from __future__ import annotations

import csv
import json

import pytest

from modbench.analysis.replay import (
    DIFFERENT,
    IDENTICAL,
    NO_ORIGINAL,
    WITHIN_NOISE,
    ReplayRow,
    compare_curves,
)
from modbench.cli import main
from modbench.core.errors import ModbenchError
from modbench.core.provenance import same_cpu
from modbench.experiments.matrix import load_matrix
from modbench.experiments.runner import run_matrix
from modbench.reporting.build import REPLAYED, build_report


def _curve(
    rates: list[float], module: list[float] | None = None, wall: float = 1.0
) -> list[dict[str, float]]:
    rows = []
    for epoch, rate in enumerate(rates):
        row = {"epoch": float(epoch), "env_steps": 100.0 * epoch, "wall_s": wall * epoch,
               "success_rate": rate, "mean_return": -40.0 + 10 * rate}  # fmt: skip
        if module is not None:
            row["success/push"] = module[epoch]
        rows.append(row)
    return rows


def test_equal_rows_are_identical_whatever_the_wall_time():
    match = compare_curves(_curve([0.02, 0.1, 0.3], wall=1.0), _curve([0.02, 0.1, 0.3], wall=7.5), 100)
    assert (match.verdict, match.evaluations, match.first_difference, match.largest_gap) == (
        IDENTICAL,
        3,
        None,
        0,
    )


def test_a_prefix_is_compared_over_the_evaluations_both_have():
    match = compare_curves(_curve([0.02, 0.1]), _curve([0.02, 0.1, 0.3, 0.6]), 100)
    assert (match.verdict, match.evaluations) == (IDENTICAL, 2)


def test_small_gaps_of_100_test_episodes_are_within_noise():
    match = compare_curves(_curve([0.02, 0.10, 0.30]), _curve([0.03, 0.14, 0.25]), 100)
    assert match.verdict == WITHIN_NOISE and match.first_difference == 0
    assert match.largest_gap == pytest.approx(0.05) and match.largest_gap < match.band


def test_a_gap_beyond_the_binomial_band_is_different():
    match = compare_curves(_curve([0.02, 0.10, 0.30]), _curve([0.02, 0.10, 0.60]), 100)
    assert match.verdict == DIFFERENT and match.first_difference == 2 and match.largest_gap > match.band


def test_the_band_narrows_with_more_test_episodes():
    replay, original = _curve([0.02, 0.10, 0.30]), _curve([0.02, 0.10, 0.38])
    assert compare_curves(replay, original, 100).verdict == WITHIN_NOISE
    assert compare_curves(replay, original, 10_000).verdict == DIFFERENT


def test_module_rates_count_and_a_different_return_alone_is_within_noise():
    replay = _curve([0.1, 0.2], module=[0.1, 0.2])
    assert compare_curves(replay, _curve([0.1, 0.2], module=[0.1, 0.9]), 100).verdict == DIFFERENT
    other_return = [dict(row, mean_return=row["mean_return"] + 1) for row in replay]
    assert compare_curves(replay, other_return, 100).verdict == WITHIN_NOISE


def test_other_env_steps_are_different_even_at_equal_rates():
    original = [dict(row, env_steps=row["env_steps"] * 2) for row in _curve([0.1, 0.2])]
    assert compare_curves(_curve([0.1, 0.2]), original, 100).verdict == DIFFERENT


ZEN5 = {"cpu": "AMD EPYC", "cpu_id": "AuthenticAMD family 26 model 2 stepping 1, torch kernels AVX512"}
ZEN2 = {"cpu": "AMD EPYC", "cpu_id": "AuthenticAMD family 23 model 49 stepping 0, torch kernels AVX2"}


def test_a_cpu_is_the_same_only_where_both_runs_recorded_its_identity():
    assert same_cpu(ZEN5, dict(ZEN5)) is True
    assert same_cpu(ZEN5, ZEN2) is False  # one model name, two processors
    assert same_cpu(ZEN5, {"cpu": "AMD EPYC"}) is None  # a run from before the identity was recorded
    assert same_cpu({"cpu": "AMD EPYC"}, {"cpu": "Intel(R) Xeon(R) Processor"}) is False


@pytest.mark.parametrize(
    ("same", "expected", "not_expected"),
    [
        (True, "not deterministic", "not recorded"),
        (None, "its family and model not recorded", "not deterministic"),
        (False, "another CPU (AMD EPYC", "not deterministic"),
    ],
)
def test_a_differing_replay_is_called_nondeterministic_only_on_a_cpu_known_to_be_the_same(
    same, expected, not_expected
):
    row = ReplayRow(
        key="k", scenario="s", arm="a", seed=0, original="o", verdict=DIFFERENT, evaluations=3,
        largest_gap=0.3, band=0.1, first_difference=2, cpu="AMD EPYC", original_cpu="AMD EPYC",
        same_cpu=same, packages_differ=(), original_commit="", commit="",
    )  # fmt: skip
    assert row.same_machine_kind is (same is True)
    assert expected in row.explanation and not_expected not in row.explanation


TOY = """
name = "{name}"
description = "toy"
scenarios = ["toy-push"]
seeds = [0]
{replays}
[budget]
epochs = {epochs}
cycles = 2
updates_per_cycle = 5
test_episodes = 5
"""


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    """A toy matrix of 3 epochs (the committed original), and one replaying it for 2."""
    root = tmp_path_factory.mktemp("replay")
    (root / "original.toml").write_text(TOY.format(name="original", replays="", epochs=3))
    run_matrix(load_matrix(str(root / "original.toml")), root / "original", workers=2)
    (root / "replay.toml").write_text(TOY.format(name="replay", replays='replays = ["original"]', epochs=2))
    run_matrix(load_matrix(str(root / "replay.toml")), root / "replay", workers=2)
    return root


@pytest.mark.sim
def test_a_replay_on_the_same_machine_is_identical_and_its_report_says_so(replayed, tmp_path):
    before = {p: p.stat().st_mtime_ns for p in (replayed / "original").rglob("*")}
    out = build_report(replayed / "replay", tmp_path / "report")
    assert {p: p.stat().st_mtime_ns for p in (replayed / "original").rglob("*")} == before  # only read
    record = json.loads(out.metrics.read_text())
    assert len(record["replays"]) == len(load_matrix(str(replayed / "replay.toml")).runs()) > 1
    assert {(r["verdict"], r["evaluations"]) for r in record["replays"]} == {(IDENTICAL, 3)}
    assert [f["name"] for f in record["replayed"]] == ["original"]
    html = out.html.read_text(encoding="utf-8")
    assert "This machine against the committed runs" in html and "same CPU model and packages" in html
    assert "# This machine against them" in out.tables.read_text()
    beside = (tmp_path / "report" / REPLAYED / "original" / "report.html").read_text(encoding="utf-8")
    assert "Replayed by" in beside and IDENTICAL in beside


@pytest.mark.sim
def test_a_tampered_original_reads_different_and_a_missing_one_no_original(replayed, tmp_path):
    original = replayed / "original"
    runs = sorted(p.parent for p in original.glob("*/DONE"))
    curve = runs[0] / "curve.csv"
    text = curve.read_text()
    rows = list(csv.DictReader(curve.open()))
    rows[1]["success_rate"] = "1.0" if float(rows[1]["success_rate"]) < 0.5 else "0.0"
    with curve.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    hidden = tmp_path / "moved-away"
    runs[1].rename(hidden)
    try:
        record = json.loads(build_report(replayed / "replay", tmp_path).metrics.read_text())
    finally:
        hidden.rename(runs[1])
        curve.write_text(text)
    by_original = {r["original"].rsplit("/", 1)[-1]: r["verdict"] for r in record["replays"]}
    assert by_original[runs[0].name] == DIFFERENT
    assert by_original[""] == NO_ORIGINAL


def test_replays_must_name_results_folders(tmp_path, capsys):
    (tmp_path / "m.toml").write_text(TOY.format(name="m", replays='replays = ["nowhere"]', epochs=1))
    with pytest.raises(ModbenchError, match="replays: 'nowhere'.*not a results folder"):
        load_matrix(str(tmp_path / "m.toml"))
    assert main(["run", str(tmp_path / "m.toml"), "--dry-run"]) == 2
    assert "not a results folder" in capsys.readouterr().err
    (tmp_path / "m.toml").write_text(TOY.format(name="m", replays='replays = "x"', epochs=1))
    with pytest.raises(ModbenchError, match="replays must be a list"):
        load_matrix(str(tmp_path / "m.toml"))
