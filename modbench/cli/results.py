"""``modbench report`` and ``modbench regress`` (the CI gate)."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path
from typing import Any

from modbench.cli.args import (
    add_command,
    add_plugin_argument,
    add_runner_arguments,
    print_table,
)
from modbench.cli.runs import run_with_progress


def cmd_report(args: argparse.Namespace) -> int:
    """write report.html, report.pdf, metrics.json and tables.md for a results folder

    Compute the transfer metrics (jumpstart, asymptotic performance, area under the success curve,
    transfer ratio, forward transfer, time to 60% success and its reduction, per task and per module,
    each with its interval over seeds: the range from 2 to 4 seeds, a 95% bootstrap interval from 5,
    none from 1; every figure from each run's own evaluations; IQM and probability of improvement
    across scenarios; the sequential decision over seeds of each scenario's pairs) and render
    them, with the learning curves, the thesis' claims and the provenance, into one self-contained HTML
    file and the same content as PDF. tables.md holds each run's and each arm's task-level numbers
    in Markdown, to paste into a README or a paper.
    """
    from modbench.reporting.build import build_report

    outputs = build_report(Path(args.results), Path(args.out) if args.out else None)
    print(f"report: {outputs.html}\nreport: {outputs.pdf}")
    print(f"metrics: {outputs.metrics}\ntables: {outputs.tables}")
    return 0


def cmd_regress(args: argparse.Namespace) -> int:
    """CI gate: run (or reuse) a profile and compare its transfer metrics with a reference

    Run the profile's matrix (finished runs are reused), compute its transfer metrics and compare each
    with the committed reference: a metric regresses when it falls below the reference value by more than
    its tolerance, the largest of the reference's lower half-interval, 0.05, and two standard errors of
    the difference of two success rates measured on the reference's test episodes (what another CPU's
    rounding alone can move). Exits 1 on a regression or a missing run. A reference that would let
    anything pass (no rows, or none left by --scenarios / --arms; a value or bound outside its
    metric's range; a row of the wrong type or repeated; another budget or other seeds than the
    profile's) is refused with one line, exit 2, before anything runs.
    """
    from modbench.analysis.metric_table import metric_rows
    from modbench.analysis.regress import (
        compare,
        read_reference,
        reference_document,
        refuse_other_protocol,
    )
    from modbench.analysis.results import load_result_set
    from modbench.core.files import write_json
    from modbench.experiments.matrix import load_matrix

    reference_path = Path(args.reference)
    matrix = load_matrix(args.profile)
    # a bad reference, one of another protocol, or one with nothing left to compare is refused
    # before anything runs
    reference = None if args.update_reference else read_reference(reference_path, matrix.name)
    if reference is not None:
        refuse_other_protocol(reference, reference_path, matrix.manifest())
    if args.scenarios:
        matrix = matrix.with_scenarios(args.scenarios)
        reference = _keep_rows(reference, "scenario", args.scenarios, reference_path)
    if args.arms:
        matrix = matrix.with_arms(args.arms)
        reference = _keep_rows(reference, "arm", args.arms, reference_path)
    if args.without_transfer:
        matrix = matrix.without_transfer()
    suffix = "-without-transfer" if args.without_transfer else ""
    results = Path(args.results or f"results/{matrix.name}{suffix}")
    run_with_progress(matrix, results, args)
    result_set = load_result_set(results)
    rows = metric_rows(result_set)
    if result_set.missing:
        for m in result_set.missing:
            print(f"  missing run {m.key}: {m.reason}")
        print(f"regress: FAILED: {len(result_set.missing)} run(s) missing; rerun to complete them")
        return 1
    if args.update_reference:
        command = "modbench " + shlex.join(args.argv)
        write_json(reference_path, reference_document(rows, result_set, command))
        print(f"regress: wrote the reference {reference_path} ({results})")
        return 0
    assert reference is not None
    lines = compare(reference, rows)
    print_table(
        ("scenario", "arm", "quantity", "metric", "reference [interval]", "tolerance", "measured", "status"),
        [
            (g.scenario, g.arm, g.quantity, g.metric, f"{g.reference:.3f} [{g.low:.3f}, {g.high:.3f}]",
             f"{g.tolerance:.3f}", "—" if g.measured is None else f"{g.measured:.3f}", g.status)
            for g in lines
        ],
    )  # fmt: skip
    bad = [g for g in lines if g.status in ("REGRESSED", "missing")]
    if bad:
        names = sorted({f"{g.metric} ({g.scenario} {g.arm} {g.quantity})" for g in bad})
        print(f"regress: FAILED: {len(bad)} of {len(lines)} metric(s) regressed: {', '.join(names)}")
        return 1
    print(f"regress: passed: {len(lines)} metric(s) within tolerance of {reference_path}")
    return 0


def _keep_rows(
    reference: dict[str, Any] | None, field: str, names: list[str], path: Path
) -> dict[str, Any] | None:
    """The reference with only the rows whose ``field`` is one of ``names`` (None stays None);
    refused with one line when none is left (``modbench.analysis.regress.keep_rows``)."""
    from modbench.analysis.regress import keep_rows

    if reference is None:
        return None
    kept = keep_rows(reference, field, names, path)
    print(
        f"regress: comparing the {len(kept['rows'])} reference metric(s) of {field}s {', '.join(names)} only"
    )
    return kept


def add_parsers(sub: Any) -> None:
    """Add the report, regress commands to the subparsers ``sub``."""
    p = add_command(sub, "report", cmd_report)
    p.add_argument("results", help="results folder written by 'modbench run' (e.g. results/smoke)")
    p.add_argument("--out", help="folder of the report files (default: the results folder)")
    add_plugin_argument(p)  # a run's task from a plugin: its modules and episode length

    p = add_command(sub, "regress", cmd_regress)
    p.add_argument("--profile", default="ci", help="matrix profile or file (default ci)")
    p.add_argument("--reference", required=True, help="reference JSON, e.g. reports/reference/gate/ci.json")
    p.add_argument(
        "--results", help="results folder (default results/PROFILE, or results/PROFILE-without-transfer)"
    )
    p.add_argument(
        "--update-reference", action="store_true",
        help="write the measured metrics as the new reference (with this command) instead of comparing",
    )  # fmt: skip
    p.add_argument(
        "--scenarios", nargs="+", metavar="SCENARIO",
        help="run and compare only these scenarios of the profile (default: all of them)",
    )  # fmt: skip
    p.add_argument(
        "--arms", nargs="+", metavar="ARM",
        help="run and compare only these arms of the profile (default: all of them)",
    )  # fmt: skip
    p.add_argument(
        "--without-transfer", action="store_true",
        help="run every mddpg arm with transfer none and no sources (the gate must then fail)",
    )  # fmt: skip
    add_runner_arguments(p)
