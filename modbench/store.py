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


def read_json(path: Path) -> Any:
    """The JSON in ``path``, or None if it is missing or unreadable."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def curve_csv(points: list[EvalPoint]) -> str:
    return rows_csv([p.row() for p in points])


def rows_csv(rows: list[dict[str, Any]]) -> str:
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


# --- the results store of a matrix: one directory per run, DONE written last ---------------------

DONE_FILE = "DONE"
ERROR_FILE = "error.txt"
LOG_FILE = "log.txt"
RUN_INFO_FILE = "run_info.json"
MATRIX_FILE = "matrix.json"  # at the root of a results folder: the runs it was meant to hold


class CorruptRunError(Exception):
    """A run directory claims to be done but its files cannot be read."""


def write_finished_run(
    run_dir: Path,
    config: dict[str, Any],
    provenance: dict[str, Any],
    rows: list[dict[str, Any]],
    run_info: dict[str, Any],
    log: str = "",
) -> None:
    """Write a finished run: config, provenance, curve, run info and log, then DONE last."""
    (run_dir / DONE_FILE).unlink(missing_ok=True)
    (run_dir / ERROR_FILE).unlink(missing_ok=True)
    write_json(run_dir / CONFIG_FILE, config)
    write_json(run_dir / PROVENANCE_FILE, provenance)
    atomic_write_text(run_dir / CURVE_FILE, rows_csv(rows))
    if run_info:
        write_json(run_dir / RUN_INFO_FILE, run_info)
    atomic_write_text(run_dir / LOG_FILE, log)
    atomic_write_text(run_dir / DONE_FILE, "done\n")


def write_failed_run(run_dir: Path, config: dict[str, Any], error: str, log: str = "") -> None:
    (run_dir / DONE_FILE).unlink(missing_ok=True)
    write_json(run_dir / CONFIG_FILE, config)
    atomic_write_text(run_dir / LOG_FILE, log)
    atomic_write_text(run_dir / ERROR_FILE, error)


def finished_curve(run_dir: Path) -> list[dict[str, float]]:
    """The curve of a finished run; ``CorruptRunError`` if DONE is there but the files are not sound."""
    try:
        rows = read_curve(run_dir)
        json.loads((run_dir / CONFIG_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError, KeyError, csv.Error) as error:
        raise CorruptRunError(f"{run_dir}: unreadable run files ({error})") from None
    if not rows or rows[0].get("epoch") != 0.0:
        raise CorruptRunError(f"{run_dir}: curve.csv has no rows or does not start at epoch 0")
    return rows


def is_finished(run_dir: Path) -> bool:
    return (run_dir / DONE_FILE).exists()


def load_results(root: Path) -> Any:
    """Every finished run under ``root`` as one long pandas DataFrame (one row per run and epoch)."""
    import pandas as pd

    frames = []
    for done in sorted(root.glob(f"*/{DONE_FILE}")):
        run_dir = done.parent
        config = json.loads((run_dir / CONFIG_FILE).read_text(encoding="utf-8"))
        frame = pd.DataFrame(finished_curve(run_dir))
        for key in ("scenario", "arm", "agent", "task", "seed"):
            frame.insert(0, key, config.get(key))
        frame.insert(0, "run", run_dir.name)
        frames.append(frame)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
