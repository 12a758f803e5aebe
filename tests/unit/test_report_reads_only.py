"""The report only reads: built with every simulator unimportable, a committed folder's report
reproduces its metrics.json byte for byte (the floors, the similarity and the module identities
come from the run folders, not from a simulator)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REFERENCE = Path(__file__).resolve().parents[2] / "reports" / "reference"
SIMULATORS = ("mujoco", "gymnasium_robotics", "metaworld", "robosuite")

#: A ``sitecustomize`` that makes every simulator package unimportable in the process it starts.
BLOCKER = f"""
import importlib.abc, sys

class NoSimulators(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {SIMULATORS!r}:
            raise ImportError(name + " is blocked: the report must not need a simulator")
        return None

sys.meta_path.insert(0, NoSimulators())
"""


@pytest.mark.slow
def test_the_campaign_report_needs_no_simulator_and_reproduces_its_metrics(tmp_path):
    folder = REFERENCE / "thesis-campaign" / "s2"
    copy = tmp_path / "s2"
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns("report.*"))
    (tmp_path / "site").mkdir()
    (tmp_path / "site" / "sitecustomize.py").write_text(BLOCKER)
    probe = subprocess.run(
        [sys.executable, "-c", "import mujoco"], env={"PYTHONPATH": str(tmp_path / "site")},
        capture_output=True, text=True,
    )  # fmt: skip
    assert probe.returncode != 0 and "is blocked" in probe.stderr  # the blocker works
    done = subprocess.run(
        [sys.executable, "-m", "modbench", "report", str(copy), "--out", str(tmp_path / "out")],
        env={"PYTHONPATH": str(tmp_path / "site"), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)},
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "out" / "metrics.json").read_bytes() == (folder / "metrics.json").read_bytes()
    assert (tmp_path / "out" / "tables.md").read_bytes() == (folder / "tables.md").read_bytes()
    assert not set(copy.rglob("*")) ^ {
        copy / p.relative_to(folder) for p in folder.rglob("*") if not p.name.startswith("report.")
    }  # nothing written there
