"""Rewrite results that older versions wrote into today's format, so that the readers hold no
fallbacks for them (``modbench.experiments.store.read_run``, ``modbench.analysis.results``):

1. Run directories that ``modbench train`` and ``modbench scenario`` wrote before they went through
the runner (config.json, provenance.json, curve.csv, run_info.json; no DONE), into the runner's
format, so that ``modbench report`` and the store read them like any other run:

- config.json gains ``scenario`` (the task's name, as ``modbench train`` names it now), ``arm``
  (the folder's name without its ``-seedN``, else the agent), ``resolved_settings`` (the settings
  the old writer recorded, which were the resolved ones), ``resumed_from_epoch`` (null) and
  ``migrated`` (what was done); ``settings`` keeps what it held (the requested settings were not
  recorded then);
- log.txt says that no log was kept; DONE is written last.

Curves, provenance and run info are not touched. A folder that already has DONE is left alone.

2. Matrix manifests (matrix.json) written before scenarios recorded their thesis role: a scenario
without ``thesis`` that is a shipped scenario with one gains it (``Scenario.thesis``), as the
runner records it now.

    python tools/migrate_train_runs.py reports/reference
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from modbench.core.files import atomic_write_text, read_json, write_json
from modbench.experiments.store import (
    CONFIG_FILE,
    CURVE_FILE,
    DONE_FILE,
    LOG_FILE,
    MATRIX_FILE,
    read_run,
)

MIGRATED = (
    "written by modbench train/scenario before they used the runner's writer; "
    "migrated by tools/migrate_train_runs.py"
)


def migrate(run_dir: Path) -> bool:
    """Migrate one run directory; False if it is not an old-format run (or already migrated)."""
    config = read_json(run_dir / CONFIG_FILE)
    if (run_dir / DONE_FILE).exists() or not (run_dir / CURVE_FILE).exists() or not isinstance(config, dict):
        return False
    arm = re.sub(r"-seed\d+$", "", run_dir.name)
    config = {
        "scenario": str(config["task"]).split("/")[-1],
        "arm": arm if arm != run_dir.name else config["agent"],
        **config,
        "resolved_settings": config.get("settings", {}),
        "resumed_from_epoch": None,
        "migrated": MIGRATED,
    }
    write_json(run_dir / CONFIG_FILE, config)
    atomic_write_text(run_dir / LOG_FILE, "no log was kept by the writer of this run\n")
    atomic_write_text(run_dir / DONE_FILE, "done\n")
    read_run(run_dir)  # the store reads it as a finished run
    return True


def migrate_manifest(path: Path) -> bool:
    """Record the thesis role of each scenario of the manifest ``path`` that has none and is a
    shipped scenario with one; False if nothing was added."""
    from modbench.experiments.builtins import load_builtin_agents, load_builtin_tasks
    from modbench.experiments.scenarios import load_scenarios

    load_builtin_tasks()
    load_builtin_agents()
    manifest = read_json(path)
    if not isinstance(manifest, dict) or not isinstance(manifest.get("scenarios"), list):
        return False
    shipped, added = load_scenarios(), False
    for scenario in manifest["scenarios"]:
        known = shipped.get(scenario.get("name")) if isinstance(scenario, dict) else None
        if known is not None and known.thesis is not None and "thesis" not in scenario:
            scenario["thesis"] = known.thesis.record()
            added = True
    if added:
        write_json(path, manifest)
    return added


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "folders", nargs="+", type=Path, help="folders searched for old-format run directories"
    )
    args = parser.parse_args()
    for folder in args.folders:
        for config in sorted(folder.rglob(CONFIG_FILE)):
            if migrate(config.parent):
                print(f"migrated {config.parent}")
        for manifest in sorted(folder.rglob(MATRIX_FILE)):
            if migrate_manifest(manifest):
                print(f"migrated {manifest}: thesis roles recorded")


if __name__ == "__main__":
    main()
