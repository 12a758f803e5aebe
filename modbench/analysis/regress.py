"""The regression gate on transfer metrics: measured metrics against a committed reference.

A reference file (JSON) holds the gated metric rows of a matrix with their 95% confidence
intervals over seeds, and the command that produced it. A measured row regresses when its value
falls below the reference's value by more than the tolerance, which is derived from the
reference's interval: ``max(value - low, floor)`` (``floor``: 0.05 for metrics on a success
scale, 10% of the value for the transfer ratio), so that a noisy reference gets a wide
tolerance and a tight one a narrow one. Only metrics where higher is better and which are
defined in the reference are gated; missing runs fail the gate.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from modbench.analysis.results import ResultSet
from modbench.analysis.rows import MetricRow
from modbench.core.errors import ModbenchError

GATED_METRICS = ("jumpstart", "auc", "asymptotic", "transfer_ratio", "forward_transfer")
ABSOLUTE_FLOOR = 0.05
RELATIVE_FLOOR = 0.10  # for the transfer ratio, whose scale is the reference's own
REFERENCE_FORMAT = 1


@dataclass(frozen=True)
class GateLine:
    scenario: str
    arm: str
    quantity: str
    metric: str
    reference: float
    low: float
    high: float
    tolerance: float
    measured: float | None
    status: str  # "ok", "improved" (above the interval by more than the tolerance), "REGRESSED", "missing"


def tolerance(metric: str, value: float, low: float) -> float:
    floor = RELATIVE_FLOOR * abs(value) if metric == "transfer_ratio" else ABSOLUTE_FLOOR
    return max(value - low, floor)


def gated_rows(rows: list[MetricRow]) -> list[MetricRow]:
    """Rows the gate compares: gated metrics of transfer arms, defined (finite) values only."""
    return [r for r in rows if r.metric in GATED_METRICS and r.n_reference > 0 and math.isfinite(r.value)]


def reference_document(rows: list[MetricRow], results: ResultSet, command: str) -> dict[str, Any]:
    commits = sorted({str((p.get("git") or {}).get("commit")) for p in results.provenance})
    return {
        "format": REFERENCE_FORMAT,
        "matrix": results.name,
        "command": command,
        "git_commits": commits,
        "seeds": list(results.expected_seeds),
        "budget": results.budget,
        "rows": [r.record() for r in gated_rows(rows)],
    }


def read_reference(path: Path, matrix: str | None = None) -> dict[str, Any]:
    """The reference at ``path``, checked: its format, a non-empty list of rows whose values are
    finite numbers (bounds may be null: no interval), and, with ``matrix``, that it was made for
    that matrix. Anything else is refused with one line: a gate that compares nothing, or
    compares with NaN, would pass whatever was measured."""
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise ModbenchError(
            f"{path}: cannot read the reference ({error.strerror}); write one with --update-reference"
        ) from None
    except ValueError as error:
        raise ModbenchError(f"{path}: the reference is not valid JSON ({error})") from None
    if not isinstance(document, dict) or document.get("format") != REFERENCE_FORMAT:
        raise ModbenchError(f"{path}: not a modbench regression reference (format {REFERENCE_FORMAT})")
    rows = document.get("rows")
    keys = {"scenario", "arm", "quantity", "metric", "value", "low", "high"}
    if not isinstance(rows, list) or not all(isinstance(r, dict) and keys <= set(r) for r in rows):
        raise ModbenchError(f"{path}: rows must be a list of objects with {sorted(keys)}")
    if not rows:
        raise ModbenchError(f"{path}: the reference has no rows: the gate would compare nothing")
    for i, row in enumerate(rows):
        for key in ("value", "low", "high"):
            number = row[key]
            if number is None and key != "value":
                continue
            if isinstance(number, bool) or not isinstance(number, int | float) or not math.isfinite(number):
                raise ModbenchError(f"{path}: rows[{i}].{key} must be a finite number, got {number!r}")
    if matrix is not None and document.get("matrix") != matrix:
        raise ModbenchError(
            f"{path}: this reference is for matrix {document.get('matrix')!r}, not {matrix!r}; "
            f"pass the reference of {matrix!r} or write one with --update-reference"
        )
    return document


def compare(reference: dict[str, Any], rows: list[MetricRow]) -> list[GateLine]:
    measured = {(r.scenario, r.arm, r.quantity, r.metric): r for r in rows}
    lines = []
    for ref in reference["rows"]:
        key = (ref["scenario"], ref["arm"], ref["quantity"], ref["metric"])
        value = float(ref["value"])
        low = float(ref["low"]) if ref["low"] is not None else value
        high = float(ref["high"]) if ref["high"] is not None else value
        tol = tolerance(ref["metric"], value, low)
        row = measured.get(key)
        if row is None:
            lines.append(GateLine(*key, value, low, high, tol, None, "missing"))
            continue
        now = row.value if math.isfinite(row.value) else None
        lines.append(GateLine(*key, value, low, high, tol, now, _status(now, value, high, tol)))
    return lines


def _status(now: float | None, value: float, high: float, tol: float) -> str:
    if now is None or now < value - tol:
        return "REGRESSED"
    return "improved" if now > high + tol else "ok"
