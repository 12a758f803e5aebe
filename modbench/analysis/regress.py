"""The regression gate on transfer metrics: measured metrics against a committed reference.

A reference file (JSON) holds the gated metric rows of a matrix with their intervals over seeds,
the budget they were measured at and the command that produced it. A measured row regresses when
its value falls below the reference's value by more than the tolerance, the largest of:

- the reference's lower half-interval, ``value - low``: a noisy reference gets a wide tolerance;
- ``ABSOLUTE_FLOOR`` (0.05);
- the sampling noise of the comparison, ``sampling_noise``: two standard errors of the difference
  between two success rates measured on one evaluation's test episodes over the arm's seeds, at
  the worst case p = 0.5. Two machines whose CPUs round differently (another BLAS kernel, another
  vector width) diverge within an episode and then train on other data, so the same code and
  seeds give another draw of every curve; at the ``ci`` budget (10 test episodes, 2 seeds) two
  standard errors of that comparison are 0.32, and only larger drops are evidence of a regression.

Gated are the metrics on the success scale where higher is better (jumpstart, area, asymptotic
performance, forward transfer) and which are defined in the reference. The transfer ratio is
not: its denominator is the DDPG+HER arm's area, a handful of successes at a short budget, so the
ratio moves by a factor with one episode while the transfer arm's own area, gated directly,
holds what it measures. Missing runs fail the gate.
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

GATED_METRICS = ("jumpstart", "auc", "asymptotic", "forward_transfer")
ABSOLUTE_FLOOR = 0.05
NOISE_STANDARD_ERRORS = 2.0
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


def sampling_noise(episodes: int) -> float:
    """Two standard errors of the difference of two success rates, each measured on ``episodes``
    test episodes, at p = 0.5 (where a rate's standard error is largest)."""
    return NOISE_STANDARD_ERRORS * math.sqrt(2 * 0.25 / episodes)


def tolerance(value: float, low: float, episodes: int) -> float:
    """How far below the reference ``value`` (lower bound ``low``) a measurement may fall: see the
    module docstring. ``episodes``: the test episodes of one evaluation over the arm's seeds."""
    return max(value - low, ABSOLUTE_FLOOR, sampling_noise(episodes))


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
    """The reference at ``path``, checked: its format, the test episodes of its budget, a non-empty
    list of rows of gated metrics whose values are finite numbers (bounds may be null: no
    interval) and whose run counts are positive, and, with ``matrix``, that it was made for that
    matrix. Anything else is refused with one line: a gate that compares nothing, or compares with
    NaN, would pass whatever was measured."""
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
    episodes = (document.get("budget") or {}).get("test_episodes")
    if not _is_positive_int(episodes):
        raise ModbenchError(f"{path}: budget.test_episodes must be a positive integer, got {episodes!r}")
    rows = document.get("rows")
    keys = {"scenario", "arm", "quantity", "metric", "value", "low", "high", "n_runs"}
    if not isinstance(rows, list) or not all(isinstance(r, dict) and keys <= set(r) for r in rows):
        raise ModbenchError(f"{path}: rows must be a list of objects with {sorted(keys)}")
    if not rows:
        raise ModbenchError(f"{path}: the reference has no rows: the gate would compare nothing")
    for i, row in enumerate(rows):
        if row["metric"] not in GATED_METRICS:
            gated = ", ".join(GATED_METRICS)
            raise ModbenchError(
                f"{path}: rows[{i}].metric {row['metric']!r} is not gated (gated: {gated}); "
                "rewrite the reference with --update-reference"
            )
        if not _is_positive_int(row["n_runs"]):
            raise ModbenchError(f"{path}: rows[{i}].n_runs must be a positive integer, got {row['n_runs']!r}")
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


def _is_positive_int(number: object) -> bool:
    return isinstance(number, int) and not isinstance(number, bool) and number > 0


def compare(reference: dict[str, Any], rows: list[MetricRow]) -> list[GateLine]:
    """Each reference row against its measured row; ``reference`` as ``read_reference`` returns it."""
    measured = {(r.scenario, r.arm, r.quantity, r.metric): r for r in rows}
    test_episodes = reference["budget"]["test_episodes"]
    lines = []
    for ref in reference["rows"]:
        key = (ref["scenario"], ref["arm"], ref["quantity"], ref["metric"])
        value = float(ref["value"])
        low = float(ref["low"]) if ref["low"] is not None else value
        high = float(ref["high"]) if ref["high"] is not None else value
        tol = tolerance(value, low, test_episodes * ref["n_runs"])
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
