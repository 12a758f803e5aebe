"""The ``modbench`` command line (also ``python -m modbench``)."""

from __future__ import annotations

import argparse
import logging
import os
import sys
import warnings
from collections.abc import Sequence

from modbench.errors import ModbenchError

EXIT_USAGE = 2


def _quiet_simulators() -> None:
    """Silence import-time chatter of simulator packages (notes about other environments)."""
    try:  # gymnasium-robotics prints a note about Adroit v1 rewards at every import
        from farama_notifications import notifications

        notifications.pop("gymnasium_robotics", None)
    except ImportError:
        pass
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    os.environ.setdefault("MUJOCO_GL", "egl")
    logging.getLogger("gymnasium_robotics").setLevel(logging.ERROR)


def cmd_tasks(args: argparse.Namespace) -> int:
    from modbench.registry import task_ids, task_spec

    rows = []
    for task_id in task_ids():
        spec = task_spec(task_id)
        graph = " -> ".join(f"{m.name}[{m.skill}]" for m in spec.modules)
        rows.append((task_id, spec.simulator, spec.robot, str(spec.max_episode_steps), graph))
    header = ("task", "simulator", "robot", "T", "modules (graph)")
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    for row in [header, *rows]:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip())
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from modbench.checks import check_task
    from modbench.registry import task_spec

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
    from modbench.registry import task_ids, task_spec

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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="modbench",
        description="Benchmark suite for modular transfer RL on robot arms (M-DDPG and baselines).",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("tasks", help="list every registered task with its simulator and modules")
    p.set_defaults(func=cmd_tasks)

    p = sub.add_parser("check", help="run check_task on a task and print each check's result")
    p.add_argument("task", help="task id, e.g. modbench/FetchPush-v0 (see 'modbench tasks')")
    p.add_argument("--seed", type=int, default=0, help="seed of the checks' episodes (default 0)")
    p.set_defaults(func=cmd_check)

    perf = sub.add_parser("perf", help="speed measurements, printed side by side in one run")
    perf_sub = perf.add_subparsers(dest="what", required=True, metavar="WHAT")
    p = perf_sub.add_parser("adapters", help="steps/s of each adapter vs the raw simulator env it wraps")
    p.add_argument(
        "--task", action="append", help="task id (repeatable; default: every adapter with a raw env)"
    )
    p.add_argument("--steps", type=int, default=4000, help="steps per env and task (default 4000)")
    p.add_argument("--chunks", type=int, default=10, help="alternating chunks the steps are split into")
    p.add_argument("--min-ratio", type=float, default=0.95, help="fail below this adapter/raw ratio")
    p.set_defaults(func=cmd_perf_adapters)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    _quiet_simulators()
    from modbench.registry import load_builtin_tasks

    try:
        load_builtin_tasks()
        return int(args.func(args))
    except ModbenchError as error:
        print(f"modbench: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("modbench: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
