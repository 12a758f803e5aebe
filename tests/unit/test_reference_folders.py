"""Every committed folder of runs under reports/reference/ is in the one run format: the store and
the report read it (a folder in another format would have no finished run to report on)."""

import pathlib

import pytest

from modbench.analysis.results import load_result_set
from modbench.experiments.store import DONE_FILE, finished_curve

REFERENCE = pathlib.Path(__file__).resolve().parents[2] / "reports" / "reference"
RUN_FOLDERS = sorted({config.parent.parent for config in REFERENCE.rglob("config.json")})


def test_there_are_committed_runs():
    assert len(RUN_FOLDERS) >= 10


@pytest.mark.parametrize("folder", RUN_FOLDERS, ids=[str(f.relative_to(REFERENCE)) for f in RUN_FOLDERS])
def test_every_committed_run_is_finished_and_reported(folder):
    runs = sorted(config.parent for config in folder.glob("*/config.json"))
    assert runs and all((run / DONE_FILE).exists() for run in runs), [r.name for r in runs]
    for run in runs:
        finished_curve(run)  # sound files
    results = load_result_set(folder)
    assert sum(len(arm.seeds) for arm in results.arms.values()) == len(runs)
    # a campaign committed run by run names its runs still to do; none of those is a folder here
    assert not {m.key for m in results.missing} & {run.name for run in runs}
