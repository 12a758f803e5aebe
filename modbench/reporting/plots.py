"""The report's plots, each returned as a PNG data URI (embedded in the HTML: no external files)."""

from __future__ import annotations

import base64
import io
from typing import Any

import numpy as np

from modbench.analysis.aggregate_table import Aggregate
from modbench.analysis.measures import curve_band
from modbench.analysis.metric_table import MetricRow
from modbench.analysis.metrics import THRESHOLD
from modbench.analysis.replay import NO_ORIGINAL, ReplayRow
from modbench.analysis.results import TASK, ResultSet
from modbench.analysis.stats import interval_label
from modbench.experiments.similarities import read_similarity

REFERENCE_STYLE = {"linestyle": "--"}
FLOOR_STYLE = {"color": "black", "linewidth": 0.9, "linestyle": (0, (5, 3))}  # dashed: the trivial floor


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import seaborn as sns

    sns.set_theme(style="whitegrid", context="paper")
    return plt


def png_data_uri(figure: Any) -> str:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    _pyplot().close(figure)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def _colors(arms: list[str]) -> dict[str, Any]:
    import seaborn as sns

    return dict(zip(arms, sns.color_palette("tab10", max(3, len(arms))), strict=False))


def _band(
    ax: Any, x: np.ndarray, curves: np.ndarray, label: str, color: Any, reference: bool, own: int
) -> None:
    """Mean and band of ``curves``; from the ``own``-th point on (where some run stopped early and
    its last evaluation is carried on) the mean is dotted and the legend says so."""
    mean, low, high = curve_band(curves)
    style = REFERENCE_STYLE if reference else {}
    band = interval_label(curves.shape[0])
    carried = own < x.size
    shown = f"{label}: {band}" + ("; dotted: stopped runs carried on" if carried else "")
    ax.plot(x[:own], mean[:own], label=shown, color=color, linewidth=1.8, **style)
    if carried:
        ax.plot(x[own - 1 :], mean[own - 1 :], color=color, linewidth=1.2, linestyle=":")
    if np.isfinite(low).all():
        ax.fill_between(x[:own], low[:own], high[:own], color=color, alpha=0.2, linewidth=0)


def scenario_curves(results: ResultSet, scenario: str, arms: list[str], floor: float | None = None) -> str:
    """Test success of the task (thesis Figs. 4-5), then of each module, against env steps: mean and
    band per arm (``curve_band``: range below 5 seeds, 95% CI from 5, none from 1), one panel each;
    ``floor``, the task's trivial floor, is a dashed horizontal line on the task panel."""
    plt = _pyplot()
    info = next(s for s in results.scenarios if s.name == scenario)
    colors = _colors([a for a, _ in info.arms])
    curves = {name: c for name in arms if (c := results.arm(scenario, name)) is not None}
    # one panel per module identity (task, decomposition content, name): same-named modules of two
    # decompositions get a panel each, titled with their decomposition
    modules = list(dict.fromkeys(c.module_id(m) for c in curves.values() for m in c.modules))
    decompositions = {
        c.module_id(m): c.decomposition or "?" for c in curves.values() for m in c.modules
    }  # fmt: skip
    shared = {name for _, _, name in modules if sum(1 for *_, n in modules if n == name) > 1}
    panels: list[tuple[Any, str]] = [("task", f"{info.target.split('/')[-1]}: task success")]
    for mid in modules:
        panels.append((mid, f"module {mid[2]}" + (f" ({decompositions[mid]})" if mid[2] in shared else "")))
    # the task panel large, the modules as small multiples beside it (two rows); the legend below the axes
    modules_shown = len(panels) - 1
    columns = -(-modules_shown // 2)
    fig = plt.figure(figsize=(6.0 + 2.4 * columns, 3.3))
    grid = fig.add_gridspec(2, 1 + columns, width_ratios=[2.6] + [1] * columns, wspace=0.18, hspace=0.55)
    axes = [fig.add_subplot(grid[:, 0])]
    axes += [fig.add_subplot(grid[i % 2, 1 + i // 2]) for i in range(modules_shown)]
    for ax, (quantity, title) in zip(axes, panels, strict=True):
        for name, arm in curves.items():
            if quantity == "task" or (quantity[2] in arm.modules and arm.module_id(quantity[2]) == quantity):
                values = arm.success if quantity == "task" else arm.modules[quantity[2]]
                _band(ax, arm.env_steps, values, name, colors[name], name == info.reference, arm.own_points())
        ax.axhline(THRESHOLD, color="grey", linewidth=0.8, linestyle=":", label=f"{THRESHOLD:.0%}")
        if quantity == "task" and floor is not None:
            ax.axhline(floor, label=f"floor {floor:.3f} (solved at reset)", **FLOOR_STYLE)
        ax.set(title=title, ylim=(-0.03, 1.03))
        ax.xaxis.set_major_formatter(lambda v, _: f"{v / 1000:.0f}k")
        if quantity == "task":
            ax.set_xlabel("env steps")
        else:
            ax.title.set_fontsize(8)
            ax.tick_params(labelsize=7)
    axes[0].set_ylabel("test success rate")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(
        handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=3, fontsize=7, frameon=False
    )
    return png_data_uri(fig)


def reduction_forest(rows: list[MetricRow], scenario: str) -> str | None:
    """The reductions in epochs to the threshold of a scenario's comparisons (against the reference,
    the twins and the declared pairs), task success: each a point with its interval over seeds;
    a censoring bound is an open marker with an arrow-side note, an undefined one is left out."""
    shown = [
        r for r in rows
        if r.scenario == scenario and r.quantity == TASK and r.metric.startswith("ttt_reduction")
        and np.isfinite(r.value)
    ]  # fmt: skip
    if not shown:
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 0.32 * len(shown) + 0.9))
    for y, row in enumerate(reversed(shown)):
        bound = row.note.startswith("a censoring bound")
        low = row.low if np.isfinite(row.low) else row.value
        high = row.high if np.isfinite(row.high) else row.value
        ax.plot([low, high], [y, y], color="tab:blue", linewidth=2)
        ax.plot(row.value, y, "o", color="tab:blue", markerfacecolor="white" if bound else "tab:blue")
        if bound:
            ax.annotate("at least" if "at least" in row.note else "at most", (row.value, y),
                        xytext=(6, 4), textcoords="offset points", fontsize=7, color="0.35")  # fmt: skip
    ax.set_yticks(range(len(shown)), [f"{r.arm} vs {r.against}" for r in reversed(shown)], fontsize=7)
    ax.tick_params(axis="x", labelsize=7)
    ax.axvline(0, color="black", linewidth=0.8)
    ax.xaxis.set_major_formatter(lambda v, _: f"{v:.0%}")
    ax.set_xlabel(f"reduction in epochs to {THRESHOLD:.0%} (open: a censoring bound)", fontsize=8)
    fig.tight_layout()
    return png_data_uri(fig)


def _errors(points: np.ndarray) -> list[np.ndarray]:
    """Error-bar lengths below and above ``points[:, 0]`` from ``(value, low, high)`` rows; 0 where
    there is no interval (1 seed: NaN bounds)."""
    return [np.nan_to_num(points[:, 0] - points[:, 1]), np.nan_to_num(points[:, 2] - points[:, 0])]


def aggregate_plot(aggregates: list[Aggregate]) -> str:
    """IQM with its interval per arm, and the probability of improvement over DDPG+HER (intervals of
    the kind ``Aggregate``'s labels say; none from 1 seed)."""
    plt = _pyplot()
    scores = list(dict.fromkeys(a.score for a in aggregates))
    fig, axes = plt.subplots(len(scores), 2, figsize=(8.0, 1.0 + 0.45 * len(aggregates)), squeeze=False)
    for row, score in zip(axes, scores, strict=True):
        chosen = [a for a in aggregates if a.score == score]
        ys = np.arange(len(chosen))
        iqm = np.array([a.iqm for a in chosen])
        row[0].errorbar(iqm[:, 0], ys, xerr=_errors(iqm), fmt="o", capsize=3)
        row[0].set(
            yticks=ys, yticklabels=[a.arm for a in chosen], xlabel=f"IQM of {score}", xlim=(-0.03, 1.03)
        )
        with_poi = [a for a in chosen if a.improvement is not None]
        ys2 = np.arange(len(with_poi))
        if with_poi:
            poi = np.array([a.improvement for a in with_poi])
            row[1].errorbar(poi[:, 0], ys2, xerr=_errors(poi), fmt="s", capsize=3)
        row[1].axvline(0.5, color="grey", linewidth=0.8, linestyle=":")
        row[1].set(
            yticks=ys2, yticklabels=[a.arm for a in with_poi], xlim=(-0.03, 1.03),
            title=f"P(arm > DDPG+HER), {score}",
        )  # fmt: skip
    fig.tight_layout()
    return png_data_uri(fig)


def similarity_heatmap(results: ResultSet) -> str | None:
    """Descriptor similarity of every module of the scenarios' targets to every stored module of
    the repository the runs used (what M-DDPG ranks before a transfer), as the runner scored it
    into the results folder (``modbench.experiments.similarities``)."""
    table = read_similarity(results.root)
    if table is None or not table["stored"] or not table["targets"]:
        return None
    plt = _pyplot()
    import seaborn as sns

    stored, targets = table["stored"], table["targets"]
    fig, ax = plt.subplots(figsize=(1.2 + 1.1 * len(stored), 1.0 + 0.45 * len(targets)))
    sns.heatmap(
        np.array(table["scores"], dtype=float), annot=True, fmt=".2f", vmin=0, vmax=1, cmap="viridis",
        ax=ax, cbar_kws={"label": "similarity"}, xticklabels=stored, yticklabels=targets,
    )  # fmt: skip
    ax.set(xlabel="stored module", ylabel="target module")
    ax.tick_params(axis="x", rotation=35)
    return png_data_uri(fig)


def replay_curves(replays: list[ReplayRow]) -> str | None:
    """One panel per replayed run: its task success over its evaluations (solid) on the
    original's whole curve (dashed), the verdict in the title."""
    shown = [r for r in replays if r.verdict != NO_ORIGINAL]
    if not shown:
        return None
    plt = _pyplot()
    columns = min(3, len(shown))
    rows = -(-len(shown) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 3.0 * rows), squeeze=False)
    for ax, replay in zip(axes.flat, shown, strict=False):
        ax.plot(range(len(replay.original_success)), replay.original_success, color="0.55",
                linestyle="--", linewidth=1.2, label="committed original")  # fmt: skip
        ax.plot(range(len(replay.success)), replay.success, color="tab:blue", linewidth=1.8,
                label="replay on this machine")  # fmt: skip
        ax.axhline(THRESHOLD, color="black", linewidth=0.7, linestyle=":")
        ax.set_title(f"{replay.arm} seed {replay.seed}: {replay.verdict}", fontsize=9)
        ax.set_xlabel("epoch")
        ax.set_ylabel("task test success")
        ax.set_ylim(-0.02, 1.02)
    for ax in list(axes.flat)[len(shown) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return png_data_uri(fig)
