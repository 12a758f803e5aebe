"""Every committed folder of runs under reports/reference/ is in the one run format: the store and
the report read it (a folder in another format would have no finished run to report on), and the
metrics.json committed beside its runs is what `modbench report` computes from them today."""

import importlib.util
import json
import pathlib
import shutil
import subprocess

import pytest

from modbench.analysis.results import load_result_set
from modbench.experiments.builtins import load_builtin_agents, load_builtin_tasks
from modbench.experiments.store import DONE_FILE, read_run
from modbench.reporting.build import measure

REFERENCE = pathlib.Path(__file__).resolve().parents[2] / "reports" / "reference"
RUN_FOLDERS = sorted({config.parent.parent for config in REFERENCE.rglob("config.json")})
REPORTED = [folder for folder in RUN_FOLDERS if (folder / "metrics.json").exists()]


def test_there_are_committed_runs():
    assert len(RUN_FOLDERS) >= 10


@pytest.mark.parametrize("folder", RUN_FOLDERS, ids=[str(f.relative_to(REFERENCE)) for f in RUN_FOLDERS])
def test_every_committed_run_is_finished_and_reported(folder):
    runs = sorted(config.parent for config in folder.glob("*/config.json"))
    assert runs and all((run / DONE_FILE).exists() for run in runs), [r.name for r in runs]
    for run in runs:
        read_run(run)  # sound files
    results = load_result_set(folder)
    assert sum(len(arm.seeds) for arm in results.arms.values()) == len(runs)
    # a campaign committed run by run names its runs still to do; none of those is a folder here
    assert not {m.key for m in results.missing} & {run.name for run in runs}


def test_the_campaign_is_among_the_reported_folders():
    assert REFERENCE / "thesis-campaign" / "s2" in REPORTED


@pytest.mark.parametrize("folder", REPORTED, ids=[str(f.relative_to(REFERENCE)) for f in REPORTED])
def test_committed_metrics_are_what_the_report_computes(folder, tmp_path):
    """The numbers a README quotes from a committed metrics.json still follow from the committed
    runs with today's code (rebuild with `modbench report FOLDER` when a change is meant)."""
    load_builtin_tasks()  # the shipped scenarios' thesis roles need the registered tasks and agents
    load_builtin_agents()
    copy = tmp_path / folder.name  # a copy: a floor missing from floors.json is measured there, not here
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns("report.*"))
    measured = measure(load_result_set(copy))
    computed = json.loads(json.dumps(measured.record(), sort_keys=True))
    committed = json.loads((folder / "metrics.json").read_text(encoding="utf-8"))
    assert computed.keys() == committed.keys()
    for key in committed:
        assert computed[key] == committed[key], key
    markdown = measured.markdown()
    assert (folder / "tables.md").read_text(encoding="utf-8") == markdown


def _paste_tool():
    path = REFERENCE.parents[1] / "tools" / "paste_campaign_tables.py"
    spec = importlib.util.spec_from_file_location("paste_campaign_tables", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_campaign_readme_quotes_the_reports_tables():
    """The campaign README's per-run and per-arm tables are the report's (its tables.md), line for
    line: pasting the report's tables into the README changes nothing, so no stale row is left."""
    campaign = REFERENCE / "thesis-campaign"
    readme = (campaign / "README.md").read_text(encoding="utf-8").splitlines()
    for scenario in (folder for folder in REPORTED if folder.parent == campaign):
        report = (scenario / "tables.md").read_text(encoding="utf-8").splitlines()
        assert _paste_tool().paste(readme, report, scenario.name) == readme, (
            f"rerun tools/paste_campaign_tables.py --scenario {scenario.name}"
        )


def test_pasting_replaces_a_stale_table_in_its_scenarios_section_only_and_refuses_a_missing_one():
    paste = _paste_tool().paste
    report = ["# t", "", "| Arm | x |", "|---|---|", "| a | 2 |", "| b | 3 |"]
    other = ["## Scenario 2 results (`s2/`)", "| Arm | x |", "|---|---|", "| c | 9 |", ""]
    heading = "## Scenario 1 results (`s1/`)"
    stale = [*other, heading, "intro", "| Arm | x |", "|---|---|", "| a | 1 |", "", "after"]
    fresh = [*other, heading, "intro", "| Arm | x |", "|---|---|", "| a | 2 |", "| b | 3 |", "", "after"]
    assert paste(stale, report, "s1") == fresh  # the s2 table with the same header is left as it was
    with pytest.raises(SystemExit, match="no table of the s1 section has the header"):
        paste([heading, "no tables here"], report, "s1")
    with pytest.raises(SystemExit, match="needs one '## ' heading with"):
        paste(stale, report, "s3")


@pytest.mark.skipif(
    shutil.which("pdftotext") is None, reason="needs poppler's pdftotext (make test installs it)"
)
def test_the_campaign_reports_first_page_holds_the_figure_and_the_headline_table():
    """Page 1 of the committed Scenario 2 report: the task-success figure and every arm's headline
    row (the last of them, the reference, included), before any method text."""
    pdf = REFERENCE / "thesis-campaign" / "s2" / "report.pdf"
    page = subprocess.run(["pdftotext", "-f", "1", "-l", "1", str(pdf), "-"], capture_output=True,
                          text=True, check=True).stdout  # fmt: skip
    images = subprocess.run(["pdfimages", "-list", "-f", "1", "-l", "1", str(pdf)], capture_output=True,
                            text=True, check=True).stdout  # fmt: skip
    assert sum(" image " in line for line in images.splitlines()) >= 1  # the curves
    assert "Scenario thesis-s2" in page and "Decision over seeds" in page
    arms = {run["arm"] for run in json.loads((pdf.parent / "metrics.json").read_text())["runs"]}
    assert all(arm in page for arm in arms) and "(the reference)" in page
    assert "How to read this report" not in page and "Time to 60%" not in page  # the method text comes later
