"""The ``modbench`` command line (also ``python -m modbench``): one module per group of commands."""

from __future__ import annotations

import argparse
import logging
import os
import sys
import warnings
from collections.abc import Sequence

from modbench.cli import dev, modules, results, runs, tasks
from modbench.cli.args import EXIT_USAGE, Parser
from modbench.core.errors import ModbenchError


def _quiet_simulators() -> None:
    """Silence import-time chatter of simulator packages (notes about other environments)."""
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    os.environ.setdefault("MUJOCO_GL", "egl")
    logging.getLogger("gymnasium_robotics").setLevel(logging.ERROR)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # recorded next to what a command writes
    level = logging.INFO if args.verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    for handler in logging.getLogger().handlers:  # a run's own log (log.txt) may ask for more
        handler.setLevel(level)
    _quiet_simulators()
    from modbench.experiments.builtins import load_builtin_agents, load_builtin_tasks

    try:
        load_builtin_tasks()
        load_builtin_agents()
        if hasattr(args, "plugin"):  # --plugin FILE: imported before the command looks up a name
            from pathlib import Path

            from modbench.experiments.plugins import load_plugins

            args.plugins = load_plugins(args.plugin, Path.cwd(), "--plugin")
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


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="modbench",
        description="Benchmark suite for modular transfer RL on robot arms (M-DDPG and baselines).",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)

    for group in (tasks, runs, results, modules, dev):
        group.add_parsers(sub)
    return parser
