"""The report's tables as the template receives them: each arm's metrics, the comparisons, the
hand-overs, the budgets and the provenance, formatted (values, intervals, censoring marks)."""

from __future__ import annotations

import json
import math
import platform
from pathlib import Path
from typing import Any

from modbench.analysis import metrics
from modbench.analysis.claims import Claim
from modbench.analysis.decision_table import MAX_INTERIMS, SEEDS_PER_INTERIM, DecisionRow
from modbench.analysis.handover_table import handover_rows
from modbench.analysis.measures import decomposition_label, unmatched_modules, window_span
from modbench.analysis.metric_table import MetricRow, find_row, pair_suffix
from modbench.analysis.replay import NO_ORIGINAL, ReplayRow
from modbench.analysis.results import TASK, TWIN_SUFFIX, ArmCurves, ResultSet, ScenarioInfo
from modbench.analysis.run_table import RunRow
from modbench.analysis.stats import NO_INTERVAL
from modbench.core.budget import Budget
from modbench.core.provenance import cpu_label, short_commit
from modbench.experiments.floors import FLOORS_FILE, Floor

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


def fmt(value: float | None, metric: str) -> str:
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
        interval = f"[{fmt(row.low, row.metric)}, {fmt(row.high, row.metric)}]"
    value = fmt(row.value, row.metric)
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


def metric_tables(results: ResultSet, rows: list[MetricRow], scenario: ScenarioInfo) -> dict[str, Any]:
    """The scenario's tables: each arm's own metrics, against the reference arm (DDPG+HER unless the
    scenario names another), against its twin, and the pairs the scenario declares (``compare``);
    ``unmatched``: the modules of an arm that the arm it is compared with does not have (another
    decomposition, or another module set), which no comparison row covers."""
    own, reference, twin, pairs = [], [], [], []
    unmatched = []
    arm_metrics = [m for m, _ in ARM_COLUMNS]
    comparisons = [m for m, _ in COMPARISON_COLUMNS]
    twin_metrics = [f"{m}{TWIN_SUFFIX}" for m in comparisons]
    for arm_name, _ in scenario.arms:
        arm = results.arm(scenario.name, arm_name)
        if arm is None:
            continue
        partners = [
            scenario.reference,
            scenario.twins.get(arm_name),
            *(b for a, b in scenario.compare if a == arm_name),
        ]
        for other in dict.fromkeys(p for p in partners if p and p != arm_name):
            partner = results.arm(scenario.name, other)
            if partner is None:
                continue
            for module in unmatched_modules(arm, partner):
                unmatched.append(
                    {"arm": arm_name, "module": module, "against": other,
                     "note": f"{other} has no module {module} of decomposition {decomposition_label(arm)} "
                             f"(its decomposition: {decomposition_label(partner)}): not compared"}
                )  # fmt: skip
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
    tables = {"own": own, "reference": reference, "twin": twin, "pairs": pairs}
    return {**tables, "footnotes": {name: footnote(table) for name, table in tables.items()},
            "unmatched": unmatched}  # fmt: skip


HEADLINE_COLUMNS = (
    "Arm", "Seeds", f"Task success (mean of its last {metrics.TTT_WINDOW} evaluations)",
    f"Epochs to {_AT}", "Reduction vs the reference", "Reduction vs its twin",
    "Decision over seeds (vs the reference and the twin)",
)  # fmt: skip


def headline(
    results: ResultSet, rows: list[MetricRow], decisions: list[DecisionRow], scenario: ScenarioInfo
) -> dict[str, Any]:
    """The few numbers a reader comes for, one row per arm (``HEADLINE_COLUMNS``): each cell its
    value, interval and mark; the marks' notes once, beneath (``footnote``)."""
    table = []
    for arm_name, _ in scenario.arms:
        arm = results.arm(scenario.name, arm_name)
        if arm is None:
            continue
        twin = scenario.twins.get(arm_name)
        cells = [
            _cell(find_row(rows, scenario.name, arm_name, TASK, metric))
            for metric in ("asymptotic", "ttt_epochs", "ttt_reduction", f"ttt_reduction{TWIN_SUFFIX}")
        ]
        if arm_name == scenario.reference:
            cells[2] = {"value": "(the reference)", "interval": "", "note": ""}
        pairs = [d for d in decisions if d.scenario == scenario.name and d.first == arm_name
                 and d.second in (scenario.reference, twin)]  # fmt: skip
        states = [d.verdict if d.status == "decided" else "continue" for d in pairs]
        if len(set(states)) == 1:
            decided = states[0] if len(pairs) > 1 else f"{states[0]} vs {pairs[0].second}"
        else:
            decided = "; ".join(f"{state} vs {d.second}" for state, d in zip(states, pairs, strict=True))
        seeds = f"{len(arm.seeds)}/{len(results.expected_seeds) or len(arm.seeds)}"
        table.append(
            {
                "arm": arm_name,
                "reference": arm_name == scenario.reference,
                "seeds": seeds,
                "cells": cells,
                "decision": decided or "—",
            }  # fmt: skip
        )
    return {"rows": table, "footnotes": footnote(table)}


def scenario_claims(claims: list[Claim], scenario: ScenarioInfo) -> list[Claim]:
    """The thesis claims about the thesis scenario that ``scenario`` stands for ("Scenario N ...")."""
    if scenario.thesis is None:
        return []
    return [c for c in claims if c.claim.startswith(f"Scenario {scenario.thesis.scenario}")]


def protocol(results: ResultSet, scenario: str, arms: list[str]) -> str:
    """The scenario's protocol in a few words: the thesis-epoch shape, test episodes, stop rule, caps."""
    budget = results.budget
    caps = sorted({int(arm.epochs[-1]) for a in arms if (arm := results.arm(scenario, a)) is not None})
    parts = [
        f"{budget.get('cycles', '?')} cycles x {budget.get('rollouts_per_cycle', '?')} episodes x "
        f"{budget.get('updates_per_cycle', '?')} updates an epoch",
        f"{budget.get('test_episodes', '?')} test episodes an evaluation",
    ]
    stop = Budget.from_record(budget)  # checked when the results were read
    if stop.stop_at_success is not None:
        parts.append(f"stop at a mean of {stop.stop_window} evaluations >= {stop.stop_at_success:.0%}")
    parts.append(f"cap{'s' if len(caps) > 1 else ''} {', '.join(map(str, caps))} epochs")
    return "; ".join(parts)


def interval_kinds(rows: list[MetricRow], scenario: str) -> str:
    """The kinds of interval the scenario's task rows carry ("range (n=3)", ...), once each."""
    kinds = dict.fromkeys(r.interval_label for r in rows if r.scenario == scenario and r.quantity == TASK)
    return ", ".join(k for k in kinds if k) or NO_INTERVAL


MARKS = "abcdefghijklmnopqrstuvwxyz"


def footnote(table: list[dict[str, Any]]) -> list[tuple[str, str]]:
    """Give each distinct cell note of ``table`` a mark (``cell["mark"]``: a, b, ...), so that a
    cell holds its number, its interval and a mark, and the note is said once beneath the table;
    the ``(mark, note)`` pairs in the order they first appear."""
    marks: dict[str, str] = {}
    for row in table:
        for cell in row["cells"]:
            note = cell.get("note", "")
            if note and note not in marks:
                marks[note] = MARKS[len(marks) % len(MARKS)] * (1 + len(marks) // len(MARKS))
            cell["mark"] = marks.get(note, "")
    return [(mark, note) for note, mark in marks.items()]


def run_columns(runs: list[RunRow]) -> tuple[str, ...]:
    """The run table's header; its success column says how many own evaluations it averages."""
    k = window_span(len(r.last_evaluations) for r in runs)
    return (
        "Arm", "Seed", f"Task success, mean of its own last {k} evaluations", "Those evaluations",
        f"Epochs to {_AT} (mean of {metrics.TTT_WINDOW} evals)", "Epochs run", "Target-task env steps",
        f"Wall to {_AT} (one core; its end if not reached)", "Wall",
    )  # fmt: skip


def _minutes(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 600 else f"{seconds / 60:.0f} min"


def run_table(runs: list[RunRow], scenario: str) -> list[list[str]]:
    """The cells of each run of ``scenario``: what its arm's task-level rows pool over seeds."""
    out = []
    for run in (r for r in runs if r.scenario == scenario):
        reached = math.isfinite(run.ttt_epochs)
        stop = f" (stopped at {run.stop_at:.0%})" if run.stopped and run.stop_at is not None else ""
        out.append(
            [
                run.arm,
                str(run.seed),
                f"{run.asymptotic:.2f}",
                ", ".join(f"{v:.2f}" for v in run.last_evaluations),
                f"{run.ttt_epochs:g}" if reached else f"not reached by {run.horizon_epochs:g}",
                f"{run.last_epoch}{stop}",
                f"{run.env_steps:,}",
                _minutes(run.wall_to_threshold_s) if reached else f"({_minutes(run.wall_to_threshold_s)})",
                _minutes(run.wall_s),
            ]
        )
    return out


WHERE_COLUMNS = (
    "Arm", "Seed", "Commit", "CPU", "Torch threads", "Resumed from a checkpoint (its last resume)",
    "Wall per epoch",
)  # fmt: skip


def where_table(results: ResultSet, scenario: str) -> list[list[str]]:
    """Where each finished run of ``scenario`` ran (``WHERE_COLUMNS``), in the run table's order, as
    its own files record it: the commit and processor of its ``provenance.json``, the epoch its
    ``config.json`` says it last resumed after, and its wall seconds per epoch of its target phase."""
    info = next(s for s in results.scenarios if s.name == scenario)
    order = {arm: index for index, (arm, _) in enumerate(info.arms)}
    runs = [r for r in results.runs if r.scenario == scenario]
    out = []
    for run in sorted(runs, key=lambda r: (order.get(r.arm, 0), r.seed)):
        prov, rows = run.provenance, run.rows
        commit = short_commit(prov) or "unknown"
        if isinstance(prov.get("git"), dict) and prov["git"].get("dirty"):
            commit += " (uncommitted changes)"
        last_epoch = int(rows[-1]["epoch"]) if rows else 0
        per_epoch = f"{rows[-1]['wall_s'] / last_epoch:.0f} s" if last_epoch > 0 else "-"
        threads, resumed = str(prov.get("torch_threads", "?")), _resumed_text(run.config)
        out.append([run.arm, str(run.seed), commit, cpu_label(prov), threads, resumed, per_epoch])
    return out


def _resumed_text(config: dict[str, Any]) -> str:
    if "resumed_from_epoch" not in config:
        return "not recorded"
    resumed = config["resumed_from_epoch"]
    return f"after epoch {resumed}" if isinstance(resumed, int) else "no (from epoch 0)"


TASK_METRICS = ("asymptotic", "ttt_epochs", "ttt_reduction")  # each arm's task-level cells in tables.md


DECISION_RULE = (
    f"AdaStop over seeds on epochs to {_AT} (each censored run at its cap), family-wise error 0.05 over "
    f"the scenario's pairs, interims of {SEEDS_PER_INTERIM} seeds, at most {SEEDS_PER_INTERIM * MAX_INTERIMS}"
)
DECISION_COLUMNS = ("Pair", "Why", "Runs (censored)", "Decision", "Next", "How")


def decision_table(decisions: list[DecisionRow], scenario: str) -> list[list[str]]:
    """The cells of each pair of ``scenario``'s sequential decision (``DECISION_COLUMNS``)."""
    out = []
    for d in (d for d in decisions if d.scenario == scenario):
        if d.status == "decided":
            decision, following = f"decided: {d.first} {d.verdict}", "none"
        else:
            decision = "continue"
            more = {a: n for a, n in ((d.first, d.more_first), (d.second, d.more_second)) if n}
            if len(more) == 2 and d.more_first == d.more_second:
                following = f"{d.more_first} more seed{'s' if d.more_first > 1 else ''} of each"
            else:
                asks = [f"{n} more seed{'s' if n > 1 else ''} of {a}" for a, n in more.items()]
                following = ", ".join(asks) or "waits for the other pairs' arms"
        runs = f"{d.n_first} ({d.censored_first}) vs {d.n_second} ({d.censored_second})"
        out.append([f"{d.first} vs {d.second}", d.why, runs, decision, following, d.reason])
    return out


def markdown(
    results: ResultSet,
    rows: list[MetricRow],
    runs: list[RunRow],
    decisions: list[DecisionRow],
    claims: list[Claim],
) -> str:
    """The task-level tables of every scenario in Markdown (``tables.md`` beside the report): each
    run, each arm with its interval, its censored runs and what its reductions are against, and the
    sequential decision of its pairs; then the thesis' claims as the report judges them."""
    lines = [f"# {results.name}: task-level results", ""]
    for scenario in results.scenarios:
        run_lines = [[f"`{cells[0]}`", *cells[1:]] for cells in run_table(runs, scenario.name)]
        columns = run_columns([r for r in runs if r.scenario == scenario.name])
        arm_lines = []
        for arm_name, _ in scenario.arms:
            arm = results.arm(scenario.name, arm_name)
            if arm is None:
                continue
            by_metric = {
                r.metric: r
                for r in rows
                if (r.scenario, r.arm, r.quantity) == (scenario.name, arm_name, TASK)
            }
            cells = [_markdown_cell(by_metric.get(m)) for m in TASK_METRICS]
            if arm_name == scenario.reference:
                cells[-1] = "(the reference)"
            suffixes = [TWIN_SUFFIX, *(pair_suffix(b) for a, b in scenario.compare if a == arm_name)]
            against = [by_metric.get(f"ttt_reduction{suffix}") for suffix in suffixes]
            cells.append(
                "<br>".join(f"{_markdown_cell(r)} (vs `{r.against}`)" for r in against if r is not None)
            )
            label = by_metric["asymptotic"].interval_label or NO_INTERVAL
            arm_lines.append(
                [f"`{arm_name}`", decomposition_label(arm), ", ".join(map(str, arm.seeds)), label, *cells]
            )
        header = (
            "Arm", "Decomposition", "Seeds", "Interval", columns[2], dict(ARM_COLUMNS)["ttt_epochs"],
            f"Reduction in epochs vs `{scenario.reference}`" if scenario.reference else "(no reference arm)",
            "Reduction in epochs vs its twin, and declared pairs",
        )  # fmt: skip
        lines += [f"## {scenario.name} (target `{scenario.target}`)", ""]
        where = [[f"`{cells[0]}`", *cells[1:]] for cells in where_table(results, scenario.name)]
        lines += [*_markdown_table(columns, run_lines), "", *_markdown_table(header, arm_lines), ""]
        lines += ["Where each run ran:", "", *_markdown_table(WHERE_COLUMNS, where), ""]
        decided = [
            [f"`{cells[0]}`".replace(" vs ", "` vs `"), *cells[1:]]
            for cells in decision_table(decisions, scenario.name)
        ]
        if decided:
            lines += [
                f"Sequential decision: {DECISION_RULE}.",
                "",
                *_markdown_table(DECISION_COLUMNS, decided),
                "",
            ]
    if claims:
        body = [[c.claim, c.source, c.measured, f"**{c.status}**"] for c in claims]
        lines += ["## Thesis claims", "", *_markdown_table(CLAIM_COLUMNS, body), ""]
    return "\n".join(lines)


CLAIM_COLUMNS = ("Claim of the thesis", "Where", "Measured here", "Status")
ANSWER_ARM_COLUMNS = ("Scenario", "Arm", "Decomposition", f"Reached {_AT} (mean of 3 evaluations)", "Results")
ANSWER_COLUMNS = ("Claim of the thesis", "Where", "Decided by", "Measured there", "Status")
REPLAY_COLUMNS = (
    "Run", "Replays", "Evaluations compared", "Verdict", "Largest gap in a success rate (noise band there)",
    "Why",
)  # fmt: skip


def replay_table(replays: list[ReplayRow]) -> list[list[str]]:
    """One row per replayed run (``REPLAY_COLUMNS``): what it replays and how it compares."""
    return [
        [
            f"{r.arm} seed {r.seed}",
            "/".join(Path(r.original).parts[-2:]) if r.original else "—",
            str(r.evaluations) if r.verdict != NO_ORIGINAL else "—",
            r.verdict,
            f"{r.largest_gap:.2f} ({r.band:.2f})" if r.verdict != NO_ORIGINAL else "—",
            r.explanation,
        ]
        for r in replays
    ]


def replay_markdown(
    replays: list[ReplayRow], arms_answer: list[tuple[str, Any]], claims: list[tuple[str, Claim]]
) -> str:
    """The first section of ``tables.md`` for a matrix that replays committed runs: each arm of
    the replayed folders (``build.answer_arms``), the thesis claims as they decide them, then
    each replay against its original."""
    lines = ["# The thesis answer, from the replayed results", ""]
    arms = [[a.scenario, f"`{a.arm}`", a.decomposition or "—", a.text, names] for names, a in arms_answer]
    lines += [*_markdown_table(ANSWER_ARM_COLUMNS, arms), ""]
    body = [[c.claim, c.source, name or "—", c.measured, f"**{c.status}**"] for name, c in claims]
    lines += [*_markdown_table(ANSWER_COLUMNS, body), ""]
    lines += ["# This machine against them", "", *_markdown_table(REPLAY_COLUMNS, replay_table(replays)), ""]
    return "\n".join(lines) + "\n"


def _markdown_cell(row: MetricRow | None) -> str:
    if row is None:
        return ""
    cell = _cell(row)
    text = " ".join(part for part in (cell["value"], cell["interval"]) if part)
    return f"{text}; {cell['note']}" if cell["note"] else text


def _markdown_table(header: tuple[str, ...], body: list[list[str]]) -> list[str]:
    return [
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *("| " + " | ".join(cells) + " |" for cells in body),
    ]


def floor_text(floor: Floor | None) -> str:
    if floor is None:
        return "not measured"
    if floor.floor is None:
        return f"not measured ({floor.error})"
    solved = round(floor.floor * floor.resets)
    return (
        f"{floor.floor:.3f}: {solved} of {floor.resets} seeded resets (seed {floor.seed}) already solved "
        f"before acting (resets for this simulator: {floor.resets}; cached in {FLOORS_FILE})"
    )


def budgets(results: ResultSet, scenario: str, arms: list[str]) -> list[dict[str, str]]:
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
                "decomposition": decomposition_label(arm),
                "seeds": ", ".join(map(str, arm.seeds)),
                "target_steps": f"{arm.env_steps[-1]:,.0f}",
                "pretraining_steps": "—"
                if pre == [0]
                else " to ".join(f"{p:,}" for p in dict.fromkeys((pre[0], pre[-1]))),
                "wall_s": f"{arm.wall_s.mean():,.0f}",
            }
        )
    return out


def _interval_text(stats: tuple[float, float, float]) -> str:
    value, low, high = stats
    if not math.isfinite(value):
        return "—"
    return (
        f"{value:.2f}"
        if not (math.isfinite(low) and math.isfinite(high))
        else f"{value:.2f} [{low:.2f}, {high:.2f}]"
    )


def handovers(results: ResultSet, rows: list[MetricRow], scenario: str) -> list[dict[str, Any]]:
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


def _machine(provenance: dict[str, Any]) -> str:
    cores = provenance.get("cpu_count")
    return f"{cpu_label(provenance)}, {provenance.get('machine')}, {cores} CPUs, {provenance.get('platform')}"


def provenance(results: ResultSet) -> list[tuple[str, str]]:
    def distinct(values: list[Any]) -> str:
        shown = list(
            dict.fromkeys(json.dumps(v, sort_keys=True) if isinstance(v, dict) else str(v) for v in values)
        )
        return "; ".join(shown) if shown else "unknown"

    prov = [run.provenance for run in results.runs]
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
            distinct([_machine(p) for p in prov]),
        ),
        ("python", distinct([p.get("python") for p in prov])),
        ("torch threads per run", distinct([p.get("torch_threads") for p in prov])),
        ("training wall time (sum over runs)", f"{wall:,.0f} s ({wall / 3600:.2f} h)"),
        ("report rendered on", f"{platform.node()} ({platform.platform()})"),
    ]
    items += [(f"package {name}", distinct(v)) for name, v in sorted(packages.items())]
    return items
