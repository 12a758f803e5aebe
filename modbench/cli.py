"""The ``modbench`` command line (also ``python -m modbench``)."""

from __future__ import annotations

import argparse
import json
import logging
import os
import shlex
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np

from modbench.errors import ModbenchError
from modbench.registry import task_spec

if TYPE_CHECKING:
    from modbench.agents import Budget, EvalPoint
    from modbench.matrix import Matrix, RunSpec
    from modbench.repository import ModuleRepository
    from modbench.runner import MatrixReport
    from modbench.spec import ModuleSpec

EXIT_USAGE = 2


def _quiet_simulators() -> None:
    """Silence import-time chatter of simulator packages (notes about other environments)."""
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    os.environ.setdefault("MUJOCO_GL", "egl")
    logging.getLogger("gymnasium_robotics").setLevel(logging.ERROR)


def cmd_tasks(args: argparse.Namespace) -> int:
    from modbench.decompose import shipped
    from modbench.registry import task_ids

    rows = []
    for task_id in task_ids():
        spec = task_spec(task_id)
        graph = " -> ".join(f"{m.name}[{m.skill}]" for m in spec.modules)
        names = ", ".join(shipped().names(task_id))
        rows.append((task_id, spec.simulator, spec.robot, str(spec.max_episode_steps), graph, names))
    _table(("task", "simulator", "robot", "T", "modules (graph)", "decompositions"), rows)
    return 0


def _module_line(module: ModuleSpec, successor: str | None) -> str:
    line = (
        f"{module.name}[{module.skill}]: {module.achieved} -> {module.subgoal} "
        f"(success < {module.success_threshold:g} m)"
    )
    if successor is not None:
        line += f"; hands over to {successor} when {module.handover} ({module.handover_threshold:g} m)"
    if module.handback_threshold is not None:
        line += (
            f"; hands back when the object is > {module.handback_threshold:g} m away "
            f"for {module.handback_steps} steps"
        )
    return line


def cmd_decompositions(args: argparse.Namespace) -> int:
    from modbench.decompose import load_decompositions, shipped
    from modbench.registry import task_ids

    if args.file is not None:
        found = load_decompositions(Path(args.file))
        for d in found:  # checked against every task it names
            for task_id in d.tasks:
                d.apply(task_spec(task_id))
        listing = [(t, d) for d in found for t in d.tasks if args.task in (None, t)]
    else:
        tasks = [task_spec(args.task).id] if args.task else task_ids()
        listing = [(t, shipped().get(t, n)) for t in tasks for n in shipped().names(t)]
    for task_id, d in listing:
        spec = d.apply(task_spec(task_id))
        print(f"{task_id}  {d.name}: {d.description}")
        for module in spec.modules:
            print(f"    {_module_line(module, spec.successor(module.name))}")
    if not listing:
        print("no decomposition")
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from modbench.checks import check_task

    spec = task_spec(args.task)  # unknown ids fail here, before any simulator is loaded
    results = check_task(spec, seed=args.seed)
    width = max(len(r.name) for r in results)
    for r in results:
        print(f"{'PASS' if r.passed else 'FAIL'}  {r.name.ljust(width)}  {r.message}")
    failed = [r.name for r in results if not r.passed]
    print(f"{args.task}: {len(results) - len(failed)}/{len(results)} checks passed")
    return 1 if failed else 0


def cmd_perf_adapters(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from modbench.perf import adapter_overhead
    from modbench.registry import task_ids

    ids = args.task or [t for t in task_ids() if task_spec(t).reference_env is not None]
    results = []
    with tqdm(total=len(ids) * args.chunks, desc="perf adapters", unit="chunk", file=sys.stderr) as bar:
        for task_id in ids:
            results.append(adapter_overhead(task_id, args.steps, args.chunks, progress=bar.update))
    print(f"{'task':32} {'raw env':24} {'raw steps/s':>12} {'adapter steps/s':>16} {'ratio':>6}")
    for r in results:
        print(
            f"{r.task_id:32} {r.reference_env:24} {r.raw_steps_per_s:12.0f} "
            f"{r.adapter_steps_per_s:16.0f} {r.ratio:6.3f}"
        )
    slow = [r.task_id for r in results if r.ratio < args.min_ratio]
    verdict = "FAIL: " + ", ".join(slow) if slow else "all adapters"
    print(f"{verdict} at adapter/raw >= {args.min_ratio}")
    return 1 if slow else 0


def cmd_perf_learner(args: argparse.Namespace) -> int:
    import torch

    from modbench.perf import learner_report

    torch.set_num_threads(args.threads)
    print(f"torch threads: {args.threads}; timings side by side, alternating chunks", flush=True)
    passed = learner_report(args.task, args.calls, args.cycles, args.rounds, args.breakdown_cycles)
    return 0 if passed else 1


def cmd_fidelity(args: argparse.Namespace) -> int:
    from modbench.fidelity import markdown, write_summary

    root = Path(args.folder)
    if not root.is_dir():
        raise ModbenchError(f"{root} is not a folder of run directories")
    print(markdown(write_summary(root)))
    print(f"wrote {root / 'summary.json'} and {root / 'summary.md'}")
    return 0


def _repository(args: argparse.Namespace) -> ModuleRepository:
    from modbench.repository import SHIPPED, ModuleRepository, RepositoryError

    if args.repo is not None and not Path(args.repo).is_dir():
        raise RepositoryError(f"{args.repo}: no such module repository (a folder); check --repo")
    return ModuleRepository(args.repo or SHIPPED)


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    for row in [header, *rows]:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip())


def cmd_repo_ls(args: argparse.Namespace) -> int:
    from modbench.repository import RepositoryError

    repository = _repository(args)
    rows, bad = [], []
    for entry_id in repository.ids():
        try:
            d = repository.descriptor(entry_id)
        except RepositoryError as error:
            bad.append(str(error))
            continue
        rows.append(
            (d.id, d.task, d.module, d.skill, "+".join(d.features), str(d.seed),
             str(d.extra.get("epochs_trained", "")), str(d.env_steps), f"{d.final_success:.2f}")
        )  # fmt: skip
    print(f"repository {repository.root}: {len(rows)} module(s)")
    if rows:
        _table(("id", "task", "module", "skill", "features", "seed", "epochs", "env steps", "success"), rows)
    for line in bad:
        print(f"modbench: error: {line}", file=sys.stderr)
    return 1 if bad else 0


def cmd_repo_show(args: argparse.Namespace) -> int:
    repository = _repository(args)
    stored = repository.load(args.id)  # checks files and the weights' sha256
    print(json.dumps(stored.descriptor.to_json(), indent=2, sort_keys=True))
    params = sum(
        int(np.prod(t.shape)) for k, t in stored.tensors.items() if k.startswith(("actor.", "critic."))
    )
    print(f"weights: sha256 verified, {len(stored.tensors)} tensors, {params} network parameters")
    return 0


def cmd_repo_rm(args: argparse.Namespace) -> int:
    repository = _repository(args)
    repository.remove(args.id)
    print(f"removed {args.id} from {repository.root}")
    return 0


def cmd_similarity(args: argparse.Namespace) -> int:
    from modbench.features import FeatureLayout
    from modbench.similarity import probe_success, probed_ranking, rank

    spec = task_spec(args.task)
    repository = _repository(args)
    stored = repository.descriptors()
    hidden = tuple(args.hidden)
    for module in spec.modules:
        obs_dim = FeatureLayout(module.features).size
        matches = rank(spec, module, obs_dim, hidden, stored)
        print(
            f"{spec.id} module {module.name!r} (skill {module.skill}, observes {'+'.join(module.features)}):"
        )
        if not matches:
            print("  no stored module of another task")
            continue
        if args.probe:  # every match, those only force would accept from a partial copy (as force would)
            successes = [
                probe_success(spec.id, module.name, repository.load(m.descriptor.id), args.probe,
                              partial=not m.compatible)
                for m in matches
            ]  # fmt: skip
            matches = probed_ranking(matches, successes)
        rows = []
        for m in matches:
            probe = "" if m.probe_success is None else f"{m.probe_success:.2f}"
            verdict = "compatible" if m.compatible else "with force only: " + "; ".join(m.problems)
            rows.append((f"{m.score:.3f}", probe, m.descriptor.id, m.descriptor.skill, verdict))
        score = "mean of similarity and probe" if args.probe else "similarity"
        _table((score, f"probe ({args.probe} ep.)" if args.probe else "", "stored module", "skill", ""), rows)
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    from modbench.scenarios import load_scenarios

    found = load_scenarios(Path(args.file)) if args.file else load_scenarios()
    for name, scenario in found.items():
        print(f"{name}: {scenario.description}")
        arms = ", ".join(f"{a.name} ({a.agent})" for a in scenario.arms)
        print(f"  target {scenario.target}; arms: {arms}")
        if scenario.thesis is not None:
            role = scenario.thesis
            print(f"  the thesis' Scenario {role.scenario}: {role.from_reach}, {role.from_other}")
    if args.file:
        print(f"{args.file}: {len(found)} scenario(s), valid")
    return 0


def cmd_perf_runner(args: argparse.Namespace) -> int:
    from modbench.perf import runner_speedup

    seconds = runner_speedup(args.profile, (1, args.workers))
    one, many = seconds[1], seconds[args.workers]
    print(f"profile {args.profile}, local backend, wall seconds of the whole matrix:")
    print(f"  1 worker   {one:8.1f} s")
    print(f"  {args.workers} workers  {many:8.1f} s")
    ok = one / many >= args.min_speedup
    print(f"  speed-up = {one / many:.2f}  ({'ok' if ok else 'FAIL'}: >= {args.min_speedup})")
    return 0 if ok else 1


def _parse_settings(pairs: list[str]) -> dict[str, object]:
    """``KEY=VALUE`` pairs; values are JSON (numbers, true/false, lists), else plain strings."""
    settings: dict[str, object] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key:
            raise ModbenchError(f"--set expects KEY=VALUE, got {pair!r}")
        try:
            settings[key] = json.loads(raw)
        except json.JSONDecodeError:
            settings[key] = raw
        if isinstance(settings[key], list):
            settings[key] = tuple(settings[key])  # type: ignore[arg-type]
    return settings


def _budget(args: argparse.Namespace) -> Budget:
    from modbench.agents import Budget

    return Budget(**_budget_fields(args))


def train_spec(agent: str, settings: dict[str, Any], task: str, budget: Budget, seed: int) -> RunSpec:
    """The one-run matrix of ``modbench train``: scenario the task's name, arm the agent."""
    from modbench.matrix import RunSpec

    return RunSpec(task.split("/")[-1], agent, agent, task, seed, budget, settings)


def _train_with_bar(spec: RunSpec, out: Path) -> list[dict[str, Any]]:
    """``runner.run_one`` with a progress bar of its epochs; returns the curve rows."""
    import torch
    from tqdm import tqdm

    from modbench.runner import run_one

    bars: list[tqdm] = []  # opened at the first evaluation: set-up errors print one clean line

    def on_epoch(point: EvalPoint) -> None:
        if not bars:
            description = f"{spec.agent} {spec.task} seed {spec.seed}"
            bars.append(tqdm(total=spec.budget.epochs + 1, desc=description, unit="epoch"))
        bars[0].set_postfix(epoch=point.epoch, success=f"{point.success_rate:.2f}", steps=point.env_steps)
        bars[0].update()

    try:
        return run_one(spec, out, on_epoch, threads=torch.get_num_threads())
    finally:
        for bar in bars:
            bar.close()


def cmd_train(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(args.threads)
    task = task_spec(args.task).id
    settings = {"device": args.device, **_parse_settings(args.set)}
    spec = train_spec(args.agent, settings, task, _budget(args), args.seed)
    out = Path(args.out or f"results/train/{args.agent}-{task.replace('/', '_')}-seed{args.seed}")
    last = _train_with_bar(spec, out)[-1]
    print(f"{out}: epoch {last['epoch']}, test success {last['success_rate']:.2f}, {last['wall_s']:.0f} s")
    return 0


def _run_with_progress(matrix: Matrix, results: Path, args: argparse.Namespace) -> MatrixReport:
    """Run a matrix with a progress bar (runs done, each running run's epoch) and print the outcome.

    Interrupted (SIGINT, SIGTERM: ``modbench.runner.MatrixInterrupted``), it prints one line to
    stderr (how many runs finished, how many resume from a checkpoint) and exits the process with
    130 (SIGINT) or 143 (SIGTERM), so that no command goes on with a matrix it did not finish."""
    import contextlib

    from tqdm import tqdm

    from modbench.runner import MatrixInterrupted, run_matrix
    from modbench.store import CORRUPT_DIR, is_finished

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
        print(f"  started again (its checkpoint was unreadable; moved to {results / CORRUPT_DIR}): {key}")
    for key, error in report.failed.items():
        print(f"  FAILED {results / key}: {error} (details in error.txt)")
    return report


def cmd_run(args: argparse.Namespace) -> int:
    from modbench.matrix import load_matrix, scenario_matrix

    budget = _budget_fields(args)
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
    results = Path(args.results or f"results/{matrix.name}")
    if args.dry_run:
        _print_plan(matrix, results)
        return 0
    report = _run_with_progress(matrix, results, args)
    if args.scenario is not None:
        _print_jumpstart(results)
    return 1 if report.failed else 0


def _print_plan(matrix: Matrix, results: Path) -> None:
    """``run --dry-run``: every run, what is done of it, its resolved settings, budget and estimate."""
    from modbench.runner import plan

    planned = plan(matrix, results)
    print(f"matrix {matrix.name}: {len(planned)} runs -> {results} (dry run: nothing is trained)")
    rows = []
    for run in planned:
        if run.status == "finished":
            estimate = "-"
        else:
            estimate = "unknown" if run.estimate_s is None else _hours(run.estimate_s)
        rows.append((run.spec.key, run.spec.scenario, run.spec.arm, str(run.spec.seed), run.status, estimate))
    _table(("run", "scenario", "arm", "seed", "status", "CPU estimate to the cap"), rows)
    for run in planned:
        print(f"{run.spec.key}: budget {json.dumps(run.spec.budget.record(), sort_keys=True)}")
        print(f"  settings {json.dumps(run.resolved_settings, sort_keys=True, default=str)}")
    todo = [r for r in planned if r.status != "finished"]
    known = [r.estimate_s for r in todo if r.estimate_s is not None]
    unknown = len(todo) - len(known)
    print(
        f"{len(planned) - len(todo)} finished, {len(todo)} to do; estimated CPU {_hours(sum(known))}"
        + (f" for {len(known)} of them ({unknown} without a finished run of their agent and task "
           f"in {results} to estimate from)" if unknown else "")
    )  # fmt: skip


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.1f} h" if seconds >= 3600 else f"{seconds / 60:.0f} min"


def _print_jumpstart(results_root: Path) -> None:
    """Each arm's task and module success at epoch 0 (the jumpstart) and at its last evaluation,
    means over the finished seeds."""
    from modbench.analysis import load_result_set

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
    _table(("arm", "module", "seeds", "epoch-0 success", "last success"), rows)
    print(f"the report (curves, every metric with its interval): modbench report {results_root}")


def cmd_report(args: argparse.Namespace) -> int:
    from modbench.reporting import build_report

    outputs = build_report(Path(args.results), Path(args.out) if args.out else None)
    print(f"report: {outputs.html}\nreport: {outputs.pdf}\nmetrics: {outputs.metrics}")
    return 0


def cmd_regress(args: argparse.Namespace) -> int:
    from modbench.analysis import load_result_set, metric_rows
    from modbench.matrix import load_matrix
    from modbench.regress import compare, read_reference, reference_document
    from modbench.store import write_json

    reference_path = Path(args.reference)
    matrix = load_matrix(args.profile)
    # a bad reference is refused before anything runs
    reference = None if args.update_reference else read_reference(reference_path, matrix.name)
    if args.arms:
        matrix = matrix.with_arms(args.arms)
        if reference is not None:
            kept = [r for r in reference["rows"] if r["arm"] in args.arms]
            print(
                f"regress: comparing the {len(kept)} reference metric(s) of arms {', '.join(args.arms)} only"
            )
            reference = {**reference, "rows": kept}
    if args.without_transfer:
        matrix = matrix.without_transfer()
    suffix = "-without-transfer" if args.without_transfer else ""
    results = Path(args.results or f"results/{matrix.name}{suffix}")
    _run_with_progress(matrix, results, args)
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
    _table(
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


def _positive(value: str) -> int:
    number = int(value)
    if number < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {number}")
    return number


def _non_negative(value: str) -> int:
    number = int(value)
    if number < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {number}")
    return number


def _seed(value: str) -> int:
    from modbench.validate import MAX_SEED

    number = _non_negative(value)
    if number > MAX_SEED:
        raise argparse.ArgumentTypeError(f"a seed lies in [0, 2**63 - 1], got {number}")
    return number


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line (plus where to get help) and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


#: The flags of ``Budget``'s fields (their defaults are Budget's: one set of defaults).
BUDGET_HELP = {
    "epochs": "training epochs",
    "cycles": "cycles per epoch (thesis 50)",
    "rollouts_per_cycle": "episodes per cycle per worker",
    "updates_per_cycle": "updates per cycle",
    "test_episodes": "test episodes per evaluation",
    "workers_equivalent": "the N-worker protocol of baselines HER: N x rollouts per cycle, N x batch_size",
    "stop_at_success": "stop once the test success reaches this rate (default: run every epoch)",
    "stop_window": "with --stop-at-success: stop when the mean of the last N evaluations reaches it "
    "(the report's time to threshold reads the mean of 3)",
}


def _add_budget_arguments(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """One flag per ``Budget`` field (``--epochs``, ``--cycles``, ...), defaults from ``Budget``."""
    from dataclasses import fields

    from modbench.agents import Budget

    for f in fields(Budget):
        kind = float if f.name == "stop_at_success" else _non_negative if f.name == "epochs" else _positive
        shown = "" if f.default is None else f" (default {f.default})"
        p.add_argument(f"--{f.name.replace('_', '-')}", type=kind, help=f"{BUDGET_HELP[f.name]}{shown}")
    p.add_argument("--device", default="cpu", help="torch device: cpu (default) or cuda")
    p.add_argument("--threads", type=_positive, default=1, help="torch threads (default 1)")


def _budget_fields(args: argparse.Namespace) -> dict[str, Any]:
    """The budget fields given on the command line (the others keep ``Budget``'s defaults)."""
    from dataclasses import fields

    from modbench.agents import Budget

    return {f.name: getattr(args, f.name) for f in fields(Budget) if getattr(args, f.name, None) is not None}


def _add_runner_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--workers", type=_positive, default=max(1, (os.cpu_count() or 1) - 1),
        help=f"worker processes, one torch thread each (default: the cores but one, here "
        f"{max(1, (os.cpu_count() or 1) - 1)})",
    )  # fmt: skip
    p.add_argument(
        "--backend", choices=["local", "ray"], default="local",
        help="local: a process pool on this machine (default); ray: Ray tasks (local instance or --address)",
    )  # fmt: skip
    p.add_argument("--address", help="address of an existing Ray cluster (with --backend ray)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="modbench",
        description="Benchmark suite for modular transfer RL on robot arms (M-DDPG and baselines).",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("tasks", help="list every registered task with its simulator and modules")
    p.set_defaults(func=cmd_tasks)

    p = sub.add_parser(
        "decompositions",
        help="list each task's decompositions (its modules, sub-goals and hand-overs), or check a file",
        description="List the named decompositions of a task (or of every task): each module's sub-goal, "
        "success threshold and hand-over. An arm picks one with the agent setting decomposition "
        "(--set decomposition=behind, or a file: decomposition=my.toml or my.toml:NAME). With --file, "
        "read and check a decomposition file of your own against the tasks it names.",
    )
    p.add_argument("task", nargs="?", help="a task id (default: every task)")
    p.add_argument("--file", help="a decomposition file (TOML) to check and list instead of the shipped ones")
    p.set_defaults(func=cmd_decompositions)

    p = sub.add_parser("check", help="run check_task on a task and print each check's result")
    p.add_argument("task", help="task id, e.g. modbench/FetchPush-v0 (see 'modbench tasks')")
    p.add_argument("--seed", type=int, default=0, help="seed of the checks' episodes (default 0)")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser(
        "train",
        help="train one agent on one task and write its run directory",
        description="Train one agent on one task with the thesis' epoch structure; writes config.json, "
        "provenance.json and curve.csv (one row per epoch; epoch 0 is before training) to --out.",
    )
    p.add_argument("--agent", required=True, help="agent name, e.g. ddpg_her")
    p.add_argument("--task", required=True, help="task id, e.g. modbench/FetchReach-v0")
    p.add_argument("--seed", type=_seed, default=0, help="seed (default 0)")
    p.add_argument("--out", help="run directory (default results/train/AGENT-TASK-seedS)")
    _add_budget_arguments(p)
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help="agent setting, e.g. --set lr_actor=0.0005 (repeatable)",
    )  # fmt: skip
    p.set_defaults(func=cmd_train)

    p = sub.add_parser(
        "run",
        help="run a matrix (agents x scenarios x seeds) or a profile; finished runs are skipped",
        description="Run every run of a matrix file or shipped profile (smoke, ...) that is not finished "
        "yet, in a pool of worker processes; each run gets its own directory under --results.",
    )
    p.add_argument("matrix", nargs="?", help="matrix TOML file, or a profile name (see modbench/profiles)")
    p.add_argument("--results", help="results folder (default results/MATRIX-NAME)")
    p.add_argument(
        "--scenario", metavar="NAME",
        help="instead of a matrix: every arm of this scenario (see 'modbench scenarios') for --seeds, at "
        "the budget the flags below give; then a table of each module's epoch-0 (jumpstart) success",
    )  # fmt: skip
    p.add_argument("--seeds", type=_seed, nargs="+", default=[0], help="with --scenario: seeds (default 0)")
    p.add_argument(
        "--dry-run", action="store_true",
        help="list the runs (key, status, resolved settings, budget, a CPU estimate from the finished runs "
        "of the same agent and task) and exit without training",
    )  # fmt: skip
    _add_runner_arguments(p)
    budget = p.add_argument_group("budget (with --scenario; a matrix file has its own [budget])")
    _add_budget_arguments(budget)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser(
        "report",
        help="write report.html, report.pdf and metrics.json for a results folder",
        description="Compute the transfer metrics (jumpstart, asymptotic performance, area under the "
        "success curve, transfer ratio, forward transfer, time to 60% success and its reduction, "
        "per task and per module, with 95% bootstrap intervals over seeds; IQM and probability of "
        "improvement across scenarios) and render them, with the learning curves, the thesis' claims "
        "and the provenance, into one self-contained HTML file and the same content as PDF.",
    )
    p.add_argument("results", help="results folder written by 'modbench run' (e.g. results/smoke)")
    p.add_argument("--out", help="folder of the report files (default: the results folder)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser(
        "regress",
        help="CI gate: run (or reuse) a profile and compare its transfer metrics with a reference",
        description="Run the profile's matrix (finished runs are reused), compute its transfer metrics "
        "and compare each with the committed reference: a metric regresses when it falls below the "
        "reference value by more than the tolerance taken from the reference's interval "
        "(at least 0.05, or 10% for the transfer ratio). Exits 1 on a regression or a missing run.",
    )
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
        "--arms", nargs="+", metavar="ARM",
        help="run and compare only these arms of the profile (default: all of them)",
    )  # fmt: skip
    p.add_argument(
        "--without-transfer", action="store_true",
        help="run every mddpg arm with transfer none and no sources (the gate must then fail)",
    )  # fmt: skip
    _add_runner_arguments(p)
    p.set_defaults(func=cmd_regress)

    repo = sub.add_parser("repo", help="the module repository: list, show, remove trained modules")
    repo_sub = repo.add_subparsers(dest="what", required=True, metavar="WHAT", parser_class=_Parser)
    for name, helptext, func in (
        ("ls", "list the stored modules with their descriptors", cmd_repo_ls),
        ("show", "print one module's descriptor and verify its weights", cmd_repo_show),
        ("rm", "remove one module", cmd_repo_rm),
    ):
        p = repo_sub.add_parser(name, help=helptext)
        if name != "ls":
            p.add_argument("id", help="module id, as 'modbench repo ls' prints it")
        p.add_argument("--repo", help="repository folder (default: the one shipped with modbench)")
        p.set_defaults(func=func)

    p = sub.add_parser("similarity", help="rank the stored modules for each module of a task")
    p.add_argument("task", help="task id, e.g. modbench/FetchPush-v0")
    p.add_argument("--repo", help="repository folder (default: the one shipped with modbench)")
    p.add_argument(
        "--probe", type=_non_negative, default=0, metavar="EPISODES",
        help="also measure each compatible module's zero-shot success over EPISODES episodes",
    )  # fmt: skip
    p.add_argument(
        "--hidden", type=_positive, nargs="+", default=[256, 256, 256],
        help="hidden layer sizes of the target agent (default 256 256 256, the thesis')",
    )  # fmt: skip
    p.set_defaults(func=cmd_similarity)

    p = sub.add_parser(
        "scenarios",
        help="list the transfer scenarios (thesis Scenarios 1 and 2, ...), or check a file of yours",
    )
    p.add_argument(
        "--file", help="a scenario file of yours (README: Scenarios of your own): list and check it"
    )
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser(
        "fidelity", help="compare ddpg_her with SB3 DDPG+HER over the run directories in a folder"
    )
    p.add_argument("folder", help="folder of run directories written by 'modbench train'")
    p.set_defaults(func=cmd_fidelity)

    perf = sub.add_parser("perf", help="speed measurements, printed side by side in one run")
    perf_sub = perf.add_subparsers(dest="what", required=True, metavar="WHAT", parser_class=_Parser)
    p = perf_sub.add_parser("adapters", help="steps/s of each adapter vs the raw simulator env it wraps")
    p.add_argument(
        "--task", action="append", help="task id (repeatable; default: every adapter with a raw env)"
    )
    p.add_argument("--steps", type=int, default=4000, help="steps per env and task (default 4000)")
    p.add_argument("--chunks", type=int, default=10, help="alternating chunks the steps are split into")
    p.add_argument("--min-ratio", type=float, default=0.95, help="fail below this adapter/raw ratio")
    p.set_defaults(func=cmd_perf_adapters)
    p = perf_sub.add_parser(
        "learner",
        help="learner update vs its arithmetic floor; a thesis epoch per phase; training loop vs SB3; memory",
    )
    p.add_argument("--task", default="modbench/FetchPush-v0", help="task of the training-loop comparison")
    p.add_argument("--calls", type=_positive, default=400, help="updates timed per candidate (default 400)")
    p.add_argument("--cycles", type=_positive, default=5, help="cycles per training-loop round (default 5)")
    p.add_argument("--rounds", type=_positive, default=2, help="alternating rounds per agent (default 2)")
    p.add_argument(
        "--breakdown-cycles", type=_positive, default=5,
        help="cycles the per-phase breakdown is measured over, then scaled to a thesis epoch (default 5)",
    )  # fmt: skip
    p.add_argument("--threads", type=_positive, default=1, help="torch threads (default 1)")
    p.set_defaults(func=cmd_perf_learner)
    p = perf_sub.add_parser("runner", help="wall time of a profile with 1 and with N local workers")
    p.add_argument("--profile", default="ci", help="matrix profile to time (default ci)")
    p.add_argument("--workers", type=_positive, default=2, help="the N of the comparison (default 2)")
    p.add_argument("--min-speedup", type=float, default=1.8, help="fail below this speed-up (default 1.8)")
    p.set_defaults(func=cmd_perf_runner)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # recorded next to what a command writes
    level = logging.INFO if args.verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    for handler in logging.getLogger().handlers:  # a run's own log (log.txt) may ask for more
        handler.setLevel(level)
    _quiet_simulators()
    from modbench.builtins import load_builtin_agents, load_builtin_tasks

    try:
        load_builtin_tasks()
        load_builtin_agents()
        return int(args.func(args))
    except ModbenchError as error:
        print(f"modbench: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as error:  # a folder that cannot be written (read-only, a full disk, a file in the way)
        where = f"{error.filename}: " if error.filename else ""
        print(f"modbench: error: {where}{error.strerror or error}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("modbench: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
