"""``modbench tasks``, ``agents``, ``decompositions``, ``check`` and ``scenarios``: what can be run."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from modbench.cli.args import (
    add_command,
    add_plugin_argument,
    print_table,
)
from modbench.core.registry import task_spec

if TYPE_CHECKING:
    from modbench.core.spec import ModuleSpec


def cmd_tasks(args: argparse.Namespace) -> int:
    """list every registered task with its simulator and modules"""
    from modbench.core.decompose import shipped
    from modbench.core.registry import task_ids

    rows = []
    for task_id in task_ids():
        spec = task_spec(task_id)
        graph = " -> ".join(f"{m.name}[{m.skill}]" for m in spec.modules)
        names = ", ".join(shipped().names(task_id))
        rows.append((task_id, spec.simulator, spec.robot, str(spec.max_episode_steps), graph, names))
    print_table(("task", "simulator", "robot", "T", "modules (graph)", "decompositions"), rows)
    return 0


def agent_settings(name: str) -> list[tuple[str, str, str]]:
    """(setting, type, default) of an agent's own settings: the fields of its ``Settings`` dataclass
    (a learner agent's, or a plugin agent's that declares one), else its constructor's keyword
    parameters."""
    import dataclasses
    import inspect
    import typing

    from modbench.learn.agents import agent_factory

    factory = agent_factory(name)
    declared = getattr(factory, "Settings", None) if isinstance(factory, type) else None
    if isinstance(declared, type) and dataclasses.is_dataclass(declared):
        hints = typing.get_type_hints(declared)
        out = []
        for f in dataclasses.fields(declared):
            default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
            out.append((f.name, _type_name(hints[f.name]), repr(default)))
        return out
    parameters = inspect.signature(factory).parameters.values()
    return [(p.name, str(p.annotation), repr(p.default)) for p in parameters if p.kind is p.KEYWORD_ONLY
            or (p.kind is p.POSITIONAL_OR_KEYWORD and p.name != "device")]  # fmt: skip


def _type_name(hint: Any) -> str:
    return str(hint).replace("typing.", "") if not isinstance(hint, type) else hint.__name__


def cmd_agents(args: argparse.Namespace) -> int:
    """list every agent with its settings (type, default), for --set and a matrix's settings"""
    import dataclasses
    import typing

    from modbench.learn.agents import agent_factory, agent_names
    from modbench.learn.base import LearnerAgent
    from modbench.learn.ddpg import DDPGConfig

    for name in agent_names():
        factory = agent_factory(name)
        doc = (getattr(factory, "__doc__", None) or "").strip().splitlines()
        print(f"{name}" + (f": {doc[0]}" if doc else ""))
        rows = agent_settings(name)
        for setting, kind, default in rows:
            print(f"    {setting:16} {kind:28} default {default}")
        if not rows:
            print("    (no settings of its own)")
        if isinstance(factory, type) and issubclass(factory, LearnerAgent):
            print("    and device (cpu | cuda) and the DDPG settings below")
        else:
            print("    and device (cpu | cuda)")
    hints = typing.get_type_hints(DDPGConfig)
    print("DDPG settings of every agent built on the shared learner (baselines HER's defaults):")
    for f in dataclasses.fields(DDPGConfig):
        print(f"    {f.name:16} {_type_name(hints[f.name]):28} default {f.default!r}")
    return 0


def _schema_epilog(parser: argparse.ArgumentParser) -> None:
    """``parser``'s help ends with the decomposition schema (``modbench.core.decompose.schema_help``),
    kept as written; its description wrapped by hand."""
    import textwrap

    from modbench.core.decompose import schema_help

    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.description = textwrap.fill(parser.description or "", width=100)
    parser.epilog = schema_help()


def _module_line(module: ModuleSpec, successor: str | None) -> str:
    height = "" if module.subgoal_height is None else f" at {module.subgoal_height:g} m"
    line = (
        f"{module.name}[{module.skill}]: {module.achieved} -> {module.subgoal}{height} "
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
    """list each task's decompositions (its modules, sub-goals and hand-overs), or check a file

    List the named decompositions of a task (or of every task): each module's sub-goal, success threshold
    and hand-over. An arm picks one with the agent setting decomposition (--set decomposition=behind, or a
    file: decomposition=my.toml or my.toml:NAME). With --file, read and check a decomposition file of your
    own against the tasks it names.
    """
    from modbench.core.decompose import load_decompositions, shipped
    from modbench.core.registry import task_ids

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
    """run check_task on a task and print each check's result"""
    from modbench.core.checks import check_task

    spec = task_spec(args.task)  # unknown ids fail here, before any simulator is loaded
    results = check_task(spec, seed=args.seed)
    width = max(len(r.name) for r in results)
    for r in results:
        print(f"{'PASS' if r.passed else 'FAIL'}  {r.name.ljust(width)}  {r.message}")
    failed = [r.name for r in results if not r.passed]
    print(f"{args.task}: {len(results) - len(failed)}/{len(results)} checks passed")
    return 1 if failed else 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    """list the transfer scenarios (thesis Scenarios 1 and 2, ...), or check a file of yours"""
    from modbench.experiments.scenarios import load_scenarios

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


def add_parsers(sub: Any) -> None:
    """Add the tasks, decompositions, check, scenarios commands to the subparsers ``sub``."""
    add_plugin_argument(add_command(sub, "tasks", cmd_tasks))

    add_plugin_argument(add_command(sub, "agents", cmd_agents))

    p = add_command(sub, "decompositions", cmd_decompositions)
    _schema_epilog(p)
    p.add_argument("task", nargs="?", help="a task id (default: every task)")
    p.add_argument("--file", help="a decomposition file (TOML) to check and list instead of the shipped ones")
    add_plugin_argument(p)

    p = add_command(sub, "check", cmd_check)
    p.add_argument("task", help="task id, e.g. modbench/FetchPush-v0 (see 'modbench tasks')")
    p.add_argument("--seed", type=int, default=0, help="seed of the checks' episodes (default 0)")
    add_plugin_argument(p)

    p = add_command(sub, "scenarios", cmd_scenarios)
    p.add_argument(
        "--file", help="a scenario file of yours (README: Scenarios of your own): list and check it"
    )
    add_plugin_argument(p)
