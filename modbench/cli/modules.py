"""``modbench repo`` (the module repository) and ``modbench similarity``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from modbench.cli.args import (
    EXIT_USAGE,
    Parser,
    add_command,
    add_plugin_argument,
    non_negative,
    positive,
    print_table,
)
from modbench.core.registry import task_spec

if TYPE_CHECKING:
    from modbench.mddpg.repository import ModuleRepository


def _repository(args: argparse.Namespace) -> ModuleRepository:
    from modbench.mddpg.repository import SHIPPED, ModuleRepository, RepositoryError

    if args.repo is not None and not Path(args.repo).is_dir():
        raise RepositoryError(f"{args.repo}: no such module repository (a folder); check --repo")
    return ModuleRepository(args.repo or SHIPPED)


def cmd_repo_ls(args: argparse.Namespace) -> int:
    """list the stored modules with their descriptors (a malformed entry: one line, exit code 2)"""
    from modbench.mddpg.repository import RepositoryError

    repository = _repository(args)
    rows, bad = [], []
    for entry_id in repository.ids():
        try:
            d = repository.descriptor(entry_id)
        except RepositoryError as error:
            bad.append(str(error))
            continue
        except OSError as error:  # an entry this user cannot read
            bad.append(f"{error.filename or repository.root / entry_id}: {error.strerror or error}")
            continue
        rows.append(
            (d.id, d.task, d.module, d.skill, "+".join(d.features), str(d.seed),
             str(d.extra.get("epochs_trained", "")), str(d.env_steps), f"{d.final_success:.2f}")
        )  # fmt: skip
    print(f"repository {repository.root}: {len(rows)} module(s)")
    if rows:
        print_table(
            ("id", "task", "module", "skill", "features", "seed", "epochs", "env steps", "success"), rows
        )
    for line in bad:  # a malformed entry is bad input (README, "Bad input"): one line each, exit 2
        print(f"modbench: error: {' '.join(line.split())}", file=sys.stderr)
    return EXIT_USAGE if bad else 0


def cmd_repo_show(args: argparse.Namespace) -> int:
    """print one module's descriptor and verify its weights"""
    repository = _repository(args)
    stored = repository.load(args.id)  # checks files and the weights' sha256
    print(json.dumps(stored.descriptor.to_json(), indent=2, sort_keys=True))
    params = sum(
        int(np.prod(t.shape)) for k, t in stored.tensors.items() if k.startswith(("actor.", "critic."))
    )
    print(f"weights: sha256 verified, {len(stored.tensors)} tensors, {params} network parameters")
    return 0


def cmd_repo_rm(args: argparse.Namespace) -> int:
    """remove one module"""
    repository = _repository(args)
    repository.remove(args.id)
    print(f"removed {args.id} from {repository.root}")
    return 0


def cmd_similarity(args: argparse.Namespace) -> int:
    """rank the stored modules for each module of a task"""
    from modbench.core.features import FeatureLayout
    from modbench.mddpg.probe import probe_success
    from modbench.mddpg.similarity import probed_ranking, rank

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
        print_table(
            (score, f"probe ({args.probe} ep.)" if args.probe else "", "stored module", "skill", ""), rows
        )
    return 0


def add_parsers(sub: Any) -> None:
    """Add the repo, similarity commands to the subparsers ``sub``."""
    repo = sub.add_parser("repo", help="the module repository: list, show, remove trained modules")
    repo_sub = repo.add_subparsers(dest="what", required=True, metavar="WHAT", parser_class=Parser)
    for name, func in (("ls", cmd_repo_ls), ("show", cmd_repo_show), ("rm", cmd_repo_rm)):
        p = add_command(repo_sub, name, func)
        if name != "ls":
            p.add_argument("id", help="module id, as 'modbench repo ls' prints it")
        p.add_argument("--repo", help="repository folder (default: the one shipped with modbench)")
        add_plugin_argument(p)  # the skills (and tasks) of plugins' modules are known

    p = add_command(sub, "similarity", cmd_similarity)
    p.add_argument("task", help="task id, e.g. modbench/FetchPush-v0")
    p.add_argument("--repo", help="repository folder (default: the one shipped with modbench)")
    add_plugin_argument(p)
    p.add_argument(
        "--probe", type=non_negative, default=0, metavar="EPISODES",
        help="also measure each compatible module's zero-shot success over EPISODES episodes",
    )  # fmt: skip
    p.add_argument(
        "--hidden", type=positive, nargs="+", default=[256, 256, 256],
        help="hidden layer sizes of the target agent (default 256 256 256, the thesis')",
    )  # fmt: skip
