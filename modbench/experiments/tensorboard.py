"""TensorBoard scalars of a run (``modbench run --tensorboard``, ``modbench train --tensorboard``).

Each evaluation the agent reports (``modbench.learn.agents.EvalPoint``, one per epoch; epoch 0 is
before training) becomes scalars in ``RUN/tensorboard/``, at the env steps of that evaluation as
the step: ``test/success_rate``, ``test/mean_return``, each module's ``success/<module>`` and
``behind/<module>`` rates (the columns of ``curve.csv``) and ``progress/epoch``, ``progress/updates``,
``progress/wall_s``. They are written by the process that trains the run, as it trains, so that
``tensorboard --logdir results/NAME`` shows the runs of a matrix while it runs. They are a view of
the curve, never part of a run's key or config: ``curve.csv`` stays the record.

A resumed run reports the evaluations of its checkpoint again; each writer starts with a purge of
every earlier step (``purge_step=0``), so that a run interrupted and resumed shows one curve.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from modbench.core.errors import ModbenchError

if TYPE_CHECKING:
    from modbench.core.budget import EvalPoint
    from modbench.learn.agents import OnEpoch

#: The folder of a run's TensorBoard event files, inside the run's folder.
TENSORBOARD_DIR = "tensorboard"


def point_scalars(point: EvalPoint) -> dict[str, float]:
    """The scalars of one evaluation, by tag."""
    return {
        "test/success_rate": point.success_rate,
        "test/mean_return": point.mean_return,
        **{f"success/{m}": v for m, v in point.module_success.items()},
        **{f"behind/{m}": v for m, v in point.handover_behind.items()},
        "progress/epoch": float(point.epoch),
        "progress/updates": float(point.updates),
        "progress/wall_s": point.wall_s,
    }


def require_tensorboard() -> Any:
    """``torch.utils.tensorboard.SummaryWriter``; ``ModbenchError`` (one line) if TensorBoard is not
    installed (the commands ask before any run starts, rather than have every run fail)."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        raise ModbenchError(
            "--tensorboard needs TensorBoard: pip install 'modbench[tensorboard]' (or make install)"
        ) from None
    return SummaryWriter


def summary_writer(folder: Path) -> Any:
    """A ``SummaryWriter`` into ``folder`` that purges the steps earlier writers wrote there."""
    return require_tensorboard()(str(folder), purge_step=0)


@contextmanager
def epoch_scalars(folder: Path | None, on_epoch: OnEpoch | None = None) -> Iterator[OnEpoch | None]:
    """An on-epoch hook that writes each evaluation's scalars into ``folder`` (flushed at once), then
    calls ``on_epoch``; the writer is closed after the block. ``folder`` None: ``on_epoch`` itself."""
    if folder is None:
        yield on_epoch
        return
    writer = summary_writer(folder)

    def hook(point: EvalPoint) -> None:
        for tag, value in point_scalars(point).items():
            writer.add_scalar(tag, value, global_step=point.env_steps)
        writer.flush()
        if on_epoch is not None:
            on_epoch(point)

    try:
        yield hook
    finally:
        writer.close()
