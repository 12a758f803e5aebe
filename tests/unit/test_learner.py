"""The DDPG+HER learner: HER relabelling, normalizer arithmetic, the update, determinism."""

import dataclasses

import numpy as np
import pytest
import torch
from run_state import assert_same_state

from modbench.core.budget import Budget
from modbench.core.errors import ModbenchError
from modbench.core.modules import sparse_reward
from modbench.learn.agents import make_agent
from modbench.learn.ddpg import DDPGConfig, DDPGLearner
from modbench.learn.normalizer import Normalizer
from modbench.learn.replay import HERBuffer, Segment


def _segment(length, start=0.0, obs_dim=2):
    t = np.arange(length + 1, dtype=float) + start
    achieved = np.stack([t, np.zeros_like(t), np.zeros_like(t)], axis=1)
    return Segment(
        observations=np.repeat(t[:, None], obs_dim, axis=1),
        achieved_goals=achieved,
        desired_goals=np.full((length, 3), -100.0),
        actions=np.zeros((length, 4)),
    )


def _reward(achieved, desired):
    return sparse_reward(achieved, desired, 0.5)


def test_future_goals_come_from_later_in_the_same_episode():
    buffer = HERBuffer(2, 3, 4, max_length=10, capacity_transitions=100, reward_fn=_reward, replay_k=4)
    buffer.store(_segment(10, start=0.0))
    buffer.store(_segment(10, start=1000.0))
    batch = buffer.sample(20_000, np.random.default_rng(0))
    t = batch.obs[:, 0]
    relabelled = batch.goals[:, 0] != -100.0
    assert relabelled.mean() == pytest.approx(0.8, abs=0.01)  # future_p = 1 - 1/(1 + replay_k)
    future = batch.goals[relabelled, 0]
    assert np.all(future >= t[relabelled] + 1)  # strictly later ...
    assert np.all(future - t[relabelled] <= 10)  # ... and within the same episode
    assert np.all(np.floor(future / 1000) == np.floor(t[relabelled] / 1000))
    # rewards are recomputed from the relabelled goals: success iff the goal is the next achieved one
    np.testing.assert_array_equal(batch.rewards == 0.0, batch.goals[:, 0] == batch.next_obs[:, 0])


def test_short_segments_are_sampled_uniformly_over_their_transitions():
    buffer = HERBuffer(2, 3, 4, max_length=10, capacity_transitions=100, reward_fn=_reward)
    buffer.store(_segment(10, start=0.0))
    buffer.store(_segment(2, start=1000.0))
    batch = buffer.sample(24_000, np.random.default_rng(1))
    from_short = batch.obs[:, 0] >= 1000
    assert from_short.mean() == pytest.approx(2 / 12, abs=0.01)
    assert batch.obs[from_short, 0].max() <= 1001  # never past the segment's end


def test_buffer_overwrites_the_oldest_episode_when_full():
    buffer = HERBuffer(2, 3, 4, max_length=5, capacity_transitions=10, reward_fn=_reward)
    for start in (0.0, 100.0, 200.0):
        buffer.store(_segment(5, start=start))
    starts = set(np.floor(buffer.sample(1000, np.random.default_rng(0)).obs[:, 0] / 100))
    assert starts == {1.0, 2.0}


def test_normalizer_matches_hand_computed_statistics():
    # baselines' count starts at 1 (one phantom zero sample): 2 rows give count 3
    norm = Normalizer(2, eps=0.01, clip=5.0)
    norm.update(np.array([[1.0, 0.0], [3.0, 0.0]]))
    norm.recompute()
    std = np.sqrt(10.0 / 3.0 - (4.0 / 3.0) ** 2)
    np.testing.assert_allclose(norm.mean, [4.0 / 3.0, 0.0])
    np.testing.assert_allclose(norm.std, [std, 0.01])  # zero variance -> eps
    np.testing.assert_allclose(norm.normalize(np.array([4.0 / 3.0 + 2 * std, 0.02])), [2.0, 2.0], rtol=1e-6)
    np.testing.assert_allclose(norm.normalize(np.array([100.0, 0.0])), [5.0, 0.0])  # clipped


def test_normalizer_starts_as_baselines_and_loads_saved_statistics():
    fresh = Normalizer(3)
    fresh.recompute()  # nothing added: mean 0 and std 1 stay, also through a state round trip
    fresh.load_state(Normalizer(3).state())
    np.testing.assert_array_equal(fresh.mean, np.zeros(3))
    np.testing.assert_array_equal(fresh.std, np.ones(3))
    # statistics saved with a plain count (no phantom sample) load unchanged
    saved = {"sum": np.array([2.0, 4.0, 6.0]), "sumsq": np.array([4.0, 16.0, 36.0]), "count": np.array([2.0])}
    fresh.load_state(saved)
    np.testing.assert_allclose(fresh.mean, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(fresh.std, [1.0, 2.0, 3.0])


def _learner(**changes):
    config = dataclasses.replace(DDPGConfig(hidden=(16, 16), batch_size=8, buffer_size=1000), **changes)
    learner = DDPGLearner(2, 3, 4, 10, _reward, config, seed=0)
    learner.store([_segment(10, start=s) for s in (0.0, 0.3)])
    return learner


def test_target_is_clipped_to_the_return_range():
    learner = _learner()
    assert learner.gamma == pytest.approx(0.9) and learner.clip_return == pytest.approx(10.0)
    with torch.no_grad():  # a critic predicting +100 everywhere: the clipped target is 0, not positive
        learner.target_critic[-1].bias.fill_(100.0)
        learner.target_critic[-1].weight.zero_()
        learner.critic[-1].weight.zero_()
        learner.critic[-1].bias.zero_()
    batch = learner.sample()
    critic_loss, _ = learner.update_on(dataclasses.replace(batch, rewards=np.zeros_like(batch.rewards)))
    assert critic_loss == pytest.approx(0.0)


def test_polyak_moves_targets_by_one_minus_polyak():
    learner = _learner(polyak=0.75)
    learner.update()
    main = learner.policy.actor[0].weight.detach().clone()
    target = learner.target_actor[0].weight.detach().clone()
    learner.update_targets()
    torch.testing.assert_close(learner.target_actor[0].weight, 0.75 * target + 0.25 * main)


def test_action_penalty_and_critic_steer_the_actor():
    learner = _learner(action_l2=1.0, lr_critic=0.0)
    with torch.no_grad():  # a critic indifferent to actions: only the L2 penalty acts
        for layer in learner.critic:
            if isinstance(layer, torch.nn.Linear):
                layer.weight.zero_()
                layer.bias.zero_()
    before = np.abs(learner.policy.act(np.zeros(2), np.zeros(3))).sum()
    for _ in range(200):
        learner.update()
    after = np.abs(learner.policy.act(np.zeros(2), np.zeros(3))).sum()
    assert after < 0.2 * before


def test_exploration_mixes_noise_and_random_actions():
    learner = _learner(random_eps=1.0)
    rng = np.random.default_rng(0)
    actions = np.stack([learner.policy.act(np.zeros(2), np.zeros(3), rng) for _ in range(2000)])
    assert np.all(np.abs(actions) <= 1.0)
    np.testing.assert_allclose(actions.std(axis=0), np.sqrt(1 / 3), atol=0.03)  # uniform on [-1, 1]
    deterministic = learner.policy.act(np.zeros(2), np.zeros(3))
    np.testing.assert_array_equal(deterministic, learner.policy.act(np.zeros(2), np.zeros(3)))


def test_bad_configs_are_refused():
    with pytest.raises(ModbenchError, match="polyak"):
        DDPGConfig(polyak=1.5)
    with pytest.raises(ModbenchError, match="hidden"):
        DDPGConfig(hidden=())
    with pytest.raises(ModbenchError, match="cycles"):
        Budget(cycles=0)
    with pytest.raises(ModbenchError, match="epochs"):
        Budget(epochs=-1)


SMALL = Budget(epochs=2, cycles=2, rollouts_per_cycle=2, updates_per_cycle=5, test_episodes=3)


def _curve(seed, budget=SMALL):
    agent = make_agent("ddpg_her", hidden=(32, 32), batch_size=32)
    return [p.row() | {"wall_s": 0.0} for p in agent.train("modbench/ToyReach-v0", budget, seed)]


def test_same_seed_gives_an_identical_curve():
    first, second = _curve(7), _curve(7)
    assert first == second
    assert first != _curve(8)


def test_workers_equivalent_scales_only_rollouts_and_batch(monkeypatch):
    one = dataclasses.replace(SMALL, workers_equivalent=1)
    two = dataclasses.replace(SMALL, workers_equivalent=2)
    assert two.episodes_per_cycle == 2 * one.episodes_per_cycle
    curve_one, curve_two = _curve(0, one), _curve(0, two)
    assert [p["env_steps"] for p in curve_two] == [2 * p["env_steps"] for p in curve_one]
    assert [p["updates"] for p in curve_two] == [p["updates"] for p in curve_one]
    seen = []
    original = DDPGLearner.update

    def spy(self, batch_size=None):
        seen.append(batch_size)
        return original(self, batch_size)

    monkeypatch.setattr(DDPGLearner, "update", spy)
    _curve(0, two)
    assert set(seen) == {64}  # 2 x batch_size 32


@pytest.mark.parametrize("agent_name", ["ddpg_her", "mddpg"])
def test_a_run_resumed_from_its_checkpoint_ends_with_the_same_curve(tmp_path, agent_name):
    settings = {"hidden": (32, 32), "batch_size": 32}
    if agent_name == "mddpg":
        settings["transfer"] = "none"
    task = "modbench/ToyPush-v0" if agent_name == "mddpg" else "modbench/ToyReach-v0"
    full = dataclasses.replace(SMALL, epochs=3)

    def rows(curve):
        return [p.row() | {"wall_s": 0.0} for p in curve]

    reference = tmp_path / "uninterrupted"  # its last checkpoint is the run's whole final state
    uninterrupted = rows(make_agent(agent_name, **settings).train(task, full, seed=4, checkpoint=reference))
    checkpoint = tmp_path / "checkpoint"
    part = make_agent(agent_name, **settings).train(
        task, dataclasses.replace(full, epochs=1), 4, checkpoint=checkpoint
    )
    assert len(part) == 2 and (checkpoint / "state.safetensors").exists()
    seen = []
    resumed = make_agent(agent_name, **settings).train(
        task, full, 4, on_epoch=seen.append, checkpoint=checkpoint
    )
    assert rows(resumed) == uninterrupted
    assert [p.epoch for p in seen] == [0, 1, 2, 3]  # restored points are reported again
    # not only the curve: every parameter, normalizer statistic, buffer entry and RNG state
    assert_same_state(checkpoint, reference)


def test_same_seed_gives_the_same_final_state_and_another_seed_does_not(tmp_path):
    agent = {"hidden": (32, 32), "batch_size": 32}
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        make_agent("ddpg_her", **agent).train("modbench/ToyReach-v0", SMALL, seed, checkpoint=tmp_path / name)
    assert_same_state(tmp_path / "a", tmp_path / "b")
    with pytest.raises(AssertionError):
        assert_same_state(tmp_path / "a", tmp_path / "c")


def test_recent_samples_come_only_from_the_last_stored_episodes():
    buffer = HERBuffer(2, 3, 4, max_length=5, capacity_transitions=15, reward_fn=_reward)
    for start in (0.0, 100.0, 200.0, 300.0):  # the fourth overwrites the first row
        buffer.store(_segment(5, start=start))
    starts = set(np.floor(buffer.sample(1000, np.random.default_rng(0), recent=2).obs[:, 0] / 100))
    assert starts == {2.0, 3.0}
