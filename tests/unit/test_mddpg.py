"""M-DDPG on the toy tasks: module repository, transfer modes, refusals, segments."""

import json
import pickle

import numpy as np
import pytest

from modbench.core.budget import Budget
from modbench.core.errors import ModbenchError
from modbench.experiments.matrix import RunSpec
from modbench.experiments.runner import run_one
from modbench.learn.agents import make_agent
from modbench.mddpg.repository import ModuleRepository, RepositoryError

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


def _initialized_learners(monkeypatch, **settings):
    """M-DDPG's module learners on ToyPush right after transfer (no training): {module: learner}."""
    import modbench.mddpg.agent

    seen = {}

    def no_training(run, composer, controller):
        seen.update(zip([v.spec.name for v in controller.views], controller.learners, strict=True))
        return []

    monkeypatch.setattr(modbench.mddpg.agent, "train_loop", no_training)
    make_agent("mddpg", **SMALL_NETS, **settings).train("modbench/ToyPush-v0", TINY, seed=1)
    return seen


def _stored_policy_action(tensors, obs, goal, clip_obs=200.0, norm_clip=5.0, eps=0.01, max_u=1.0):
    """The stored module's action computed from its file alone (numpy): baselines' normalizer
    (count starting at 1), then the actor's layers (ReLU between, tanh out)."""

    def normalize(x, name):
        count = tensors[f"{name}.count"][0]
        mean = tensors[f"{name}.sum"] / count
        std = np.sqrt(np.maximum(eps**2, tensors[f"{name}.sumsq"] / count - mean**2))
        return np.clip((np.clip(x, -clip_obs, clip_obs) - mean) / std, -norm_clip, norm_clip)

    h = np.concatenate([normalize(obs, "obs_norm"), normalize(goal, "goal_norm")])
    layers = sorted(
        {int(k.split(".")[1]) for k in tensors if k.startswith("actor.") and k.endswith(".weight")}
    )
    for i, layer in enumerate(layers):
        h = tensors[f"actor.{layer}.weight"].astype(np.float64) @ h + tensors[f"actor.{layer}.bias"]
        h = np.maximum(h, 0.0) if i < len(layers) - 1 else np.tanh(h)
    return max_u * h


def test_copied_module_acts_exactly_like_the_stored_one(toy_repo, monkeypatch):
    """Hard transfer's copy of ToyReach's reach module acts as the stored file says: its weights
    and its normalizer statistics (skipping either changes the action)."""
    stored = ModuleRepository(toy_repo).load("ToyReach-v0.reach.seed0").tensors
    assert stored["obs_norm.count"][0] > 1  # the stored statistics are not the initial ones
    learner = _initialized_learners(monkeypatch, transfer="hard", repo=str(toy_repo))["reach_object"]
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, goal = rng.normal(0.3, 0.2, 6), rng.normal(0.5, 0.2, 3)
        np.testing.assert_allclose(learner.policy.act(obs, goal), _stored_policy_action(stored, obs, goal),
                                   rtol=1e-5, atol=1e-6)  # fmt: skip


def test_soft_average_transfer_is_the_score_weighted_mean_of_the_stored_modules(
    toy_repo, tmp_path, monkeypatch
):
    from modbench.learn.ddpg import learner_tensors

    repo = _copy_repo(toy_repo, tmp_path / "repo")
    make_agent("mddpg", transfer="none", save_to=str(repo), **SMALL_NETS).train(
        "modbench/ToyReach-v0", TINY, seed=1
    )
    learner = _initialized_learners(
        monkeypatch, transfer="soft", soft_k=2, soft_method="average", repo=str(repo)
    )["reach_object"]
    repository = ModuleRepository(repo)
    a = repository.load("ToyReach-v0.reach.seed0").tensors
    b = repository.load("ToyReach-v0.reach.seed1").tensors
    weight = 0.5  # the two modules describe the same task and module: equal similarity scores
    copied = learner_tensors(learner)
    for key in ("actor.0.weight", "critic.2.bias", "obs_norm.sum", "goal_norm.count"):
        np.testing.assert_allclose(
            copied[key], weight * a[key] + (1 - weight) * b[key], rtol=1e-6, err_msg=key
        )
    assert not np.allclose(copied["actor.0.weight"], a["actor.0.weight"])  # neither module alone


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


def test_force_can_name_the_modules_it_applies_to(toy_repo):
    sources = {"push": "modbench/ToyReach-v0:reach"}
    only_reach = make_agent(
        "mddpg", transfer="none", sources=sources, repo=str(toy_repo), force=["reach_object"], **SMALL_NETS
    )
    with pytest.raises(RepositoryError, match=r'force=\["push"\]'):  # forcing another module does not help
        only_reach.train("modbench/ToyPush-v0", Budget(epochs=0, test_episodes=1), seed=0)
    push_only = make_agent(
        "mddpg", transfer="none", sources=sources, repo=str(toy_repo), force=["push"], **SMALL_NETS
    )
    push_only.train("modbench/ToyPush-v0", Budget(epochs=0, test_episodes=1), seed=0)
    push = next(c for c in push_only.run_info()["transfer"] if c["module"] == "push")
    assert push["mode"] == "source" and "actor.0.weight" in push["skipped"]
    with pytest.raises(ModbenchError, match=r"force names unknown module\(s\) \['pull'\]"):
        make_agent("mddpg", force=["pull"], **SMALL_NETS).train("modbench/ToyPush-v0", TINY, seed=0)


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
        run_one(
            RunSpec("ToyPush-v0", "mddpg", "mddpg", "modbench/ToyPush-v0", 0, TINY, settings),
            tmp_path / "run",
        )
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
    from modbench.core.episodes import Episode
    from modbench.core.modules import Composer
    from modbench.core.registry import task_spec
    from modbench.mddpg.agent import ModularController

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
