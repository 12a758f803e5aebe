"""The measurement tools behind ``modbench perf learner``: what the arithmetic floor counts and how
the per-phase clock attributes time (with a fake clock: no timing is asserted here)."""

import types

import pytest

from modbench.dev import learner_perf


def test_the_update_floor_counts_every_matrix_product_of_the_update():
    gemms = learner_perf.update_gemms(obs_dim=2, goal_dim=1, action_dim=1, hidden=(4,), batch=8)
    # actor 3 -> 4 -> 1, critic 4 -> 4 -> 1; five forward passes, the critic loss' backward (weight
    # gradients, the input gradient of the second layer), the actor loss' (the critic's input
    # gradients, the actor's weight gradients and the input gradient of its second layer)
    assert gemms == [
        (8, 3, 4), (8, 4, 1), (8, 4, 4), (8, 4, 1), (8, 4, 4), (8, 4, 1), (8, 3, 4), (8, 4, 1),
        (8, 4, 4), (8, 4, 1),
        (4, 8, 4), (1, 8, 4), (8, 1, 4),
        (8, 4, 4), (8, 1, 4), (4, 8, 3), (1, 8, 4), (8, 1, 4),
    ]  # fmt: skip
    assert learner_perf.gemm_flops([(8, 3, 4), (1, 8, 4)]) == 2 * (96 + 32)
    # the thesis networks at batch 256: about 0.71 GFLOP an update
    assert learner_perf.gemm_flops(
        learner_perf.update_gemms(25, 3, 4, (256, 256, 256), 256)
    ) == pytest.approx(0.706e9, rel=1e-3)


def test_the_phase_clock_credits_nested_time_to_the_inner_phase_and_opaque_phases_whole(monkeypatch):
    now = [0.0]
    monkeypatch.setattr(learner_perf.time, "perf_counter", lambda: now[0])
    owner = types.SimpleNamespace()

    def tick(seconds):
        now[0] += seconds

    owner.physics = lambda: tick(1.0)
    owner.step = lambda: (tick(0.5), owner.physics(), tick(0.25))
    owner.evaluate = lambda: (owner.step(), tick(2.0))
    with learner_perf.PhaseClock() as clock:
        clock.wrap(owner, "physics", "physics")
        clock.wrap(owner, "step", "step")
        clock.wrap(owner, "evaluate", "evaluation", opaque=True)
        owner.step()
        owner.step()
        owner.evaluate()
    assert clock.seconds == {"physics": 2.0, "step": 1.5, "evaluation": 3.75}
    assert clock.calls == {"step": 2, "physics": 2, "evaluation": 1}  # nothing inside evaluation is counted
    assert clock.first_entered["step"] == 0.0 and clock.first_entered["evaluation"] == 3.5
    owner.physics()  # the clock has put the original functions back
    assert clock.seconds["physics"] == 2.0


def test_target_bounds_are_the_loop_of_physics_and_eager_updates_and_the_evaluations_physics():
    physics = learner_perf.PHASES["physics"]
    found = {"seconds": {physics: 3.0}, "learner_updates": 2000, "env_steps": 5000, "evaluation_steps": 5000}
    eager_best, evaluation_physics = learner_perf.target_bounds(
        found, epoch_s=30.0, floor_s=0.005, eager_s=0.01
    )
    assert eager_best == (3.0 + 2000 * 0.005) / (3.0 + 2000 * 0.01)  # 13 / 23: a 0.8 target is out of reach
    # the evaluation's 5,000 steps cost at least their physics
    assert evaluation_physics == pytest.approx(3.0 / 30.0)
