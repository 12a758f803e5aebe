"""Argument types, the budget and runner flags and small printing helpers the commands share."""

from __future__ import annotations

import argparse
import inspect
import json
import os
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, NoReturn

from modbench.core.errors import ModbenchError

if TYPE_CHECKING:
    from modbench.core.budget import Budget


EXIT_USAGE = 2


class Parser(argparse.ArgumentParser):
    """Usage errors as one line (plus where to get help) and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def add_command(sub: Any, name: str, func: Callable[[argparse.Namespace], int]) -> Parser:
    """The sub-command ``name`` of the subparsers ``sub``, run as ``func(args)``. Its help is
    ``func``'s docstring: the first paragraph is its line in the command list, the rest what its
    own ``--help`` says."""
    paragraphs = [" ".join(p.split()) for p in (inspect.getdoc(func) or "").split("\n\n")]
    if not paragraphs[0]:
        raise TypeError(f"command {name!r}: {func.__name__} has no docstring to take its help from")
    parser: Parser = sub.add_parser(name, help=paragraphs[0], description=" ".join(paragraphs[1:]) or None)
    parser.set_defaults(func=func)
    return parser


def positive(value: str) -> int:
    number = int(value)
    if number < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {number}")
    return number


def non_negative(value: str) -> int:
    number = int(value)
    if number < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {number}")
    return number


def seed_number(value: str) -> int:
    from modbench.core.validate import is_seed

    number = non_negative(value)
    if not is_seed(number):
        raise argparse.ArgumentTypeError(f"a seed lies in [0, 2**63 - 1], got {number}")
    return number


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


def add_budget_arguments(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """One flag per ``Budget`` field (``--epochs``, ``--cycles``, ...), defaults from ``Budget``."""
    from dataclasses import fields

    from modbench.core.budget import Budget

    for f in fields(Budget):
        kind = float if f.name == "stop_at_success" else non_negative if f.name == "epochs" else positive
        shown = "" if f.default is None else f" (default {f.default})"
        p.add_argument(f"--{f.name.replace('_', '-')}", type=kind, help=f"{BUDGET_HELP[f.name]}{shown}")
    p.add_argument("--device", default="cpu", help="torch device: cpu (default) or cuda")
    p.add_argument("--threads", type=positive, default=1, help="torch threads (default 1)")


def budget_fields(args: argparse.Namespace) -> dict[str, Any]:
    """The budget fields given on the command line (the others keep ``Budget``'s defaults)."""
    from dataclasses import fields

    from modbench.core.budget import Budget

    return {f.name: getattr(args, f.name) for f in fields(Budget) if getattr(args, f.name, None) is not None}


def budget_from(args: argparse.Namespace) -> Budget:
    from modbench.core.budget import Budget

    return Budget(**budget_fields(args))


def add_runner_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--workers", type=positive, default=max(1, (os.cpu_count() or 1) - 1),
        help=f"worker processes, one torch thread each (default: the cores but one, here "
        f"{max(1, (os.cpu_count() or 1) - 1)})",
    )  # fmt: skip
    p.add_argument(
        "--backend", choices=["local", "ray"], default="local",
        help="local: a process pool on this machine (default); ray: Ray tasks (local instance or --address)",
    )  # fmt: skip
    p.add_argument("--address", help="address of an existing Ray cluster (with --backend ray)")


def add_tensorboard_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--tensorboard", action="store_true",
        help="also write each epoch's scalars (test and module success, hand-over, return) into "
        "RUN/tensorboard/ as the run trains: tensorboard --logdir FOLDER; not part of the run key",
    )  # fmt: skip


def parse_settings(pairs: list[str]) -> dict[str, object]:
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
        except RecursionError:
            raise ModbenchError(f"--set {key}: the value is nested too deeply") from None
        if isinstance(settings[key], list):
            settings[key] = tuple(settings[key])  # type: ignore[arg-type]
    return settings


def print_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    for row in [header, *rows]:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip())


def add_plugin_argument(p: argparse.ArgumentParser) -> None:
    """``--plugin FILE`` (repeatable): the plugins ``modbench.cli.main`` loads into ``args.plugins``."""
    p.add_argument(
        "--plugin", action="append", default=[], metavar="FILE",
        help="a Python file (or dotted module name) registering agents or tasks of your own, imported "
        "first (repeatable; README: Plugins)",
    )  # fmt: skip
