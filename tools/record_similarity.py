"""Write ``similarity.json`` (``modbench.experiments.similarities``) into results folders that the
runner filled before it scored similarity itself, as it would have: the scenarios' targets from
``matrix.json``, the repository of the folder's first M-DDPG run (from the repository root, where
the matrices were run). Usage: ``python tools/record_similarity.py FOLDER...``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from modbench.experiments.builtins import load_builtin_tasks
from modbench.experiments.similarities import SIMILARITY_FILE, measure_similarity


def main(folders: list[str]) -> int:
    load_builtin_tasks()
    for name in folders:
        folder = Path(name)
        manifest = json.loads((folder / "matrix.json").read_text(encoding="utf-8"))
        targets = [s["target"] for s in manifest["scenarios"]]
        configs = [json.loads(p.read_text(encoding="utf-8")) for p in sorted(folder.glob("*/config.json"))]
        repositories = [(c.get("settings") or {}).get("repo") for c in configs if c.get("agent") == "mddpg"]
        if not repositories:
            print(f"{folder}: no M-DDPG run, no similarity")
            continue
        measure_similarity(targets, repositories[0], folder)
        print(f"{folder}: {folder / SIMILARITY_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
