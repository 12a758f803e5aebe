"""The report of a results folder: one template rendered to a self-contained HTML file and to PDF.

``build_report(results, out)`` reads the folder (``modbench.analysis.results``), measures the trivial
floor of each scenario's target task once (``modbench.analysis.floor``, cached in the results folder's
``floors.json``), computes the metrics, draws the plots (matplotlib/seaborn, embedded as PNG data
URIs: no external resources), renders ``reports/templates/report.html.j2`` (installed as
``modbench.reporting.templates``) and writes ``report.html``, ``report.pdf`` (WeasyPrint, from the same
HTML) and ``metrics.json``.

Per scenario the report has three tables: the arms' own metrics (asymptotic, AUC, the same above
the floor, time to threshold by the running mean of 3 evaluations, by the first crossing, the
Kaplan-Meier median and the seed-mean curve's crossing), every arm against the scenario's DDPG+HER
arm, and every arm that has a twin against its untransferred twin. Each row says which interval
it carries (``modbench.analysis.stats``: range below 5 seeds, 95% CI from 5, none from 1).
"""

from __future__ import annotations

import json
import math
import os
import platform
import shutil
import tempfile
import warnings
from dataclasses import asdict, astuple, dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from modbench.analysis import metrics
from modbench.analysis.claims import Claim, thesis_claims
from modbench.analysis.floor import FLOORS_FILE, Floor, cached_floors
from modbench.analysis.results import (
    ASYMPTOTE_LAST,
    TASK,
    TWIN_SUFFIX,
    ArmCurves,
    ResultSet,
    ScenarioInfo,
    load_result_set,
)
from modbench.analysis.rows import (
    Aggregate,
    MetricRow,
    aggregates,
    find_row,
    handover_rows,
    metric_rows,
    pair_suffix,
)
from modbench.analysis.stats import NO_INTERVAL
from modbench.core.errors import ModbenchError
from modbench.core.files import atomic_write_text, write_json
from modbench.experiments.store import process_running

TEMPLATE = "report.html.j2"
_AT = f"{metrics.THRESHOLD:.0%}"
ARM_COLUMNS = (
    ("asymptotic", "Asymptotic"),
    ("auc", "Area (AUC)"),
    ("asymptotic_above_floor", "Asymptotic above floor"),
    ("auc_above_floor", "AUC above floor"),
    ("ttt_epochs", f"Epochs to {_AT} (mean of {metrics.TTT_WINDOW} evals; restricted mean)"),
    ("ttt_epochs_first_crossing", f"Epochs to {_AT} (first crossing; restricted mean)"),
    ("ttt_km_median_epochs", f"Epochs to {_AT} (Kaplan-Meier median; no interval)"),
    ("ttt_seed_mean_epochs", f"Epoch the seed-mean curve reaches {_AT} (no interval)"),
    ("ttt_env_steps", f"Env steps to {_AT} (mean of {metrics.TTT_WINDOW} evals; restricted mean)"),
)
COMPARISON_COLUMNS = (
    ("jumpstart", "Jumpstart"),
    ("transfer_ratio", "Transfer ratio"),
    ("forward_transfer", "Forward transfer"),
    ("ttt_reduction", f"Reduction in epochs to {_AT}"),
)


@dataclass(frozen=True)
class Outputs:
    html: Path
    pdf: Path
    metrics: Path


def _require_report_packages() -> None:
    missing = []
    for module in ("matplotlib", "seaborn", "jinja2", "weasyprint", "rliable"):
        try:
            __import__(module)
        except ImportError:
            missing.append(module)
    if missing:
        raise ModbenchError(
            f"the report needs {', '.join(missing)}: install them with pip install 'modbench[report]' "
            "(or make install)"
        )


def build_report(results_root: Path, out: Path | None = None) -> Outputs:
    """Write ``report.html``, ``report.pdf`` and ``metrics.json`` for a results folder.

    The three are written as a set: rendered into a temporary folder inside ``out`` (by default
    the results folder), then moved into place one after the other. If anything fails (the PDF,
    say), the output folder keeps its previous files and the temporary folder is removed."""
    _require_report_packages()
    results = load_result_set(results_root)
    if not results.arms and not results.missing:
        raise ModbenchError(f"{results_root}: no run to report on (run 'modbench run' first)")
    out = out or results_root
    out.mkdir(parents=True, exist_ok=True)
    floors = cached_floors([s.target for s in results.scenarios], results.root)
    rows = metric_rows(results, floors={t: f.floor for t, f in floors.items() if f.floor is not None})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # arch's RandomState deprecation, inside rliable
        aggregate = aggregates(results)
    claims = thesis_claims(results, rows)
    context = _context(results, rows, aggregate, claims, floors)
    html = _render(context)
    outputs = Outputs(out / "report.html", out / "report.pdf", out / "metrics.json")
    _remove_stale_staging(out)
    staging = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{os.getpid()}-", suffix=".tmp", dir=out))
    try:
        staged = Outputs(*(staging / path.name for path in (outputs.html, outputs.pdf, outputs.metrics)))
        atomic_write_text(staged.html, html)
        write_json(
            staged.metrics,
            {
                "matrix": results.name,
                "rows": [r.record() for r in rows],
                "floors": [
                    {**asdict(f), "scenarios": [s.name for s in results.scenarios if s.target == t]}
                    for t, f in floors.items()
                ],
                "aggregates": [asdict(a) for a in aggregate],
                "handovers": [asdict(h) for h in handover_rows(results)],
                "claims": [asdict(c) for c in claims],
                "missing_runs": [asdict(m) for m in results.missing],
                "notes": results.notes,
            },
        )
        _write_pdf(html, staged.pdf)
        for source, target in zip(astuple(staged), astuple(outputs), strict=True):
            os.replace(source, target)  # all three rendered: in place in a row
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return outputs


#: Temporary folder of a report being written: ``.report-PID-XXXX.tmp`` inside the output folder.
STAGING_PREFIX = ".report-"


def _remove_stale_staging(out: Path) -> None:
    """Remove the temporary folders that reports killed part-way left in ``out`` (their writer's
    PID is no longer running); those of a report being written meanwhile stay."""
    for folder in out.glob(f"{STAGING_PREFIX}*.tmp"):
        pid = folder.name.removeprefix(STAGING_PREFIX).split("-", 1)[0]
        if folder.is_dir() and not folder.is_symlink() and pid.isdigit() and not process_running(int(pid)):
            shutil.rmtree(folder, ignore_errors=True)


def _render(context: dict[str, Any]) -> str:
    import jinja2

    template_text = (
        resources.files("modbench.reporting.templates").joinpath(TEMPLATE).read_text(encoding="utf-8")
    )
    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined)
    return env.from_string(template_text).render(**context)


def _write_pdf(html: str, path: Path) -> None:
    import logging

    import weasyprint

    logging.getLogger("weasyprint").setLevel(logging.ERROR)
    logging.getLogger("fontTools").setLevel(logging.ERROR)
    pdf = weasyprint.HTML(string=html).write_pdf()
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(pdf)
    tmp.replace(path)


# --- the template's context ------------------------------------------------------------------------


def _fmt(value: float | None, metric: str) -> str:
    if value is None or not math.isfinite(value):
        return "—"
    if metric.startswith("ttt_env_steps"):
        return f"{value:,.0f}"
    if metric.startswith("ttt_reduction"):
        return f"{value:.0%}"
    if metric.startswith("ttt_"):
        return f"{value:.1f}"
    return f"{value:.2f}"


def _cell(row: MetricRow | None) -> dict[str, str]:
    if row is None:
        return {"value": "", "interval": "", "note": ""}
    interval = ""
    if math.isfinite(row.low) and math.isfinite(row.high):
        interval = f"[{_fmt(row.low, row.metric)}, {_fmt(row.high, row.metric)}]"
    value = _fmt(row.value, row.metric)
    if row.n_censored and row.metric in ("ttt_epochs", "ttt_env_steps", "ttt_epochs_first_crossing"):
        value = f"≥ {value}"  # a restricted mean with censored runs: the mean time is at least this
    return {"value": value, "interval": interval, "note": row.note}


def _table_row(
    results: ResultSet,
    arm: ArmCurves,
    quantity: str,
    rows: dict[str, MetricRow],
    columns: list[str],
    **extra: Any,
) -> dict[str, Any]:
    first = next(rows[m] for m in columns if m in rows)
    return {
        "arm": arm.arm,
        "quantity": "task success" if quantity == TASK else f"module {quantity}",
        "n": f"{first.n_runs} vs {first.n_reference}"
        if first.against
        else f"{first.n_runs}/{len(results.expected_seeds) or first.n_runs}",
        "interval": first.interval_label or NO_INTERVAL,
        "cells": [_cell(rows.get(m)) for m in columns],
        **extra,
    }


def _metric_tables(results: ResultSet, rows: list[MetricRow], scenario: ScenarioInfo) -> dict[str, Any]:
    """The scenario's tables: each arm's own metrics, against the reference arm (DDPG+HER unless the
    scenario names another), against its twin, and the pairs the scenario declares (``compare``)."""
    own, reference, twin, pairs = [], [], [], []
    arm_metrics = [m for m, _ in ARM_COLUMNS]
    comparisons = [m for m, _ in COMPARISON_COLUMNS]
    twin_metrics = [f"{m}{TWIN_SUFFIX}" for m in comparisons]
    for arm_name, _ in scenario.arms:
        arm = results.arm(scenario.name, arm_name)
        if arm is None:
            continue
        for quantity in (TASK, *arm.modules):
            by_metric = {
                r.metric: r
                for r in rows
                if (r.scenario, r.arm, r.quantity) == (scenario.name, arm_name, quantity)
            }
            own.append(
                _table_row(
                    results, arm, quantity, by_metric, arm_metrics, reference=arm_name == scenario.reference
                )
            )
            if any(m in by_metric for m in comparisons):
                reference.append(_table_row(results, arm, quantity, by_metric, comparisons))
            if any(m in by_metric for m in twin_metrics):
                against = by_metric[next(m for m in twin_metrics if m in by_metric)].against
                twin.append(_table_row(results, arm, quantity, by_metric, twin_metrics, twin=against))
            for against in (b for a, b in scenario.compare if a == arm_name):
                pair_metrics = [f"{m}{pair_suffix(against)}" for m in comparisons]
                if any(m in by_metric for m in pair_metrics):
                    pairs.append(_table_row(results, arm, quantity, by_metric, pair_metrics, twin=against))
    return {"own": own, "reference": reference, "twin": twin, "pairs": pairs}


def _floor_text(floor: Floor | None) -> str:
    if floor is None:
        return "not measured"
    if floor.floor is None:
        return f"not measured ({floor.error})"
    solved = round(floor.floor * floor.resets)
    return (
        f"{floor.floor:.3f}: {solved} of {floor.resets} seeded resets (seed {floor.seed}) already solved "
        f"before acting (resets for this simulator: {floor.resets}; cached in {FLOORS_FILE})"
    )


def _budgets(results: ResultSet, scenario: str, arms: list[str]) -> list[dict[str, str]]:
    """Per arm: target-task env steps (equal for every arm of a matrix) and source pre-training steps."""
    out = []
    for name in arms:
        arm = results.arm(scenario, name)
        assert arm is not None
        pre = sorted(set(arm.pretraining_steps.tolist()))  # one value, or the range across seeds
        out.append(
            {
                "arm": name,
                "agent": arm.agent,
                "seeds": ", ".join(map(str, arm.seeds)),
                "target_steps": f"{arm.env_steps[-1]:,.0f}",
                "pretraining_steps": "—"
                if pre == [0]
                else " to ".join(f"{p:,}" for p in dict.fromkeys((pre[0], pre[-1]))),
                "wall_s": f"{arm.wall_s.mean():,.0f}",
            }
        )
    return out


def _context(
    results: ResultSet,
    rows: list[MetricRow],
    aggregate: list[Aggregate],
    claims: list[Claim],
    floors: dict[str, Floor],
) -> dict[str, Any]:
    from modbench.reporting import plots
    from modbench.reporting.filmstrip import filmstrips

    firsts = {
        (s.name, a): arm.run_dirs[0]
        for s in results.scenarios
        for a, _ in s.arms
        if (arm := results.arm(s.name, a)) is not None and arm.run_dirs
    }
    strips = filmstrips(list(firsts.values())) if firsts else {}
    scenarios = []
    for scenario in results.scenarios:
        present = [a for a, _ in scenario.arms if results.arm(scenario.name, a) is not None]
        floor = floors.get(scenario.target)
        value = floor.floor if floor is not None else None
        scenarios.append(
            {
                "name": scenario.name,
                "description": scenario.description,
                "target": scenario.target,
                "reference": scenario.reference or "none (no DDPG+HER arm: no transfer metrics)",
                "reference_kind": "the reference arm" if scenario.declared_reference else "DDPG+HER",
                "twins": scenario.twins,
                "floor": _floor_text(floor),
                "curves": plots.scenario_curves(results, scenario.name, present, value) if present else None,
                "tables": _metric_tables(results, rows, scenario),
                "budgets": _budgets(results, scenario.name, present),
                "handovers": _handovers(results, rows, scenario.name),
                "missing": [m for m in results.missing if m.scenario == scenario.name],
                "filmstrips": [
                    {
                        "arm": a,
                        "image": strips[firsts[scenario.name, a]].image,
                        "note": strips[firsts[scenario.name, a]].note,
                    }
                    for a in present
                    if (scenario.name, a) in firsts
                ],  # fmt: skip
            }
        )
    return {
        "title": f"modbench report — {results.name}",
        "results": results,
        "root": str(results.root),
        "description": results.description,
        "scenarios": scenarios,
        "arm_columns": [label for _, label in ARM_COLUMNS],
        "comparison_columns": [label for _, label in COMPARISON_COLUMNS],
        "window": metrics.TTT_WINDOW,
        "missing": results.missing,
        "expected_runs": sum(len(a.seeds) for a in results.arms.values()) + len(results.missing),
        "notes": results.notes,
        "claims": claims,
        "aggregates": aggregate,
        "aggregate_plot": plots.aggregate_plot(aggregate) if aggregate else None,
        "similarity": plots.similarity_heatmap(results),
        "provenance": _provenance(results),
        "threshold": f"{metrics.THRESHOLD:.0%}",
        "last": ASYMPTOTE_LAST,
    }


def _interval_text(stats: tuple[float, float, float]) -> str:
    value, low, high = stats
    if not math.isfinite(value):
        return "—"
    return (
        f"{value:.2f}"
        if not (math.isfinite(low) and math.isfinite(high))
        else f"{value:.2f} [{low:.2f}, {high:.2f}]"
    )


def _handovers(results: ResultSet, rows: list[MetricRow], scenario: str) -> list[dict[str, Any]]:
    out = []
    for h in handover_rows(results):
        if h.scenario != scenario:
            continue
        task = find_row(rows, scenario, h.arm, TASK, "asymptotic")
        handed = h.handover_last[0]
        given = f"{task.value / handed:.2f}" if task is not None and handed > 0 else "—"
        cells = [
            _interval_text(x) for x in (h.handover_first, h.handover_last, h.behind_first, h.behind_last)
        ]
        out.append({"arm": h.arm, "module": h.module, "interval": h.interval_label, "cells": [*cells, given]})
    return out


def _provenance(results: ResultSet) -> list[tuple[str, str]]:
    def distinct(values: list[Any]) -> str:
        shown = list(
            dict.fromkeys(json.dumps(v, sort_keys=True) if isinstance(v, dict) else str(v) for v in values)
        )
        return "; ".join(shown) if shown else "unknown"

    prov = results.provenance
    packages: dict[str, list[str]] = {}
    for p in prov:
        for name, version in (p.get("packages") or {}).items():
            packages.setdefault(name, []).append(str(version))
    wall = sum(float(a.wall_s.sum()) for a in results.arms.values())
    budget = results.budget
    items = [
        ("matrix (profile)", results.name),
        ("results folder", str(results.root)),
        ("seeds", ", ".join(map(str, results.expected_seeds))),
        ("budget", ", ".join(f"{k} {v}" for k, v in budget.items())),
        (
            "protocol",
            f"epoch = {budget.get('cycles', '?')} cycles x {budget.get('rollouts_per_cycle', '?')} "
            f"rollouts x {budget.get('workers_equivalent', 1)} worker(s)-equivalent, "
            f"{budget.get('updates_per_cycle', '?')} updates per cycle, "
            f"{budget.get('test_episodes', '?')} test episodes",
        ),
        (
            "runs",
            f"{sum(len(a.seeds) for a in results.arms.values())} finished, {len(results.missing)} missing",
        ),
        ("git commit", distinct([(p.get("git") or {}).get("commit") for p in prov])),
        ("uncommitted changes", distinct([(p.get("git") or {}).get("dirty") for p in prov])),
        (
            "machine",
            distinct([f"{p.get('machine')}, {p.get('cpu_count')} CPUs, {p.get('platform')}" for p in prov]),
        ),
        ("python", distinct([p.get("python") for p in prov])),
        ("torch threads per run", distinct([p.get("torch_threads") for p in prov])),
        ("training wall time (sum over runs)", f"{wall:,.0f} s ({wall / 3600:.2f} h)"),
        ("report rendered on", f"{platform.node()} ({platform.platform()})"),
    ]
    items += [(f"package {name}", distinct(v)) for name, v in sorted(packages.items())]
    return items
