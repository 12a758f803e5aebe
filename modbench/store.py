"""Run directories: resolved config, provenance, per-epoch curve, written atomically.

Every file is written to a temporary name in the same directory, then renamed, so a reader never
sees half a file and an interrupted write leaves the previous version intact.
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any

from modbench.agents import EvalPoint

CONFIG_FILE = "config.json"
PROVENANCE_FILE = "provenance.json"
CURVE_FILE = "curve.csv"


def atomic_write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o644)  # mkstemp makes files private; results are meant to be shared
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, data: Any) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def curve_csv(points: list[EvalPoint]) -> str:
    rows = [p.row() for p in points]
    columns = list(rows[0]) if rows else []
    for row in rows:
        columns += [c for c in row if c not in columns]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def write_curve(run_dir: Path, points: list[EvalPoint]) -> None:
    atomic_write_text(run_dir / CURVE_FILE, curve_csv(points))


def read_curve(run_dir: Path) -> list[dict[str, float]]:
    with open(run_dir / CURVE_FILE, encoding="utf-8", newline="") as handle:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(handle)]
