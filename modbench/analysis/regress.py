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

A reference is refused before anything runs (one line, ``ModbenchError``) when it would let anything
pass: no rows, or none left after ``--scenarios`` / ``--arms``; a row of the wrong type, repeated,
or whose value or bounds lie outside its metric's range (``METRIC_RANGES``) or out of order
(``low <= value <= high``); a reference measured at another protocol (budget, seeds, an arm's own
budget or seeds) than the matrix it is compared with (``refuse_other_protocol``). A wide reference
interval widens the tolerance, so a bound outside the metric's range (``low = -5`` for a success
rate) would pass a drop from 1 to 0; a reference at another budget measures another curve.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from modbench.analysis.metric_table import MetricRow
from modbench.analysis.results import ResultSet
from modbench.core.errors import ModbenchError
from modbench.core.files import read_json, read_regular_text
from modbench.experiments.store import MATRIX_FILE

GATED_METRICS = ("jumpstart", "auc", "asymptotic", "forward_transfer")
#: where each gated metric's value and interval bounds lie, by its definition (README, "Metrics"):
#: the asymptote and the area are means of success rates; the jumpstart is a difference of two;
#: forward transfer, ``(AUC - AUC_b) / (1 - AUC_b)``, is at most 1 and unbounded below (an arm at an
#: area of 0.1 against DDPG+HER at 0.6 gives -1.25), so only its upper side is bounded
METRIC_RANGES: dict[str, tuple[float, float]] = {
    "jumpstart": (-1.0, 1.0),
    "auc": (0.0, 1.0),
    "asymptotic": (0.0, 1.0),
    "forward_transfer": (-math.inf, 1.0),
}
assert set(METRIC_RANGES) == set(GATED_METRICS)
#: what the rounding of a mean or an area may put outside a range or an interval: the mean of three
#: evaluations of 0.1 is 0.10000000000000002, above their maximum
ROUNDING = 1e-9
ROW_KEY = ("scenario", "arm", "quantity", "metric")  # what names a row: one per reference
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
    """The reference of ``rows`` measured in ``results``: its matrix, the command, the commits and
    the protocol (budget and seeds, and the arms' own budgets and seeds where the matrix has any)."""
    commits = sorted({str((run.provenance.get("git") or {}).get("commit")) for run in results.runs})
    manifest = read_json(results.root / MATRIX_FILE)
    per_arm = {
        k: manifest[k] for k in ("arm_budget", "arm_seeds") if isinstance(manifest, dict) and manifest.get(k)
    }
    return {
        "format": REFERENCE_FORMAT,
        "matrix": results.name,
        "command": command,
        "git_commits": commits,
        "seeds": list(results.expected_seeds),
        "budget": results.budget,
        **per_arm,
        "rows": [r.record() for r in gated_rows(rows)],
    }


def read_reference(path: Path, matrix: str | None = None) -> dict[str, Any]:
    """The reference at ``path``, checked: its format, the test episodes of its budget, a non-empty
    list of rows of gated metrics, one per scenario, arm, quantity and metric (strings), whose
    values are finite numbers (bounds may be null: no interval) inside the metric's range
    (``METRIC_RANGES``) with ``low <= value <= high``, and whose run counts are positive, and, with
    ``matrix``, that it was made for that matrix. Anything else is refused with one line: a gate
    that compares nothing, compares with NaN, or tolerates a drop by an interval no metric can have,
    would pass whatever was measured."""
    try:
        document = json.loads(read_regular_text(path))  # a FIFO is refused, not waited on
    except OSError as error:
        raise ModbenchError(
            f"{path}: cannot read the reference ({error.strerror}); write one with --update-reference"
        ) from None
    except ValueError as error:
        raise ModbenchError(f"{path}: the reference is not valid JSON ({error})") from None
    except RecursionError:
        raise ModbenchError(f"{path}: the reference is not valid JSON (nested too deeply)") from None
    if not isinstance(document, dict) or document.get("format") != REFERENCE_FORMAT:
        raise ModbenchError(f"{path}: not a modbench regression reference (format {REFERENCE_FORMAT})")
    budget = document.get("budget")
    if not isinstance(budget, dict):
        raise ModbenchError(f"{path}: budget must be an object of budget fields, got {budget!r}")
    episodes = budget.get("test_episodes")
    if not _is_positive_int(episodes):
        raise ModbenchError(f"{path}: budget.test_episodes must be a positive integer, got {episodes!r}")
    rows = document.get("rows")
    keys = {"scenario", "arm", "quantity", "metric", "value", "low", "high", "n_runs"}
    if not isinstance(rows, list) or not all(isinstance(r, dict) and keys <= set(r) for r in rows):
        raise ModbenchError(f"{path}: rows must be a list of objects with {sorted(keys)}")
    if not rows:
        raise ModbenchError(f"{path}: the reference has no rows: the gate would compare nothing")
    seen: dict[tuple[str, ...], int] = {}
    for i, row in enumerate(rows):
        for key in ROW_KEY:
            if not isinstance(row[key], str) or not row[key]:
                raise ModbenchError(f"{path}: rows[{i}].{key} must be a non-empty string, got {row[key]!r}")
        if row["metric"] not in GATED_METRICS:
            gated = ", ".join(GATED_METRICS)
            raise ModbenchError(
                f"{path}: rows[{i}].metric {row['metric']!r} is not gated (gated: {gated}); "
                "rewrite the reference with --update-reference"
            )
        name = tuple(row[key] for key in ROW_KEY)
        if name in seen:
            raise ModbenchError(
                f"{path}: rows[{i}] repeats rows[{seen[name]}] ({' '.join(name)}): a reference holds one "
                "row per scenario, arm, quantity and metric"
            )
        seen[name] = i
        if not _is_positive_int(row["n_runs"]):
            raise ModbenchError(f"{path}: rows[{i}].n_runs must be a positive integer, got {row['n_runs']!r}")
        for key in ("value", "low", "high"):
            number = row[key]
            if number is None and key != "value":
                continue
            if isinstance(number, bool) or not isinstance(number, int | float) or not math.isfinite(number):
                raise ModbenchError(f"{path}: rows[{i}].{key} must be a finite number, got {number!r}")
        _check_range(path, i, row)
    if matrix is not None and document.get("matrix") != matrix:
        raise ModbenchError(
            f"{path}: this reference is for matrix {document.get('matrix')!r}, not {matrix!r}; "
            f"pass the reference of {matrix!r} or write one with --update-reference"
        )
    return document


def _check_range(path: Path, i: int, row: dict[str, Any]) -> None:
    """Refuse row ``i`` if its value or a bound lies outside its metric's range, or if its bounds
    do not hold its value (``low <= value <= high``), beyond ``ROUNDING``."""
    lowest, highest = METRIC_RANGES[row["metric"]]
    for key in ("value", "low", "high"):
        number = row[key]
        if number is not None and not lowest - ROUNDING <= number <= highest + ROUNDING:
            shown = f"[{lowest:g}, {highest:g}]" if math.isfinite(lowest) else f"at most {highest:g}"
            raise ModbenchError(
                f"{path}: rows[{i}].{key} = {number!r} is outside the range of {row['metric']} ({shown})"
            )
    value, low, high = row["value"], row["low"], row["high"]
    if (low is not None and low > value + ROUNDING) or (high is not None and high < value - ROUNDING):
        raise ModbenchError(
            f"{path}: rows[{i}] has low {low!r}, value {value!r}, high {high!r}: "
            "an interval must hold its value (low <= value <= high)"
        )


def keep_rows(reference: dict[str, Any], field: str, names: list[str], path: Path) -> dict[str, Any]:
    """``reference`` with only the rows whose ``field`` (``scenario`` or ``arm``) is one of
    ``names``; refused with one line when none is left (the gate would compare nothing)."""
    kept = [r for r in reference["rows"] if r[field] in names]
    if not kept:
        raise ModbenchError(
            f"{path}: no reference row has {field} {', '.join(names)}: the gate would compare nothing "
            f"(the reference's {field}s: {', '.join(sorted({r[field] for r in reference['rows']}))})"
        )
    return {**reference, "rows": kept}


def refuse_other_protocol(reference: dict[str, Any], path: Path, manifest: dict[str, Any]) -> None:
    """Refuse, with one line naming the differences, a reference (as ``read_reference`` returns it)
    measured at another protocol than the matrix whose ``manifest`` (``Matrix.manifest()``) it is
    compared with: another budget field, other seeds, or another budget or other seeds of an arm
    (``arm_budget``, ``arm_seeds``: an arm without its own has the matrix's). A metric measured at
    another budget or on other seeds is another measurement, not a reference for this one."""
    seeds = _seed_list(reference.get("seeds"))
    if seeds is None:
        raise ModbenchError(
            f"{path}: seeds must be the list of seeds the reference was measured with, "
            f"got {reference.get('seeds')!r}; "
            "rewrite it with --update-reference"
        )
    own: dict[str, dict[str, Any]] = {}
    for key in ("arm_budget", "arm_seeds"):
        table = reference.get(key, {})
        valid = _budget_record if key == "arm_budget" else _seed_list
        if not isinstance(table, dict) or any(valid(v) is None for v in table.values()):
            raise ModbenchError(f"{path}: {key} must map each arm to its own {key[4:]}, got {table!r}")
        own[key] = table
    budget, run_seeds = manifest.get("budget") or {}, manifest.get("seeds") or []
    differences = _budget_differences("budget", reference["budget"], budget)
    if sorted(seeds) != sorted(run_seeds):
        differences.append(f"seeds {sorted(seeds)} (reference) vs {sorted(run_seeds)}")
    arm_budgets, arm_seeds = manifest.get("arm_budget") or {}, manifest.get("arm_seeds") or {}
    for arm in sorted(set(own["arm_budget"]) | set(arm_budgets)):
        differences += _budget_differences(
            f"arm_budget.{arm}", own["arm_budget"].get(arm, reference["budget"]), arm_budgets.get(arm, budget)
        )
    for arm in sorted(set(own["arm_seeds"]) | set(arm_seeds)):
        ref_arm, run_arm = sorted(own["arm_seeds"].get(arm, seeds)), sorted(arm_seeds.get(arm, run_seeds))
        if ref_arm != run_arm:
            differences.append(f"arm_seeds.{arm} {ref_arm} (reference) vs {run_arm}")
    if differences:
        raise ModbenchError(
            f"{path}: the reference was measured at another protocol than matrix "
            f"{manifest.get('name')!r} runs: {'; '.join(differences)}; "
            "compare at the reference's protocol or rewrite it with --update-reference"
        )


#: a budget field a run records only when it is set, and its value when it is not (``Budget.record``)
UNRECORDED_BUDGET = {"stop_window": 1}


def _budget_differences(where: str, reference: dict[str, Any], measured: dict[str, Any]) -> list[str]:
    """``WHERE.FIELD A (reference) vs B`` for each budget field on which the two budgets differ."""
    ours, theirs = {**UNRECORDED_BUDGET, **reference}, {**UNRECORDED_BUDGET, **measured}
    return [
        f"{where}.{k} {ours.get(k)!r} (reference) vs {theirs.get(k)!r}"
        for k in sorted(set(ours) | set(theirs))
        if ours.get(k) != theirs.get(k)
    ]


def _budget_record(budget: object) -> dict[str, Any] | None:
    return budget if isinstance(budget, dict) else None


def _seed_list(seeds: object) -> list[int] | None:
    """``seeds`` if it is a list of integers (not booleans), else None."""
    if isinstance(seeds, list) and all(_is_int(s) for s in seeds):
        return seeds
    return None


def _is_int(number: object) -> bool:
    return isinstance(number, int) and not isinstance(number, bool)


def _is_positive_int(number: object) -> bool:
    return isinstance(number, int) and not isinstance(number, bool) and number > 0


def compare(reference: dict[str, Any], rows: list[MetricRow]) -> list[GateLine]:
    """Each reference row against its measured row; ``reference`` as ``read_reference`` returns it.
    A reference without rows is refused: a gate that compares nothing passes on nothing."""
    if not reference["rows"]:
        raise ModbenchError("the reference has no rows to compare: the gate would compare nothing")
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
