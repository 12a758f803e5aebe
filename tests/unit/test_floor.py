"""The trivial floor: the fraction of resets already solved, its per-simulator resets, its cache."""

from __future__ import annotations

import json

import pytest

from modbench.experiments import floors as floor_module
from modbench.experiments.floors import (
    FLOORS_FILE,
    default_resets,
    measure_floors,
    recorded_floors,
    trivial_floor,
)


class SometimesSolved:
    """A stand-in task whose every 4th reset starts solved (no simulator)."""

    def __init__(self) -> None:
        self.resets, self.seeds, self.closed = 0, [], False

    def reset(self, *, seed=None):
        self.seeds.append(seed)
        self.resets += 1
        return {}, {"is_success": float(self.resets % 4 == 0)}

    def close(self) -> None:
        self.closed = True


def test_trivial_floor_counts_resets_solved_before_acting(monkeypatch):
    env = SometimesSolved()
    monkeypatch.setattr("modbench.core.registry.make_task", lambda task_id: env)
    assert trivial_floor("any", resets=100, seed=7) == 0.25
    assert env.resets == 100 and env.seeds[:2] == [7, None] and env.closed  # seeded once, then its stream
    with pytest.raises(ValueError, match="resets"):
        trivial_floor("any", resets=0)


def test_toy_tasks_never_start_solved():
    # ToyTask.reset draws the goal at least 2 distance thresholds from the achieved goal (the puck
    # for ToyPush, the point mass for ToyReach): the floor is 0
    assert trivial_floor("modbench/ToyPush-v0", resets=300) == 0.0
    assert trivial_floor("modbench/ToyReach-v0", resets=300) == 0.0


def test_resets_depend_on_the_simulator():
    assert default_resets("modbench/ToyPush-v0") == 1000
    assert default_resets("modbench/FetchPush-v0") == 1000
    assert default_resets("modbench/MetaWorldPush-v0") == 200  # spec lookups only: no simulator starts
    assert default_resets("modbench/RobosuitePush-v0") == 50


def test_floors_are_cached_by_task_resets_and_seed(tmp_path, monkeypatch):
    calls = []

    def fake(task_id, resets, seed):
        calls.append((task_id, resets, seed))
        return 0.125

    monkeypatch.setattr(floor_module, "trivial_floor", fake)
    first = measure_floors(["modbench/ToyPush-v0", "modbench/ToyPush-v0"], tmp_path)
    assert first["modbench/ToyPush-v0"].floor == 0.125 and calls == [("modbench/ToyPush-v0", 1000, 0)]
    stored = json.loads((tmp_path / FLOORS_FILE).read_text())
    assert stored["modbench/ToyPush-v0|resets=1000|seed=0"]["floor"] == 0.125
    again = measure_floors(["modbench/ToyPush-v0"], tmp_path)
    assert again == first and len(calls) == 1  # read back, not measured again
    measure_floors(["modbench/ToyPush-v0"], tmp_path, seed=1)  # another seed: another key
    assert len(calls) == 2 and len(json.loads((tmp_path / FLOORS_FILE).read_text())) == 2


def test_a_task_that_cannot_be_made_has_no_floor(tmp_path):
    floors = measure_floors(["modbench/NoSuchTask-v0"], tmp_path)
    assert floors["modbench/NoSuchTask-v0"].floor is None and floors["modbench/NoSuchTask-v0"].error
    assert not (tmp_path / FLOORS_FILE).exists()


def test_the_report_reads_the_recorded_floors_and_measures_none(tmp_path, monkeypatch):
    monkeypatch.setattr(floor_module, "trivial_floor", lambda task_id, resets, seed: 0.25)
    measure_floors(["modbench/ToyPush-v0"], tmp_path)

    def measured(*args, **kwargs):
        raise AssertionError("recorded_floors reads floors.json: it measures nothing")

    monkeypatch.setattr(floor_module, "trivial_floor", measured)
    floors = recorded_floors(["modbench/ToyPush-v0", "modbench/ToyReach-v0"], tmp_path)
    assert floors["modbench/ToyPush-v0"].floor == 0.25
    missing = floors["modbench/ToyReach-v0"]
    assert missing.floor is None and "modbench run measures it" in missing.error
