"""``modbench train`` (one run) and ``modbench run`` (a matrix, a profile or one scenario)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from modbench.cli.args import (
    add_budget_arguments,
    add_command,
    add_plugin_argument,
    add_runner_arguments,
    add_tensorboard_argument,
    budget_fields,
    budget_from,
    parse_settings,
    print_table,
    seed_number,
)
from modbench.core.errors import ModbenchError
from modbench.core.registry import task_spec

if TYPE_CHECKING:
    from modbench.core.budget import EvalPoint
    from modbench.experiments.matrix import Matrix, RunSpec
    from modbench.experiments.runner import MatrixReport


def _train_with_bar(spec: RunSpec, out: Path, tensorboard: bool = False) -> list[dict[str, Any]]:
    """``runner.run_one`` with a progress bar of its epochs; returns the curve rows."""
    import torch
    from tqdm import tqdm

    from modbench.experiments.runner import run_one

    bars: list[tqdm] = []  # opened at the first evaluation: set-up errors print one clean line

    def on_epoch(point: EvalPoint) -> None:
        if not bars:
            description = f"{spec.agent} {spec.task} seed {spec.seed}"
            bars.append(tqdm(total=spec.budget.epochs + 1, desc=description, unit="epoch"))
        bars[0].set_postfix(epoch=point.epoch, success=f"{point.success_rate:.2f}", steps=point.env_steps)
        bars[0].update()

    try:
        return run_one(spec, out, on_epoch, tensorboard=tensorboard, threads=torch.get_num_threads())
    finally:
        for bar in bars:
            bar.close()


def cmd_train(args: argparse.Namespace) -> int:
    """train one agent on one task and write its run directory

    Train one agent on one task with the thesis' epoch structure; writes config.json, provenance.json and
    curve.csv (one row per epoch; epoch 0 is before training) to --out.
    """
    import torch

    torch.set_num_threads(args.threads)
    if args.tensorboard:
        from modbench.experiments.tensorboard import require_tensorboard

        require_tensorboard()
    task = task_spec(args.task).id
    settings = {"device": args.device, **parse_settings(args.set)}
    from modbench.experiments.matrix import train_spec

    spec = train_spec(args.agent, settings, task, budget_from(args), args.seed, getattr(args, "plugins", ()))
    out = Path(args.out or f"results/train/{args.agent}-{task.replace('/', '_')}-seed{args.seed}")
    last = _train_with_bar(spec, out, args.tensorboard)[-1]
    print(f"{out}: epoch {last['epoch']}, test success {last['success_rate']:.2f}, {last['wall_s']:.0f} s")
    return 0


def run_with_progress(matrix: Matrix, results: Path, args: argparse.Namespace) -> MatrixReport:
    """Run a matrix with a progress bar (runs done, each running run's epoch) and print the outcome.

    Interrupted (SIGINT, SIGTERM: ``modbench.experiments.runner.MatrixInterrupted``), it prints one line to
    stderr (how many runs finished, how many resume from a checkpoint) and exits the process with
    130 (SIGINT) or 143 (SIGTERM), so that no command goes on with a matrix it did not finish."""
    import contextlib

    from tqdm import tqdm

    from modbench.experiments.runner import MatrixInterrupted, run_matrix
    from modbench.experiments.store import CORRUPT_DIR, is_finished

    total = len(matrix.runs())
    seeds = list(matrix.seeds)
    done = sum(is_finished(results / r.key) for r in matrix.runs())
    print(
        f"matrix {matrix.name}: {total} runs ({len(matrix.scenarios)} scenario(s), seeds {seeds}) "
        f"-> {results}; {done} already finished; {args.workers} worker(s), {args.backend} backend"
    )
    caps = {r.key: r.budget.epochs for r in matrix.runs()}
    with contextlib.ExitStack() as stack:
        bars: list[tqdm] = []  # opened once the results folder is locked: a refusal is one line

        def start() -> None:  # finished runs count as done from the start
            bars.append(stack.enter_context(tqdm(total=total, initial=done, desc=matrix.name, unit="run")))

        def progress(epochs: dict[str, int]) -> None:
            shown = ", ".join(f"{key.rsplit('.', 1)[0]} epoch {e}/{caps[key]}" for key, e in epochs.items())
            bars[0].set_postfix_str(shown or "starting", refresh=True)

        try:
            report = run_matrix(
                matrix, results, args.workers, on_finish=lambda spec, ok: bars[0].update(),
                backend=args.backend, address=args.address, on_progress=progress, on_start=start,
                tensorboard=getattr(args, "tensorboard", False),
            )  # fmt: skip
        except MatrixInterrupted as interrupted:
            for bar in bars:
                bar.close()
            print(f"modbench: {interrupted}", file=sys.stderr)
            raise SystemExit(interrupted.exit_code) from None
    print(
        f"{len(report.finished)} run(s) finished, {len(report.skipped)} already done (skipped), "
        f"{len(report.failed)} failed, {len(report.redone_corrupt)} corrupted and redone"
    )
    for key in report.redone_corrupt:
        print(f"  redone (its corrupted files were moved to {results / CORRUPT_DIR}): {results / key}")
    for key in report.reset_checkpoints:
        print(
            f"  started again from epoch 0 (its checkpoint was unreadable or not this run's; moved to "
            f"{results / CORRUPT_DIR}): {key}"
        )
    for key, error in report.failed.items():
        print(f"  FAILED {results / key}: {error} (details in error.txt)")
    return report


def cmd_run(args: argparse.Namespace) -> int:
    """run a matrix (agents x scenarios x seeds) or a profile; finished runs are skipped

    Run every run of a matrix file or shipped profile (smoke, ...) that is not finished yet, in a pool of
    worker processes; each run gets its own directory under --results.
    """
    from modbench.experiments.matrix import load_matrix, scenario_matrix, with_plugins

    budget = budget_fields(args)
    if (args.matrix is None) == (args.scenario is None):
        raise ModbenchError("run: name a matrix (file or profile) or --scenario NAME, not both or neither")
    if args.matrix is not None and (budget or args.seeds != [0]):
        raise ModbenchError(
            f"run: budget flags and --seeds go with --scenario; {args.matrix} has its own [budget] and seeds"
        )
    matrix = (
        load_matrix(args.matrix)
        if args.scenario is None
        else scenario_matrix(args.scenario, args.seeds, budget)
    )
    matrix = with_plugins(matrix, getattr(args, "plugins", ()))  # --plugin: after the matrix's own
    matrix = matrix.with_settings(parse_settings(args.set))
    results = Path(args.results or f"results/{matrix.name}")
    if args.dry_run:
        _print_plan(matrix, results)
        return 0
    if args.tensorboard:
        from modbench.experiments.tensorboard import require_tensorboard

        require_tensorboard()  # one line now, not a failure of every run
    report = run_with_progress(matrix, results, args)
    if args.scenario is not None:
        _print_jumpstart(results)
    return 1 if report.failed else 0


def _print_plan(matrix: Matrix, results: Path) -> None:
    """``run --dry-run``: every run, what is done of it, its resolved settings, budget and estimate
    (with where its seconds come from), after the arms' transfer sources are checked (``plan``)."""
    from modbench.experiments.runner import ESTIMATE_SOURCES, plan
    from modbench.learn.agents import make_agent

    planned = plan(matrix, results)
    print(f"matrix {matrix.name}: {len(planned)} runs -> {results} (dry run: nothing is trained)")
    rows = []
    for run in planned:
        if run.finished:
            estimate, source = "-", "-"
        else:
            estimate = "unknown" if run.estimate_s is None else _hours(run.estimate_s)
            source = run.estimate_from or "-"
        rows.append(
            (run.spec.key, run.spec.scenario, run.spec.arm, str(run.spec.seed), run.status, estimate, source)
        )
    print_table(
        ("run", "scenario", "arm", "seed", "status", "CPU estimate to the cap", "estimated from"), rows
    )
    for run in planned:
        print(f"{run.spec.key}: budget {json.dumps(run.spec.budget.record(), sort_keys=True)}")
        print(f"  settings {json.dumps(run.resolved_settings, sort_keys=True, default=str)}")
    noted = set()
    for run in planned:  # what a default the arm does not set decides (M-DDPG: the module it copies)
        arm = (run.spec.scenario, run.spec.arm)
        if arm not in noted:
            noted.add(arm)
            for note in make_agent(run.spec.agent, **run.spec.run_settings).plan_notes(run.spec.task):
                print(f"{run.spec.arm} (scenario {run.spec.scenario}): {note}")
    todo = [r for r in planned if not r.finished]
    known = [r.estimate_s for r in todo if r.estimate_s is not None]
    unknown = len(todo) - len(known)
    used = sorted({r.estimate_from for r in todo if r.estimate_from})
    print(
        f"{len(planned) - len(todo)} finished, {len(todo)} to do; estimated CPU {_hours(sum(known))}"
        + (f" for {len(known)} of them ({unknown} without a finished run of their agent and task "
           f"in {results} to estimate from)" if unknown else "")
    )  # fmt: skip
    for source in used:
        where = ESTIMATE_SOURCES[source].replace("the results folder", str(results))
        print(f"  estimated from {source}: {where}")


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.1f} h" if seconds >= 3600 else f"{seconds / 60:.0f} min"


def _print_jumpstart(results_root: Path) -> None:
    """Each arm's task and module success at epoch 0 (the jumpstart) and at its last evaluation,
    means over the finished seeds."""
    from modbench.analysis.results import load_result_set

    results = load_result_set(results_root)
    rows = []
    for arm in results.arms.values():
        for name, curves in (("task", arm.success), *arm.modules.items()):
            rows.append(
                (
                    arm.arm,
                    name,
                    str(len(arm.seeds)),
                    f"{curves[:, 0].mean():.2f}",
                    f"{curves[:, -1].mean():.2f}",
                )
            )
    print_table(("arm", "module", "seeds", "epoch-0 success", "last success"), rows)
    print(f"the report (curves, every metric with its interval): modbench report {results_root}")


def add_parsers(sub: Any) -> None:
    """Add the train, run commands to the subparsers ``sub``."""
    p = add_command(sub, "train", cmd_train)
    p.add_argument("--agent", required=True, help="agent name, e.g. ddpg_her")
    p.add_argument("--task", required=True, help="task id, e.g. modbench/FetchReach-v0")
    p.add_argument("--seed", type=seed_number, default=0, help="seed (default 0)")
    p.add_argument("--out", help="run directory (default results/train/AGENT-TASK-seedS)")
    add_plugin_argument(p)
    add_budget_arguments(p)
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help="agent setting, e.g. --set lr_actor=0.0005 (repeatable)",
    )  # fmt: skip
    add_tensorboard_argument(p)

    p = add_command(sub, "run", cmd_run)
    p.add_argument(
        "matrix", nargs="?", help="matrix TOML file, or a profile name (see modbench/experiments/profiles)"
    )
    p.add_argument("--results", help="results folder (default results/MATRIX-NAME)")
    add_plugin_argument(p)
    p.add_argument(
        "--scenario", metavar="NAME",
        help="instead of a matrix: every arm of this scenario (see 'modbench scenarios') for --seeds, at "
        "the budget the flags below give; then a table of each module's epoch-0 (jumpstart) success",
    )  # fmt: skip
    p.add_argument(
        "--seeds", type=seed_number, nargs="+", default=[0], help="with --scenario: seeds (default 0)"
    )
    p.add_argument(
        "--dry-run", action="store_true",
        help="list the runs (key, status, resolved settings, budget, a CPU estimate from the finished runs "
        "of the same agent and task) and exit without training",
    )  # fmt: skip
    p.add_argument(
        "--set", action="append", default=[], metavar="[ARM.]KEY=VALUE",
        help="agent setting for every arm (KEY=VALUE) or one arm (ARM.KEY=VALUE), over the matrix's own; "
        "part of the run keys (repeatable)",
    )  # fmt: skip
    add_tensorboard_argument(p)
    add_runner_arguments(p)
    budget = p.add_argument_group("budget (with --scenario; a matrix file has its own [budget])")
    add_budget_arguments(budget)
