"""The training budget of a run and the records of its curve: what the learner, the runner, the
store and the report share, so it lives below all of them.

``Budget`` is the epoch structure of the thesis protocol (section 5.1) with its stop rule;
``EvalPoint`` is one evaluation of a curve, ``EvalPoint.row`` its row of ``curve.csv``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from modbench.core.errors import ModbenchError
from modbench.core.validate import check_dataclass

#: The largest count a budget field may hold (epochs, cycles, rollouts, updates, test episodes, ...):
#: far beyond any run (the thesis campaign's longest cap is 200 epochs), far below a typo's 1e300.
MAX_BUDGET_COUNT = 100_000


@dataclass(frozen=True)
class Budget:
    """The epoch structure of the thesis protocol (section 5.1) and of baselines HER.

    An epoch is ``cycles`` cycles; a cycle collects ``rollouts_per_cycle * workers_equivalent``
    episodes, then makes ``updates_per_cycle`` updates on batches of
    ``batch_size * workers_equivalent`` samples (the gradient N MPI workers would average), then
    moves the target networks. After every epoch, ``test_episodes`` deterministic episodes are
    evaluated; epoch 0 is an evaluation before any training.
    """

    epochs: int = 50
    cycles: int = 50
    rollouts_per_cycle: int = 2
    updates_per_cycle: int = 40
    test_episodes: int = 10
    workers_equivalent: int = 1
    stop_at_success: float | None = None  # stop once the test success reaches it ...
    stop_window: int = 1  # ... as the mean of this many consecutive evaluations after epoch 0

    def __post_init__(self) -> None:
        check_dataclass(self, "budget")
        if self.stop_at_success is not None and not 0.0 <= self.stop_at_success <= 1.0:
            raise ModbenchError(f"budget: stop_at_success must lie in [0, 1], got {self.stop_at_success}")
        for name, value in asdict(self).items():
            if name == "stop_at_success":
                continue
            minimum = 0 if name == "epochs" else 1  # 0 epochs: the evaluation before training only
            if value < minimum:
                raise ModbenchError(f"budget: {name} must be an integer >= {minimum}, got {value!r}")
            if value > MAX_BUDGET_COUNT:
                shown = value if value < 10**9 else f"{value:.3g}" if value < 2**1023 else "more"
                raise ModbenchError(f"budget: {name} must be an integer <= {MAX_BUDGET_COUNT:,}, got {shown}")
        if self.stop_window != 1 and self.stop_at_success is None:
            raise ModbenchError(
                f"budget: stop_window needs stop_at_success (the rate its mean of {self.stop_window} "
                "evaluations is compared with)"
            )

    def stops_after(self, curve: list[EvalPoint]) -> bool:
        """Whether training ends after the last epoch of ``curve`` (``stop_rule_met`` on its test
        success rates)."""
        return self.stop_rule_met([(p.epoch, p.success_rate) for p in curve])

    def stop_rule_met(self, evaluations: Sequence[tuple[float, float]]) -> bool:
        """Whether the stop rule is met after the last of ``evaluations`` ((epoch, test success)
        pairs, in order): the mean test success of its last ``stop_window`` evaluations after
        epoch 0 reached ``stop_at_success``."""
        trained = [rate for epoch, rate in evaluations if epoch > 0][-self.stop_window :]
        return (
            self.stop_at_success is not None
            and len(trained) == self.stop_window
            and sum(trained) / self.stop_window >= self.stop_at_success
        )

    def stop_counts_as_reaching(self, threshold: float, window: int) -> bool:
        """Whether a run this budget's stop rule ended has reached ``threshold`` by the reading of
        time to threshold over ``window`` evaluations: the rule's level is at least the threshold
        and its window at least as long (one evaluation at 0.6 is not a mean of three at 0.6)."""
        level = self.stop_at_success
        return level is not None and level >= threshold and self.stop_window >= window

    @classmethod
    def from_record(cls, record: Any, where: str = "budget") -> Budget:
        """The budget a run recorded (``record()``: a config.json's ``budget`` table; fields it
        leaves out take their defaults); ``ModbenchError`` naming ``where`` if it is not one."""
        if not isinstance(record, dict):
            raise ModbenchError(f"{where}: not a budget table")
        unknown = sorted(set(record) - {f.name for f in fields(cls)})
        if unknown:
            raise ModbenchError(f"{where}: unknown budget field(s) {unknown}")
        try:
            return cls(**record)
        except ModbenchError as error:
            raise ModbenchError(f"{where}: {str(error).removeprefix('budget: ')}") from None

    def record(self) -> dict[str, Any]:
        """The budget as a run records it (and its key hashes). ``stop_window`` came after runs had
        been recorded: it appears only when set, so that those runs keep their keys."""
        out = asdict(self)
        if self.stop_window == 1:
            del out["stop_window"]
        return out

    @property
    def episodes_per_cycle(self) -> int:
        return self.rollouts_per_cycle * self.workers_equivalent


@dataclass(frozen=True)
class EvalPoint:
    """One evaluation of the curve. ``epoch`` 0 is before training; steps and seconds are cumulative."""

    epoch: int
    env_steps: int
    updates: int
    wall_s: float
    success_rate: float
    mean_return: float
    module_success: dict[str, float] = field(default_factory=dict)
    handover_behind: dict[str, float] = field(default_factory=dict)  # see modbench.learn.training.evaluate

    def row(self) -> dict[str, Any]:
        """A flat table row: module success rates as ``success/<module>`` columns, the fraction of
        episodes in which a module handed over from behind the object as ``behind/<module>``."""
        out = {k: v for k, v in asdict(self).items() if k not in ("module_success", "handover_behind")}
        out.update({f"success/{m}": v for m, v in self.module_success.items()})
        out.update({f"behind/{m}": v for m, v in self.handover_behind.items()})
        return out
