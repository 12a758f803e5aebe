"""Replays: runs of a matrix that repeat committed runs, compared with them row by row.

A matrix's ``replays`` names results folders (the committed thesis campaign, say). Each finished
run of the matrix is matched with the finished run there of the same scenario, arm, seed, agent,
task, settings, files and budget but for the epoch cap (a replay may be a prefix of a longer run,
or of one the stop rule ended). The two curves are compared over the evaluations both have:

- **identical**: every compared row equal in every column but the wall time;
- **within noise**: the same epochs and env steps, and every success rate (the task's and each
  module's, each a fraction of ``n`` test episodes) within the binomial noise of two independent
  evaluations: ``|a - b| <= z * sqrt(2 p (1 - p) / n)``, ``p`` the two rates' mean (kept at least
  ``1 / (2 n)`` from 0 and 1), ``z`` the two-sided normal quantile of ``NOISE_ALPHA`` divided over
  every compared rate (Bonferroni);
- **different**: otherwise.

Training is seeded and runs one torch thread, so on the same CPU model with the same packages a
replay is expected to be identical. The same model name is not enough: one name ("AMD EPYC")
covers processors whose kernels sum floats differently, so a CPU counts as the same only where
both runs recorded its vendor, family, model and stepping and torch's kernel instruction set
(``provenance.cpu_identity``). Another CPU model may round floating-point sums differently;
from the first rounding that differs, the two runs are two draws of the same seed, and only their
first evaluations can be expected within noise. Each row therefore names both CPUs and the
packages that differ.

What the replayed folders themselves answer (``replayed_folder``): each arm's seeds and the
epochs at which they reached the threshold, and the thesis claims their runs decide, which a
replay's report states first (``answer_arms``, ``answer``).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from statistics import NormalDist
from typing import Any

from modbench.analysis.claims import NOT_MEASURED, Claim, thesis_claims
from modbench.analysis.metric_table import metric_rows
from modbench.analysis.results import load_result_set
from modbench.analysis.run_table import RunRow, run_rows
from modbench.core.provenance import cpu_label, same_cpu, short_commit
from modbench.core.records import KEY_FIELDS
from modbench.experiments.floors import recorded_floors
from modbench.experiments.store import RunRecord, read_run, read_runs

IDENTICAL, WITHIN_NOISE, DIFFERENT, NO_ORIGINAL = "identical", "within noise", "different", "no original"
NOISE_ALPHA = 0.05  # family-wise: over every success rate a replay compares
IGNORED_COLUMNS = ("wall_s",)  # columns that differ between two runs of the same computation
BUDGET_CAP = "epochs"  # the budget field a replay may set lower (or higher) than its original


@dataclass(frozen=True)
class CurveMatch:
    """Two curves compared over their common evaluations."""

    verdict: str  # IDENTICAL, WITHIN_NOISE or DIFFERENT (NO_ORIGINAL: nothing to compare with)
    evaluations: int  # rows compared (epoch 0 included)
    largest_gap: float  # the largest |replay - original| over the compared success rates
    band: float  # the noise band at that rate (the gap allowed there)
    first_difference: int | None  # the first epoch at which a compared column differs (None: none)


@dataclass(frozen=True)
class ReplayRow:
    """One run of the matrix and the committed run it replays."""

    key: str
    scenario: str
    arm: str
    seed: int
    original: str  # the original run's folder, "" when none matches
    verdict: str  # IDENTICAL, WITHIN_NOISE, DIFFERENT or NO_ORIGINAL
    evaluations: int
    largest_gap: float
    band: float
    first_difference: int | None
    cpu: str
    original_cpu: str
    same_cpu: bool | None  # None: the same CPU name, but a run did not record the processor's identity
    packages_differ: tuple[str, ...]  # "name a -> b" for each package whose version differs
    original_commit: str
    commit: str
    success: tuple[float, ...] = ()  # the replay's task success at each of its evaluations
    original_success: tuple[float, ...] = ()  # the original's, every evaluation it has

    @property
    def same_machine_kind(self) -> bool:
        """The same CPU model and packages: where a replay is expected to be identical."""
        return self.same_cpu is True and not self.packages_differ

    @property
    def explanation(self) -> str:
        """Why the verdict is what one should expect, or is not."""
        if self.verdict == NO_ORIGINAL:
            return "no finished run in the replayed folders has this configuration"
        where = (
            "same CPU model and packages"
            if self.same_machine_kind
            else "; ".join(
                ([f"another CPU ({self.original_cpu})"] if self.same_cpu is False else [])
                + (
                    [f"a CPU of the same name ({self.original_cpu}), its family and model not recorded"]
                    if self.same_cpu is None
                    else []
                )
                + ([f"packages differ: {', '.join(self.packages_differ)}"] if self.packages_differ else [])
            )
        )
        if self.verdict == IDENTICAL:
            return f"{where}: every compared row equal"
        first = f"; first difference at epoch {self.first_difference}"
        if self.same_machine_kind:
            return f"{where}, yet the rows differ{first}: the run is not deterministic here"
        return f"{where}: floating-point sums may round differently{first}"


def compare_curves(
    replay: list[dict[str, float]], original: list[dict[str, float]], test_episodes: int
) -> CurveMatch:
    """Compare two curves (rows of ``curve.csv``) over the evaluations both have."""
    n = min(len(replay), len(original))
    columns = [c for c in replay[0] if c in original[0] and c not in IGNORED_COLUMNS] if n else []
    first = next(
        (int(replay[i]["epoch"]) for i in range(n) if any(replay[i][c] != original[i][c] for c in columns)),
        None,
    )
    rates = [c for c in columns if c == "success_rate" or c.startswith("success/")]
    pairs = [(replay[i][c], original[i][c]) for i in range(n) for c in rates]
    z = NormalDist().inv_cdf(1 - NOISE_ALPHA / (2 * max(1, len(pairs))))
    largest, band = 0.0, _band(0.0, 0.0, test_episodes, z)
    same_grid = all(replay[i][c] == original[i][c] for i in range(n) for c in ("epoch", "env_steps"))
    within = same_grid and n > 0
    for a, b in pairs:
        allowed = _band(a, b, test_episodes, z)
        if abs(a - b) > allowed:
            within = False
        if abs(a - b) > largest:
            largest, band = abs(a - b), allowed
    verdict = IDENTICAL if n and first is None else WITHIN_NOISE if within else DIFFERENT
    return CurveMatch(verdict, n, largest, band, first)


def _band(a: float, b: float, n: int, z: float) -> float:
    """The gap two rates of ``n`` test episodes each may show by chance at quantile ``z``."""
    edge = 1 / (2 * n)
    p = min(max((a + b) / 2, edge), 1 - edge)
    return z * math.sqrt(2 * p * (1 - p) / n)


def match_key(config: dict[str, Any]) -> str:
    """What a replay and its original share: the fields of the config its run key hashes
    (``KEY_FIELDS``), the budget without its epoch cap, as canonical text."""
    keyed = {k: config[k] for k in KEY_FIELDS if k in config}
    keyed["budget"] = {k: v for k, v in (config.get("budget") or {}).items() if k != BUDGET_CAP}
    return json.dumps(keyed, sort_keys=True, default=str)


def _originals(folders: list[Path]) -> dict[str, RunRecord]:
    """Every sound finished run of ``folders`` by its ``match_key`` (the first folder wins; a
    corrupted one is left out: the original's own report names it, it cannot be replayed)."""
    found: dict[str, RunRecord] = {}
    for folder in folders:
        for record in read_runs(folder)[0].values():
            found.setdefault(match_key(record.config), record)
    return found


def replay_rows(run_dirs: list[Path], folders: list[Path]) -> list[ReplayRow]:
    """One row per finished run in ``run_dirs``, compared with its original in ``folders``."""
    originals = _originals(folders)
    out = []
    for run_dir in run_dirs:
        run = read_run(run_dir)
        rows, provenance = run.rows, run.provenance
        original = originals.get(match_key(run.config))
        if original is None:
            match = CurveMatch(NO_ORIGINAL, 0, 0.0, 0.0, None)
        else:
            match = compare_curves(rows, original.rows, run.budget.test_episodes)
        before_provenance = original.provenance if original is not None else {}
        out.append(
            ReplayRow(
                key=run.key,
                scenario=run.scenario,
                arm=run.arm,
                seed=run.seed,
                original=str(original.run_dir) if original is not None else "",
                verdict=match.verdict,
                evaluations=match.evaluations,
                largest_gap=match.largest_gap,
                band=match.band,
                first_difference=match.first_difference,
                cpu=cpu_label(provenance),
                original_cpu=cpu_label(before_provenance) if original is not None else "",
                same_cpu=same_cpu(before_provenance, provenance) if original is not None else None,
                packages_differ=_packages_differ(before_provenance, provenance)
                if original is not None
                else (),
                original_commit=short_commit(before_provenance),
                commit=short_commit(provenance),
                success=_success(rows),
                original_success=_success(original.rows) if original is not None else (),
            )
        )
    return out


def _success(rows: list[dict[str, float]]) -> tuple[float, ...]:
    return tuple(row["success_rate"] for row in rows)


def _packages_differ(original: dict[str, Any], replay: dict[str, Any]) -> tuple[str, ...]:
    before, after = original.get("packages"), replay.get("packages")
    if not isinstance(before, dict) or not isinstance(after, dict):
        return ("unknown",)
    before = {**before, "python": original.get("python")}
    after = {**after, "python": replay.get("python")}
    names = sorted(set(before) | set(after))
    return tuple(
        f"{n} {before.get(n, 'absent')} -> {after.get(n, 'absent')}"
        for n in names
        if before.get(n) != after.get(n)
    )


# --- what the replayed folders answer ------------------------------------------------------------


@dataclass(frozen=True)
class ArmAnswer:
    """What one arm of a replayed folder shows at the task level: each seed's epochs to the
    threshold (by the running mean; None: not reached by its last epoch)."""

    scenario: str
    arm: str
    decomposition: str
    seeds: tuple[int, ...]
    epochs_to_threshold: tuple[int | None, ...]
    last_epochs: tuple[int, ...]

    @property
    def text(self) -> str:
        reached = [e for e in self.epochs_to_threshold if e is not None]
        censored = [
            last for e, last in zip(self.epochs_to_threshold, self.last_epochs, strict=True) if e is None
        ]
        parts = [f"{len(reached)} of {len(self.seeds)} seed{'s' if len(self.seeds) > 1 else ''}"]
        if reached:
            parts.append("at epoch" + ("s " if len(reached) > 1 else " ") + ", ".join(map(str, reached)))
        if censored:
            parts.append(
                "not by epoch" + ("s " if len(censored) > 1 else " ") + ", ".join(map(str, censored))
            )
        return "; ".join(parts)


@dataclass(frozen=True)
class ReplayedFolder:
    """A results folder that the reported runs replay (the committed campaign): each arm's
    task-level answer and the thesis claims as its own runs decide them."""

    root: str
    name: str
    description: str
    runs: int
    arms: list[ArmAnswer]
    claims: list[Claim]


def answer_arms(folders: list[ReplayedFolder]) -> list[tuple[str, ArmAnswer]]:
    """Each arm of the replayed folders once, its seeds pooled over the folders holding it (a
    scenario's DDPG+HER seeds run to another cap, say), with the names of those folders."""
    merged: dict[tuple[str, str, str], tuple[list[str], ArmAnswer]] = {}
    for folder in folders:
        for arm in folder.arms:
            key = (arm.scenario, arm.arm, arm.decomposition)
            if key not in merged:
                merged[key] = ([folder.name], arm)
                continue
            names, seen = merged[key]
            merged[key] = (
                [*names, folder.name],
                dataclasses.replace(
                    seen,
                    seeds=seen.seeds + arm.seeds,
                    epochs_to_threshold=seen.epochs_to_threshold + arm.epochs_to_threshold,
                    last_epochs=seen.last_epochs + arm.last_epochs,
                ),
            )
    return [(", ".join(names), arm) for names, arm in merged.values()]


def answer(folders: list[ReplayedFolder]) -> list[tuple[str, Claim]]:
    """Each thesis claim once, as the folder that measures it decides it (with that folder's
    name); a claim no folder measures, as the first folder states it."""
    out: list[tuple[str, Claim]] = []
    texts = list(dict.fromkeys(c.claim for f in folders for c in f.claims))
    for text in texts:
        stated = [(f.name, c) for f in folders for c in f.claims if c.claim == text]
        measured = [(name, c) for name, c in stated if c.status != NOT_MEASURED]
        out += measured or [("", stated[0][1])]
    return out


def replayed_folder(root: Path) -> ReplayedFolder:
    """The task-level answer and the thesis claims of the finished runs of a replayed folder
    (only read: its floors as its ``floors.json`` records them)."""
    results = load_result_set(root)
    floors = recorded_floors([s.target for s in results.scenarios], root)
    rows = metric_rows(results, floors={t: f.floor for t, f in floors.items() if f.floor is not None})
    arms: dict[tuple[str, str], list[RunRow]] = {}
    for run in run_rows(results):
        arms.setdefault((run.scenario, run.arm), []).append(run)
    answers = [
        ArmAnswer(
            scenario,
            arm,
            runs[0].decomposition.split(" ")[0],
            tuple(r.seed for r in runs),
            tuple(int(r.ttt_epochs) if math.isfinite(r.ttt_epochs) else None for r in runs),
            tuple(r.last_epoch for r in runs),
        )  # fmt: skip
        for (scenario, arm), runs in arms.items()
    ]
    count = sum(len(a.seeds) for a in answers)
    return ReplayedFolder(
        str(root), results.name, results.description, count, answers, thesis_claims(results, rows)
    )
