"""``modbench fidelity`` and ``modbench perf``: developer measurements (``modbench.dev``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from modbench.cli.args import (
    Parser,
    add_command,
    positive,
)
from modbench.core.errors import ModbenchError
from modbench.core.registry import task_spec


def cmd_fidelity(args: argparse.Namespace) -> int:
    """compare ddpg_her with SB3 DDPG+HER over the run directories in a folder"""
    from modbench.dev.fidelity import markdown, write_summary

    root = Path(args.folder)
    if not root.is_dir():
        raise ModbenchError(f"{root} is not a folder of run directories")
    print(markdown(write_summary(root)))
    print(f"wrote {root / 'summary.json'} and {root / 'summary.md'}")
    return 0


def cmd_perf_adapters(args: argparse.Namespace) -> int:
    """steps/s of each adapter vs the raw simulator env it wraps"""
    from tqdm import tqdm

    from modbench.core.registry import task_ids
    from modbench.dev.perf import adapter_overhead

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
    """learner update vs its arithmetic floor; a thesis epoch per phase, with the bounds this core
    sets on the loop and the evaluation; training loop vs SB3; memory

    Targets: the update within 1.25x the arithmetic floor (its matrix products alone), each
    agent's training loop at 0.8 or more of the per-core limit (MuJoCo's physics alone and every
    update at the floor), and an evaluation of 100 test episodes at most 8% of a thesis epoch.
    Two bounds say whether this core can meet them at all: the loop of nothing but physics and
    updates at the cheapest eager update measured, and the evaluation's physics alone. Run it on a
    quiet machine: the exit status is 1 when a target is missed."""
    import torch

    from modbench.dev.learner_perf import learner_report

    torch.set_num_threads(args.threads)
    print(f"torch threads: {args.threads}; timings side by side, alternating chunks", flush=True)
    passed = learner_report(args.task, args.calls, args.cycles, args.rounds, args.breakdown_cycles)
    return 0 if passed else 1


def cmd_perf_runner(args: argparse.Namespace) -> int:
    """wall time of a profile with 1 and with N local workers"""
    from modbench.dev.perf import runner_speedup

    seconds = runner_speedup(args.profile, (1, args.workers))
    one, many = seconds[1], seconds[args.workers]
    print(f"profile {args.profile}, local backend, wall seconds of the whole matrix:")
    print(f"  1 worker   {one:8.1f} s")
    print(f"  {args.workers} workers  {many:8.1f} s")
    ok = one / many >= args.min_speedup
    print(f"  speed-up = {one / many:.2f}  ({'ok' if ok else 'FAIL'}: >= {args.min_speedup})")
    return 0 if ok else 1


def add_parsers(sub: Any) -> None:
    """Add the fidelity, perf commands to the subparsers ``sub``."""
    p = add_command(sub, "fidelity", cmd_fidelity)
    p.add_argument("folder", help="folder of run directories written by 'modbench train'")

    perf = sub.add_parser("perf", help="speed measurements, printed side by side in one run")
    perf_sub = perf.add_subparsers(dest="what", required=True, metavar="WHAT", parser_class=Parser)
    p = add_command(perf_sub, "adapters", cmd_perf_adapters)
    p.add_argument(
        "--task", action="append", help="task id (repeatable; default: every adapter with a raw env)"
    )
    p.add_argument("--steps", type=int, default=4000, help="steps per env and task (default 4000)")
    p.add_argument("--chunks", type=int, default=10, help="alternating chunks the steps are split into")
    p.add_argument("--min-ratio", type=float, default=0.95, help="fail below this adapter/raw ratio")
    p = add_command(perf_sub, "learner", cmd_perf_learner)
    p.add_argument("--task", default="modbench/FetchPush-v0", help="task of the training-loop comparison")
    p.add_argument("--calls", type=positive, default=400, help="updates timed per candidate (default 400)")
    p.add_argument("--cycles", type=positive, default=5, help="cycles per training-loop round (default 5)")
    p.add_argument("--rounds", type=positive, default=2, help="alternating rounds per agent (default 2)")
    p.add_argument(
        "--breakdown-cycles", type=positive, default=5,
        help="cycles the per-phase breakdown is measured over, then scaled to a thesis epoch (default 5)",
    )  # fmt: skip
    p.add_argument("--threads", type=positive, default=1, help="torch threads (default 1)")
    p = add_command(perf_sub, "runner", cmd_perf_runner)
    p.add_argument("--profile", default="ci", help="matrix profile to time (default ci)")
    p.add_argument("--workers", type=positive, default=2, help="the N of the comparison (default 2)")
    p.add_argument("--min-speedup", type=float, default=1.8, help="fail below this speed-up (default 1.8)")
