"""M-DDPG on the toy tasks: module repository, transfer modes, refusals, segments."""

import json
import pickle

import numpy as np
import pytest

from modbench.agents import Budget, make_agent
from modbench.errors import ModbenchError
from modbench.repository import ModuleRepository, RepositoryError
from modbench.run import train_run

TINY = Budget(epochs=1, cycles=1, updates_per_cycle=2, test_episodes=2)
SMALL_NETS = {"hidden": (16, 16), "batch_size": 16}


@pytest.fixture(scope="module")
def toy_repo(tmp_path_factory):
    root = tmp_path_factory.mktemp("repo")
    for task in ("modbench/ToyReach-v0", "modbench/ToyPush-v0"):
        make_agent("mddpg", transfer="none", save_to=str(root), **SMALL_NETS).train(task, TINY, seed=0)
    return root


def _copy_repo(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_trained_modules_are_written_with_descriptors(toy_repo):
    repository = ModuleRepository(toy_repo)
    assert repository.ids() == [
        "ToyPush-v0.push.seed0",
        "ToyPush-v0.reach_object.seed0",
        "ToyReach-v0.reach.seed0",
    ]
    d = repository.descriptor("ToyReach-v0.reach.seed0")
    assert (d.task, d.module, d.skill, d.features, d.obs_dim) == (
        "modbench/ToyReach-v0",
        "reach",
        "reach",
        ("ee_pos", "ee_velp"),
        6,
    )
    assert d.budget["epochs"] == 1 and d.env_steps == 100 and len(d.weights_sha256) == 64
    tensors = repository.load(d.id).tensors
    assert {"actor.0.weight", "critic.0.weight", "obs_norm.sum", "goal_norm.count"} <= set(tensors)


def test_hard_transfer_copies_the_most_similar_module_of_another_task(toy_repo):
    agent = make_agent("mddpg", transfer="hard", repo=str(toy_repo), **SMALL_NETS)
    agent.train("modbench/ToyPush-v0", Budget(epochs=0, test_episodes=1), seed=1)
    choices = {c["module"]: c for c in agent.run_info()["transfer"]}
    assert choices["reach_object"]["mode"] == "hard"
    assert list(choices["reach_object"]["sources"]) == [("ToyReach-v0.reach.seed0", 1.0)]
    # ToyPush's own modules are never candidates, and no other task has a push module
    assert choices["push"]["mode"] == "none"


def test_copied_module_acts_exactly_like_the_stored_one(toy_repo):
    from modbench.ddpg import DDPGConfig, DDPGLearner, load_learner_tensors
    from modbench.modules import sparse_reward

    stored = ModuleRepository(toy_repo).load("ToyReach-v0.reach.seed0").tensors
    a = DDPGLearner(6, 3, 4, 50, lambda x, y: sparse_reward(x, y, 0.05), DDPGConfig(**SMALL_NETS), seed=5)
    b = DDPGLearner(6, 3, 4, 50, lambda x, y: sparse_reward(x, y, 0.05), DDPGConfig(**SMALL_NETS), seed=6)
    for learner in (a, b):
        load_learner_tensors(learner, stored)
    obs, goal = np.full(6, 0.3), np.full(3, 0.5)
    np.testing.assert_array_equal(a.policy.act(obs, goal), b.policy.act(obs, goal))


def test_soft_transfer_averages_the_top_modules(toy_repo, tmp_path):
    repo = _copy_repo(toy_repo, tmp_path / "repo")
    make_agent("mddpg", transfer="none", save_to=str(repo), **SMALL_NETS).train(
        "modbench/ToyReach-v0", TINY, seed=1
    )
    agent = make_agent("mddpg", transfer="soft", soft_k=2, repo=str(repo), **SMALL_NETS)
    agent.train("modbench/ToyPush-v0", Budget(epochs=0, test_episodes=1), seed=0)
    reach = next(c for c in agent.run_info()["transfer"] if c["module"] == "reach_object")
    assert reach["mode"] == "soft-distill" and len(reach["sources"]) == 2
    assert sum(w for _, w in reach["sources"]) == pytest.approx(1.0)


def test_incompatible_source_is_refused_unless_forced(toy_repo):
    sources = {"push": "modbench/ToyReach-v0:reach"}
    agent = make_agent("mddpg", transfer="none", sources=sources, repo=str(toy_repo), **SMALL_NETS)
    with pytest.raises(RepositoryError, match="skill 'reach' is not 'push'.*force=true"):
        agent.train("modbench/ToyPush-v0", Budget(epochs=0, test_episodes=1), seed=0)
    forced = make_agent(
        "mddpg", transfer="none", sources=sources, repo=str(toy_repo), force=True, **SMALL_NETS
    )
    forced.train("modbench/ToyPush-v0", Budget(epochs=0, test_episodes=1), seed=0)
    push = next(c for c in forced.run_info()["transfer"] if c["module"] == "push")
    assert push["mode"] == "source" and "actor.0.weight" in push["skipped"]  # input layer: 15 vs 6 inputs


def test_unknown_source_and_mode_are_refused(toy_repo):
    with pytest.raises(ModbenchError, match="unknown transfer"):
        make_agent("mddpg", transfer="sideways")
    agent = make_agent("mddpg", sources={"reach_object": "modbench/FetchReach-v0:reach"}, repo=str(toy_repo))
    with pytest.raises(RepositoryError, match="no stored module 'modbench/FetchReach-v0:reach'"):
        agent.train("modbench/ToyPush-v0", Budget(epochs=0, test_episodes=1), seed=0)


def _snapshot(root):
    return {p: p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_tampered_weights_are_refused_and_nothing_is_touched(toy_repo, tmp_path):
    repo = _copy_repo(toy_repo, tmp_path / "repo")
    weights = repo / "ToyReach-v0.reach.seed0" / "weights.safetensors"
    data = bytearray(weights.read_bytes())
    data[-10] ^= 0x01  # one byte changed
    weights.write_bytes(bytes(data))
    before = _snapshot(repo)
    settings = {"transfer": "hard", "repo": str(repo), **SMALL_NETS}
    with pytest.raises(RepositoryError, match=f"{weights}: sha256 .* does not match"):
        train_run("mddpg", settings, "modbench/ToyPush-v0", TINY, 0, tmp_path / "run")
    assert _snapshot(repo) == before
    assert not (tmp_path / "run").exists()


def test_planted_pickle_is_refused_without_being_loaded(toy_repo, tmp_path):
    repo = _copy_repo(toy_repo, tmp_path / "repo")
    planted = repo / "ToyReach-v0.reach.seed0" / "weights.pkl"

    class Boom:
        def __reduce__(self):
            return (exec, ("raise SystemExit('unpickled!')",))

    planted.write_bytes(pickle.dumps(Boom()))
    before = _snapshot(repo)
    with pytest.raises(RepositoryError, match=f"{planted}: unexpected file"):
        ModuleRepository(repo).load("ToyReach-v0.reach.seed0")
    agent = make_agent("mddpg", transfer="hard", repo=str(repo), **SMALL_NETS)
    with pytest.raises(RepositoryError, match="weights.pkl"):
        agent.train("modbench/ToyPush-v0", TINY, seed=0)
    assert _snapshot(repo) == before


def test_malformed_descriptor_is_reported_by_name(toy_repo, tmp_path):
    repo = _copy_repo(toy_repo, tmp_path / "repo")
    descriptor = repo / "ToyReach-v0.reach.seed0" / "descriptor.json"
    descriptor.write_text(json.dumps({"task": "x"}))
    with pytest.raises(RepositoryError, match=f"{descriptor}: malformed descriptor"):
        ModuleRepository(repo).descriptor("ToyReach-v0.reach.seed0")


def test_each_module_learns_only_from_its_own_segment():
    from modbench.mddpg import ModularController
    from modbench.modules import Composer
    from modbench.registry import task_spec
    from modbench.training import Episode

    spec = task_spec("modbench/ToyPush-v0")
    views = Composer(spec).views
    controller = ModularController(views, [None, None])  # type: ignore[list-item]
    T = 6
    obs = np.zeros((T + 1, 15))
    obs[:, 0] = np.arange(T + 1)  # ee x = step index
    obs[:, 3] = 100.0  # puck x
    active = np.array([0, 0, 0, 1, 1, 1, 1])
    episode = Episode(
        obs,
        obs[:, 3:6],
        np.tile([5.0, 0, 0], (T + 1, 1)),
        np.arange(T * 4.0).reshape(T, 4),
        active,
        np.zeros(T),
        False,
    )
    (reach_index, reach), (push_index, push) = controller.segments(episode)
    assert (reach_index, push_index) == (0, 1)
    assert len(reach) == 3 and len(push) == 3
    np.testing.assert_array_equal(
        reach.observations[:, 0], [0, 1, 2, 3]
    )  # includes the hand-over observation
    np.testing.assert_array_equal(reach.desired_goals[:, 0], [100.0] * 3)  # sub-goal: the puck
    np.testing.assert_array_equal(push.desired_goals[:, 0], [5.0] * 3)  # the task goal
    np.testing.assert_array_equal(push.actions, episode.actions[3:])
