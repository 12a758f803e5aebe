"""The report of a results folder: one template rendered to a self-contained HTML file and to PDF.

``build_report(results, out)`` reads the folder (``modbench.analysis.results``), the trivial floor
of each scenario's target task and the module similarity that the runner measured into it
(``floors.json``, ``similarity.json``: ``modbench.experiments.floors``, ``.similarities``), computes
the metrics, draws the plots (matplotlib/seaborn, embedded as PNG data URIs: no external
resources), renders ``reports/templates/report.html.j2`` (installed as
``modbench.reporting.templates``) and writes ``report.html``, ``report.pdf`` (WeasyPrint, from the same
HTML), ``metrics.json`` and ``tables.md`` (the task-level tables in Markdown).

Per scenario the report has a table of each run's own task-level numbers, then three tables of
metrics: the arms' own (asymptotic, AUC, the same above the floor, time to threshold by the
running mean of 3 evaluations, by the first crossing, the Kaplan-Meier median and the seed-mean
curve's crossing), every arm against the scenario's DDPG+HER arm, and every arm that has a twin
against its untransferred twin. Each row says which interval it carries
(``modbench.analysis.stats``: range below 5 seeds, 95% CI from 5, none from 1).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import warnings
from dataclasses import asdict, astuple, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from modbench.analysis import metrics
from modbench.analysis.aggregate_table import Aggregate, aggregates
from modbench.analysis.claims import Claim, thesis_claims
from modbench.analysis.decision_table import DecisionRow, decision_rows
from modbench.analysis.handover_table import handover_rows
from modbench.analysis.metric_table import MetricRow, metric_rows
from modbench.analysis.replay import (
    ReplayedFolder,
    ReplayRow,
    answer,
    answer_arms,
    replay_rows,
    replayed_folder,
)
from modbench.analysis.results import (
    ASYMPTOTE_LAST,
    ResultSet,
    load_result_set,
)
from modbench.analysis.run_table import RunRow, run_rows
from modbench.core.errors import ModbenchError
from modbench.core.files import atomic_write_text, write_json
from modbench.experiments.filmstrip import recorded_filmstrip
from modbench.experiments.floors import Floor, recorded_floors
from modbench.experiments.lock import process_running
from modbench.reporting import tables

TEMPLATE = "report.html.j2"


@dataclass(frozen=True)
class Outputs:
    html: Path
    pdf: Path
    metrics: Path
    tables: Path  # the runs' and the arms' task-level numbers in Markdown, to paste into a README


@dataclass(frozen=True)
class Measured:
    """Everything the report shows of a result set, before any of it is drawn."""

    results: ResultSet
    floors: dict[str, Floor]
    rows: list[MetricRow]
    runs: list[RunRow]
    aggregates: list[Aggregate]
    claims: list[Claim]
    decisions: list[DecisionRow]
    replays: list[ReplayRow] = field(default_factory=list)  # each run against the run it replays
    replayed: list[ReplayedFolder] = field(default_factory=list)

    def markdown(self) -> str:
        """The content of ``tables.md`` (``tables.markdown``)."""
        text = tables.markdown(self.results, self.rows, self.runs, self.decisions, self.claims)
        if not self.replays:
            return text
        return tables.replay_markdown(self.replays, answer_arms(self.replayed), answer(self.replayed)) + text

    def record(self) -> dict[str, Any]:
        """The content of ``metrics.json``."""
        return {
            "matrix": self.results.name,
            "rows": [r.record() for r in self.rows],
            "runs": [r.record() for r in self.runs],
            "floors": [
                {**asdict(f), "scenarios": [s.name for s in self.results.scenarios if s.target == t]}
                for t, f in self.floors.items()
            ],
            "aggregates": [asdict(a) for a in self.aggregates],
            "handovers": [asdict(h) for h in handover_rows(self.results)],
            "claims": [asdict(c) for c in self.claims],
            "decisions": [asdict(d) for d in self.decisions],
            "missing_runs": [asdict(m) for m in self.results.missing],
            "notes": self.results.notes,
            **({"replays": [asdict(r) for r in self.replays]} if self.replays else {}),
            **({"replayed": [asdict(f) for f in self.replayed]} if self.replayed else {}),
        }


def measure(results: ResultSet) -> Measured:
    """The floors (as the runner measured them into the results folder's ``floors.json``), the
    metric rows, the per-run rows, the aggregates and the thesis claims; for runs that replay
    committed ones, each against its original and the answer of the replayed folders."""
    floors = recorded_floors([s.target for s in results.scenarios], results.root)
    rows = metric_rows(results, floors={t: f.floor for t, f in floors.items() if f.floor is not None})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # arch's RandomState deprecation, inside rliable
        aggregate = aggregates(results)
    claims = thesis_claims(results, rows)
    replays, replayed = [], []
    if results.replays:
        run_dirs = [d for arm in results.arms.values() for d in arm.run_dirs]
        replays = replay_rows(run_dirs, list(results.replays))
        replayed = [replayed_folder(folder) for folder in results.replays]
    return Measured(
        results, floors, rows, run_rows(results), aggregate, claims, decision_rows(results), replays, replayed
    )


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
    """Write ``report.html``, ``report.pdf``, ``metrics.json`` and ``tables.md`` for a results folder.

    The four are written as a set: rendered into a temporary folder inside ``out`` (by default
    the results folder), then moved into place one after the other. If anything fails (the PDF,
    say), the output folder keeps its previous files and the temporary folder is removed.

    Where the folder's runs replay committed runs (a matrix's ``replays``), the full report of
    each replayed folder is written too, into ``out/replayed/NAME/``, its replayed runs named at
    its top with their verdicts."""
    _require_report_packages()
    results = load_result_set(results_root)
    if not results.arms and not results.missing:
        raise ModbenchError(f"{results_root}: no run to report on (run 'modbench run' first)")
    out = out or results_root
    measured = measure(results)
    outputs = _write(measured, out)
    for folder in measured.replayed:
        replayed = load_result_set(Path(folder.root))
        replayed.notes[:0] = [
            f"Replayed by {results_root}: {r.original.rsplit('/', 1)[-1]} — {r.verdict} over its first "
            f"{r.evaluations} evaluations ({r.explanation})"
            for r in measured.replays
            if Path(r.original).parent == Path(folder.root)
        ]  # fmt: skip
        _write(measure(replayed), out / REPLAYED / folder.name)
    return outputs


REPLAYED = "replayed"  # beside a replay's report: the full reports of the folders it replays


def _write(measured: Measured, out: Path) -> Outputs:
    """Render ``measured`` and write its four files into ``out`` as a set."""
    out.mkdir(parents=True, exist_ok=True)
    html = _render(_context(measured))
    outputs = Outputs(out / "report.html", out / "report.pdf", out / "metrics.json", out / "tables.md")
    _remove_stale_staging(out)
    staging = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{os.getpid()}-", suffix=".tmp", dir=out))
    try:
        staged = Outputs(*(staging / path.name for path in astuple(outputs)))
        atomic_write_text(staged.html, html)
        write_json(staged.metrics, measured.record())
        atomic_write_text(staged.tables, measured.markdown())
        _write_pdf(html, staged.pdf)
        for source, target in zip(astuple(staged), astuple(outputs), strict=True):
            os.replace(source, target)  # all four written: in place in a row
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


def _context(measured: Measured) -> dict[str, Any]:
    from modbench.reporting import plots

    results, rows, aggregate, floors = measured.results, measured.rows, measured.aggregates, measured.floors
    firsts = {
        (s.name, a): arm.run_dirs[0]
        for s in results.scenarios
        for a, _ in s.arms
        if (arm := results.arm(s.name, a)) is not None and arm.run_dirs
    }
    strips = {run_dir: recorded_filmstrip(run_dir) for run_dir in firsts.values()}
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
                "floor": tables.floor_text(floor),
                "floor_short": f"{value:.3f}" if value is not None else "not measured",
                "curves": plots.scenario_curves(results, scenario.name, present, value) if present else None,
                "tables": tables.metric_tables(results, rows, scenario),
                "headline": tables.headline(results, rows, measured.decisions, scenario),
                "claims": tables.scenario_claims(measured.claims, scenario),
                "forest": plots.reduction_forest(rows, scenario.name),
                "protocol": tables.protocol(results, scenario.name, present),
                "interval_kind": tables.interval_kinds(rows, scenario.name),
                "budgets": tables.budgets(results, scenario.name, present),
                "runs": tables.run_table(measured.runs, scenario.name),
                "run_columns": tables.run_columns([r for r in measured.runs if r.scenario == scenario.name]),
                "where": tables.where_table(results, scenario.name),
                "handovers": tables.handovers(results, rows, scenario.name),
                "decisions": tables.decision_table(measured.decisions, scenario.name),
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
        "arm_columns": [label for _, label in tables.ARM_COLUMNS],
        "where_columns": tables.WHERE_COLUMNS,
        "comparison_columns": [label for _, label in tables.COMPARISON_COLUMNS],
        "window": metrics.TTT_WINDOW,
        "missing": results.missing,
        "expected_runs": sum(len(a.seeds) for a in results.arms.values()) + len(results.missing),
        "notes": results.notes,
        "claims": measured.claims,
        "aggregates": aggregate,
        "aggregate_plot": plots.aggregate_plot(aggregate) if aggregate else None,
        "similarity": plots.similarity_heatmap(results),
        "provenance": tables.provenance(results),
        "threshold": f"{metrics.THRESHOLD:.0%}",
        "decision_columns": tables.DECISION_COLUMNS,
        "decision_rule": tables.DECISION_RULE,
        "last": ASYMPTOTE_LAST,
        "replays": tables.replay_table(measured.replays),
        "replay_columns": tables.REPLAY_COLUMNS,
        "replay_plot": plots.replay_curves(measured.replays) if measured.replays else None,
        "replayed": [{"folder": f, "report": f"{REPLAYED}/{f.name}/report.html"} for f in measured.replayed],
        "answer": answer(measured.replayed),
        "answer_arms": answer_arms(measured.replayed),
        "answer_arm_columns": tables.ANSWER_ARM_COLUMNS,
        "answer_columns": tables.ANSWER_COLUMNS,
        "headline_columns": tables.HEADLINE_COLUMNS,
    }
