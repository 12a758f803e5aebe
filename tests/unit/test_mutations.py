"""Tests that fail when a plausible bug is put into the library: each section names the bug it
catches. Evaluation (README, "Training": deterministic test episodes on an environment of their
own), transfer (README, "Modules, the repository and transfer"), the baselines' updates (README,
"Non-modular baselines"), the metrics and their intervals (README, "Metrics, the report and the
regression gate"), the thesis' claims (Chen 2020, section 5.2), the run store and the learner's
defaults (OpenAI baselines HER, ``baselines/her/experiment/config.py``). Toy tasks and tiny budgets
throughout."""

from __future__ import annotations

import copy
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file

from modbench.analysis import metrics
from modbench.analysis.aggregate_table import aggregates
from modbench.analysis.claims import HELD, NOT_HELD, NOT_MEASURED, thesis_claims
from modbench.analysis.metric_table import MetricRow, find_row, metric_rows
from modbench.analysis.results import ArmCurves, ResultSet, ScenarioInfo, load_result_set
from modbench.analysis.run_table import run_rows
from modbench.core.budget import Budget
from modbench.core.decompose import DEFAULT, decomposed
from modbench.core.episodes import run_episode
from modbench.core.files import write_json
from modbench.core.modules import Composer, sparse_reward
from modbench.core.registry import make_task, task_spec
from modbench.experiments import floors as floor_module
from modbench.experiments.scenarios import ThesisRole
from modbench.experiments.store import (
    CURVE_FILE,
    MATRIX_FILE,
    CorruptRunError,
    RunRecord,
    check_curve,
    read_run,
    write_finished_run,
)
from modbench.learn import training
from modbench.learn.agents import make_agent
from modbench.learn.checkpoint import POLICY
from modbench.learn.ddpg import DDPGConfig
from modbench.learn.policies import PolicyController, load_policy
from modbench.learn.replay import HERBuffer, Segment
from modbench.mddpg.repository import SHIPPED, ModuleDescriptor, ModuleRepository
from modbench.mddpg.similarity import descriptor_similarity

TOY_PUSH, TOY_REACH = "modbench/ToyPush-v0", "modbench/ToyReach-v0"
REACH_SOURCE = {"reach_object": "modbench/ToyReach-v0:reach"}  # the shipped ToyReach module
SHIPPED_REACH = "ToyReach-v0.reach.seed0"
NOTHING_TRAINED = Budget(epochs=0, cycles=1, updates_per_cycle=1, test_episodes=2)
SMALL = {"hidden": (8, 8), "batch_size": 16}


@pytest.fixture(autouse=True)
def one_torch_thread():
    """One torch thread, as runs train (``--threads 1``): a 256-wide actor acting step by step is
    several times slower on threads that share busy cores."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


# --- 1. evaluation: a fresh environment of its own, no exploration noise --------------------------
# bug: evaluating on the training environment, or acting with the exploration generator


def test_epoch_zero_evaluation_is_a_deterministic_replay_on_a_fresh_evaluation_env(tmp_path, monkeypatch):
    """The epoch-0 evaluation of a run equals, episode by episode, the untrained policy replayed with
    no noise on a fresh environment seeded ``eval_seed(seed)`` (``modbench.learn.training``), its
    episodes following on from that seeded reset as every episode of ``run_episode`` does."""
    seed, episodes = 3, 4
    budget = Budget(epochs=1, cycles=1, updates_per_cycle=1, test_episodes=episodes)
    played = []

    def spy(env, composer, actor, rng, *args, **kwargs):
        episode = run_episode(env, composer, actor, rng, *args, **kwargs)
        played.append(episode)
        return episode

    monkeypatch.setattr(training, "run_episode", spy)
    settings = {"transfer": "none", "sources": REACH_SOURCE, "buffer_size": 5000}  # a small checkpoint
    curve = make_agent("mddpg", **settings).train(TOY_PUSH, budget, seed)
    monkeypatch.undo()
    evaluation = played[:episodes]  # epoch 0 comes before any training episode
    # the untrained policy: the same run stopped after its epoch-0 evaluation keeps it
    untrained = tmp_path / "untrained"
    make_agent("mddpg", **settings).train(
        TOY_PUSH, Budget(epochs=0, test_episodes=1), seed, checkpoint=untrained
    )
    spec = decomposed(task_spec(TOY_PUSH), DEFAULT)
    composer = Composer(spec)
    controller = PolicyController(load_policy(untrained / POLICY, spec), composer)
    env = make_task(TOY_PUSH)
    assert training.eval_seed(seed) != seed  # kept apart from the training environment's seed
    env.reset(seed=training.eval_seed(seed))
    replay = [run_episode(env, composer, controller, None) for _ in range(episodes)]
    for ran, again in zip(evaluation, replay, strict=True):
        np.testing.assert_array_equal(ran.observations, again.observations)
        np.testing.assert_array_equal(ran.actions, again.actions)
        np.testing.assert_array_equal(ran.active, again.active)
    first = curve[0]
    assert first.epoch == 0 and first.env_steps == 0
    assert first.success_rate == np.mean([e.success for e in replay])
    assert first.mean_return == pytest.approx(np.mean([e.rewards.sum() for e in replay]), abs=1e-12)
    reached = np.mean([e.active.max() > 0 for e in replay])
    assert first.module_success["reach_object"] == reached
    # the test discriminates: a replay with noise, or on the training env's stream, plays otherwise
    saved = controller.saved

    class Exploring:  # the same policy acting as training episodes do
        def act(self, obs, active, rng):
            step = composer.views[active].observe(obs["observation"], obs["desired_goal"])
            return saved.policies[active].act(step.observation, step.desired_goal, rng)

    noisy = make_task(TOY_PUSH)
    noisy.reset(seed=training.eval_seed(seed))
    rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
    assert not np.array_equal(run_episode(noisy, composer, Exploring(), rng).actions, replay[0].actions)
    trained_env = make_task(TOY_PUSH)
    trained_env.reset(seed=seed)
    other = run_episode(trained_env, composer, controller, None)
    assert not np.array_equal(other.observations[0], replay[0].observations[0])


# --- 2. hard transfer copies the critic too -------------------------------------------------------
# bug: the actor copied, the critic (and so the first updates' targets) left random


def _saved_module(tmp_path: Path, task: str, module: str, seed: int, **settings) -> tuple[dict, dict]:
    """The weights of ``module`` as M-DDPG initialized it (no training: epochs 0), saved with
    ``save_to``, and the run's ``run_info``."""
    out = tmp_path / "saved"
    agent = make_agent("mddpg", save_to=str(out), **settings)
    agent.train(task, NOTHING_TRAINED, seed)
    name = f"{task.split('/')[-1]}.{module}.seed{seed}"
    return load_file(out / name / "weights.safetensors"), agent.run_info()


@pytest.mark.parametrize(
    "settings",
    [{"transfer": "none", "sources": REACH_SOURCE}, {"transfer": "hard"}],
    ids=["named-source", "hard"],
)
def test_transfer_copies_the_stored_critic_actor_and_normalizers(tmp_path, settings):
    stored = load_file(SHIPPED / SHIPPED_REACH / "weights.safetensors")
    weights, info = _saved_module(tmp_path, TOY_PUSH, "reach_object", 5, **settings)
    choice = next(c for c in info["transfer"] if c["module"] == "reach_object")
    assert [s[0] for s in choice["sources"]] == [SHIPPED_REACH]
    critic = sorted(k for k in stored if k.startswith("critic."))
    assert critic and critic == sorted(k for k in weights if k.startswith("critic."))
    for key in stored:  # critic, actor and normalizer statistics, exactly as stored
        np.testing.assert_array_equal(weights[key], stored[key], err_msg=key)


# --- 3. soft transfer averages by similarity ------------------------------------------------------
# bug: the similarity weights ignored (an equal average)


def test_soft_average_weights_the_stored_modules_by_their_similarity(tmp_path):
    shipped = ModuleRepository(SHIPPED).load(SHIPPED_REACH)
    spec = decomposed(task_spec(TOY_PUSH), DEFAULT)
    target = next(v.spec for v in Composer(spec).views if v.spec.name == "reach_object")
    repo = ModuleRepository(tmp_path / "repo")
    base = shipped.descriptor.to_json()
    # the first meets reach_object's own sub-goal the same way; the second is of another robot
    close = ModuleDescriptor(**{**base, "subgoal": target.subgoal, "handover": target.handover,
                                "handover_threshold": target.handover_threshold})  # fmt: skip
    far = ModuleDescriptor(**{**base, "seed": 1, "robot": "another-arm"})
    rng = np.random.default_rng(0)
    tensors = {
        close.id: shipped.tensors,
        far.id: {k: (v + rng.normal(0, 0.5, v.shape) if k.startswith(("actor.", "critic.")) else 2 * v)
                 .astype(v.dtype) for k, v in shipped.tensors.items()},
    }  # fmt: skip
    scores = {}
    for descriptor in (close, far):
        repo.save(descriptor, tensors[descriptor.id])
        scores[descriptor.id] = descriptor_similarity(spec, target, descriptor)
    assert scores[close.id] > scores[far.id] + 0.05  # unequal, by the similarity's own parts
    weights, info = _saved_module(
        tmp_path, TOY_PUSH, "reach_object", 0, transfer="soft", soft_method="average", soft_k=2,
        repo=str(tmp_path / "repo"),
    )  # fmt: skip
    choice = next(c for c in info["transfer"] if c["module"] == "reach_object")
    total = sum(scores.values())
    assert choice["mode"] == "soft-average"
    assert {i: w for i, w in choice["sources"]} == {
        i: pytest.approx(s / total, abs=1e-6) for i, s in scores.items()
    }
    for key, value in weights.items():  # theta = sum_i (s_i / sum s) theta_i
        expected = sum(scores[i] / total * tensors[i][key].astype(np.float64) for i in scores)
        np.testing.assert_allclose(value, expected, rtol=1e-6, atol=1e-6, err_msg=key)


# --- 4. Reptile's outer step and first-order MAML's meta-gradient ------------------------------
# bugs: Reptile's outer step skipped (or its step size ignored); FO-MAML's meta-gradient negated


def _one_meta_iteration(name: str, monkeypatch, **settings):
    """theta before, phi after the inner cycle, a copy of the source learner at phi (its replay and
    generator too: it draws the query batch the agent draws), and theta after, from one
    meta-iteration on one source (``meta_train``: 1 cycle per source, 1 inner cycle)."""
    from modbench.baselines import pretraining

    seen = {}
    real = pretraining.train_cycle

    def spy(source, learner, *args):
        seen["theta"] = _parameters(learner)
        done = real(source, learner, *args)
        seen["phi"] = _parameters(learner)
        seen["learner"] = copy.deepcopy(learner)
        return done

    monkeypatch.setattr(pretraining, "train_cycle", spy)
    agent = make_agent(name, sources=[TOY_REACH], pretrain_epochs=1, **SMALL, **settings)
    budget = Budget(epochs=1, cycles=1, updates_per_cycle=3, test_episodes=1)
    after = agent.meta_train(TOY_PUSH, budget, seed=0, batch=16)
    assert agent.run_info()["pretraining"]["meta_iterations"] == 1
    assert any(not torch.equal(seen["theta"][k], seen["phi"][k]) for k in seen["theta"])  # it adapted
    return seen, {k: torch.from_numpy(v) for k, v in after.items() if k in seen["theta"]}


def _parameters(learner) -> dict[str, torch.Tensor]:
    """The actor's then the critic's parameters, by the names ``MetaParameters.tensors`` gives them."""
    return {
        **{f"actor.{k}": p.detach().clone() for k, p in learner.policy.actor.named_parameters()},
        **{f"critic.{k}": p.detach().clone() for k, p in learner.critic.named_parameters()},
    }


@pytest.mark.parametrize("step", [0.5, 0.2])
def test_one_reptile_iteration_moves_theta_by_the_step_toward_phi(monkeypatch, step):
    seen, after = _one_meta_iteration("reptile", monkeypatch, meta_step=step)
    assert set(after) == set(seen["theta"])
    for key, theta in seen["theta"].items():  # theta += meta_step * mean_i(phi_i - theta), one source
        torch.testing.assert_close(after[key], theta + step * (seen["phi"][key] - theta), msg=key)


@pytest.mark.parametrize("optimizer", ["sgd", "adam"])
def test_one_first_order_maml_iteration_descends_the_query_gradient_at_phi(monkeypatch, optimizer):
    lr = 0.05
    seen, after = _one_meta_iteration("maml_fo", monkeypatch, meta_lr=lr, meta_optimizer=optimizer)
    at_phi = seen["learner"]
    critic_loss, actor_loss = at_phi.losses(at_phi.sample(16))  # the query batch, drawn as the agent does
    names = [f"actor.{k}" for k, _ in at_phi.policy.actor.named_parameters()]
    names += [f"critic.{k}" for k, _ in at_phi.critic.named_parameters()]
    grads = [
        *torch.autograd.grad(actor_loss, list(at_phi.policy.actor.parameters())),
        *torch.autograd.grad(critic_loss, list(at_phi.critic.parameters())),
    ]
    assert set(after) == set(names) and any(float(g.abs().max()) > 1e-4 for g in grads)
    for key, g in zip(names, grads, strict=True):
        theta = seen["theta"][key]
        # the first step of SGD is -lr * g; of Adam, -lr * g / (|g| + eps) (its moments bias-corrected)
        step = g if optimizer == "sgd" else g / (g.abs() + 1e-8)
        torch.testing.assert_close(after[key], theta - lr * step, atol=1e-6, rtol=1e-5, msg=key)


# --- 5. one-hot multi-task: every row of a mixed batch gets its own task's code -----------------
# bug: a mixed batch conditioned on the selected task (or the first row's) only


def test_onehot_rows_of_a_mixed_batch_get_their_own_tasks_code():
    from modbench.baselines.mtl import TaskConditioned, TaskContext

    context = TaskContext()
    net = TaskConditioned(5, (4,), 2, slots=3, heads=False, context=context)
    x = torch.randn(6, 5)
    rows = torch.tensor([2, 0, 1, 1, 0, 2])
    context.rows, context.slot = rows, 0
    mixed = net(x)
    torch.testing.assert_close(
        mixed, net.body(torch.cat([x, torch.nn.functional.one_hot(rows, 3).float()], 1))
    )
    for slot in range(3):
        context.rows, context.slot = None, slot
        torch.testing.assert_close(mixed[rows == slot], net(x)[rows == slot])


def test_a_multitask_update_conditions_each_rows_networks_on_its_own_task():
    from modbench.baselines.mtl import MultiTaskLearner

    reward = lambda a, d: sparse_reward(a, d, 0.05)  # noqa: E731
    learner = MultiTaskLearner(
        slots=2, heads=False, obs_dim=25, goal_dim=3, action_dim=4, max_length=10, reward_fn=reward,
        config=DDPGConfig(**SMALL), seed=0,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    for slot, task in ((1, "a"), (0, "b")):  # slots in another order than the tasks
        learner.add_task(task, slot, HERBuffer(25, 3, 4, 10, 1000, reward))
        learner.select(task)
        learner.store(
            [Segment(rng.normal(size=(11, 25)).astype(np.float32),
                     rng.normal(size=(11, 3)).astype(np.float32),
                     rng.normal(size=(10, 3)).astype(np.float32),
                     rng.uniform(-1, 1, (10, 4)).astype(np.float32))]
        )  # fmt: skip
    learner.select("b")  # acting on b: the update must not condition a's rows on b
    learner.trained = ["a", "b"]
    inputs = []
    hooks = [
        net.body.register_forward_pre_hook(lambda _, args: inputs.append(args[0].detach()))
        for net in (learner.policy.actor, learner.critic)
    ]
    learner.update(16)
    for hook in hooks:
        hook.remove()
    assert len(inputs) >= 3  # the actor once, the critic twice (its loss and the actor's)
    expected = torch.tensor([[0.0, 1.0]] * 16 + [[1.0, 0.0]] * 16)  # a's 16 rows in slot 1, then b's
    for seen in inputs:
        torch.testing.assert_close(seen[:, -2:], expected)


# --- results folders written by hand, for the analysis sections ---------------------------------


def _write_results(root: Path, scenarios: list[dict], epochs: int) -> Path:
    """A results folder with a matrix manifest: ``scenarios`` are dicts with ``name``, ``target``,
    ``arms`` (``[(arm, agent, [task success per epoch, one list per seed]), ...]``) and optionally
    ``compare``, ``reference``, ``twins``; every module of the target (its default decomposition)
    has a success column equal to the task's."""
    budget = {"epochs": epochs, "cycles": 1, "rollouts_per_cycle": 2, "updates_per_cycle": 1,
              "test_episodes": 10, "workers_equivalent": 1, "stop_at_success": None}  # fmt: skip
    runs, records = [], []
    for s in scenarios:
        modules = decomposed(task_spec(s["target"]), DEFAULT).module_names
        arms = []
        for arm, agent, seeds in s["arms"]:
            arms.append(
                {
                    "name": arm,
                    "agent": agent,
                    **({"twin": s["twins"][arm]} if arm in s.get("twins", {}) else {}),
                }
            )
            for seed, success in enumerate(seeds):
                key = f"{s['name']}.{arm}.seed{seed}.x"
                rows = [
                    {"epoch": e, "env_steps": 100 * e, "updates": e, "wall_s": 1.0 + e, "success_rate": v,
                     "mean_return": -50 + 50 * v, **{f"success/{m}": v for m in modules}}
                    for e, v in enumerate(success)
                ]  # fmt: skip
                config = {"scenario": s["name"], "arm": arm, "agent": agent, "task": s["target"],
                          "seed": seed,
                          "budget": budget}  # fmt: skip
                write_finished_run(root / key, config, {}, rows, {})
                runs.append({"key": key, "scenario": s["name"], "arm": arm, "seed": seed})
        records.append({"name": s["name"], "description": "", "target": s["target"], "arms": arms,
                        **({"compare": s["compare"]} if "compare" in s else {}),
                        **({"reference": s["reference"]} if "reference" in s else {})})  # fmt: skip
    seeds = sorted({r["seed"] for r in runs})
    write_json(root / MATRIX_FILE, {"name": "by-hand", "description": "", "seeds": seeds, "budget": budget,
                                    "runs": runs, "scenarios": records})  # fmt: skip
    return root


# --- 6. each scenario gets its own target's floor -------------------------------------------------
# bug: every scenario given the first scenario's floor


SEEDS_OF_AN_ARM = [[0.2, 0.5, 0.8], [0.2, 0.5, 0.6]]


def test_two_scenarios_with_different_targets_get_their_own_floors(tmp_path, monkeypatch):
    root = _write_results(tmp_path / "r", [
        {"name": "push", "target": TOY_PUSH, "arms": [("ddpg_her", "ddpg_her", SEEDS_OF_AN_ARM)]},
        {"name": "reach", "target": TOY_REACH, "arms": [("ddpg_her", "ddpg_her", SEEDS_OF_AN_ARM)]},
    ], epochs=2)  # fmt: skip
    floors = {TOY_PUSH: 0.1, TOY_REACH: 0.4}
    monkeypatch.setattr(floor_module, "trivial_floor", lambda task, resets, seed: floors[task])
    floor_module.measure_floors([TOY_PUSH, TOY_REACH], root)  # what the runner does before training
    from modbench.reporting.build import measure

    measured = measure(load_result_set(root))
    assert {t: f.floor for t, f in measured.floors.items()} == floors
    for scenario, target in (("push", TOY_PUSH), ("reach", TOY_REACH)):
        for metric in ("asymptotic", "auc"):
            plain = find_row(measured.rows, scenario, "ddpg_her", "task", metric)
            above = find_row(measured.rows, scenario, "ddpg_her", "task", f"{metric}_above_floor")
            floor = floors[target]
            assert above.value == pytest.approx((plain.value - floor) / (1 - floor)), (scenario, metric)
            assert f"above the floor {floor:.3f}" in above.note
    record = {f["task"]: f["scenarios"] for f in measured.record()["floors"]}
    assert record == {TOY_PUSH: ["push"], TOY_REACH: ["reach"]}


# --- 7. the thesis' claims: "over" is strict, an upper censoring bound is not exact ---------------
# bugs: "over 80%" read as ">= 80%"; a reduction that is at most a value taken as that value

ROLES = {"thesis-s1": ThesisRole(1, "mddpg-from-reach", "mddpg-from-push"),
         "thesis-s2": ThesisRole(2, "mddpg-from-reach", "mddpg-from-pnp")}  # fmt: skip
CLAIM_ARMS = (("mddpg-from-reach", "mddpg"), ("ddpg_her-scratch", "ddpg_her"))


def _arm(scenario: str, arm: str, agent: str, success: list[list[float]], task: str = "t") -> ArmCurves:
    values = np.array(success, dtype=np.float64)
    n, points = values.shape
    return ArmCurves(
        scenario=scenario, arm=arm, agent=agent, task=task, seeds=tuple(range(n)),
        epochs=np.arange(float(points)),
        env_steps=5000.0 * np.arange(points), success=values, returns=-50 + 50 * values, modules={},
        wall_s=np.ones(n), wall=np.ones((n, points)), pretraining_steps=np.zeros(n, dtype=int),
        evaluated=np.full(n, points), stopped=np.zeros(n, dtype=bool),
    )  # fmt: skip


def _claims_results() -> ResultSet:
    scenarios = [ScenarioInfo(s, "", "t", CLAIM_ARMS, thesis=role) for s, role in ROLES.items()]
    arms = {(s.name, a): _arm(s.name, a, agent, [[0.0, 0.9, 0.9, 0.9, 0.9]] * 5) for s in scenarios
            for a, agent in CLAIM_ARMS}  # fmt: skip
    runs = [
        RunRecord(Path(f"r/{s.name}.{a}"), {"scenario": s.name, "arm": a, "budget": {"epochs": 4}},
                  Budget(epochs=4), [], {}, {})
        for s in scenarios for a, _ in CLAIM_ARMS
    ]  # fmt: skip
    return ResultSet(Path("r"), "m", "", {"epochs": 4}, tuple(range(5)), scenarios, arms, [], runs, [])


def _reduction(scenario: str, value: float, note: str = "") -> MetricRow:
    return MetricRow(scenario, "mddpg-from-reach", "task", "ttt_reduction", value, value, value, 5, 5, note)


@pytest.mark.parametrize(
    ("s1", "s2", "statuses"),
    [
        (0.80, 0.70, [NOT_HELD, NOT_HELD, NOT_HELD]),  # exactly the thesis' numbers: not "over" them
        (0.8000001, 0.7000001, [HELD, HELD, HELD]),  # the mean 0.7500001 is over 75%
        (0.85, 0.65, [HELD, NOT_HELD, NOT_HELD]),  # mean 0.75: not over 75%
    ],
)
def test_over_a_percentage_is_strictly_over_it(s1, s2, statuses):
    claims = thesis_claims(_claims_results(), [_reduction("thesis-s1", s1), _reduction("thesis-s2", s2)])
    assert [c.status for c in claims[:3]] == statuses


def test_an_upper_censoring_bound_decides_only_a_claim_it_refutes():
    at_most = "a censoring bound (at most this): this arm never reached 60% in some runs, counted at its cap"
    results = _claims_results()
    high = thesis_claims(results, [_reduction("thesis-s1", 0.9, at_most), _reduction("thesis-s2", 0.9)])
    # at most 90% may be below 80%: neither held nor refuted
    assert high[0].status == NOT_MEASURED and "≤ 90% (a censoring bound)" in high[0].measured
    assert "the censoring bounds cannot decide it" in high[0].measured
    assert high[2].status == NOT_MEASURED  # the average reads the bound too
    low = thesis_claims(results, [_reduction("thesis-s1", 0.5, at_most), _reduction("thesis-s2", 0.9)])
    assert low[0].status == NOT_HELD  # at most 50%: certainly not over 80%


# --- 8. the store refuses NaN in every column of a curve ----------------------------------------
# bug: only the rate columns checked for finite values


@pytest.mark.parametrize("column", ["env_steps", "wall_s", "mean_return", "updates", "epoch"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_check_curve_refuses_a_non_finite_value_in_any_column(column, bad):
    rows = [{"epoch": float(e), "env_steps": 100.0 * e, "updates": float(e), "wall_s": 1.0 + e,
             "success_rate": 0.5, "mean_return": -25.0, "success/reach_object": 0.5}
            for e in range(3)]  # fmt: skip
    assert check_curve(rows) is None
    rows[1][column] = bad
    problem = check_curve(rows)
    assert problem is not None and f"row 2: {column} = {bad!r} is not a finite number" in problem


@pytest.mark.parametrize("column", ["env_steps", "wall_s", "mean_return", "updates"])
def test_a_finished_run_with_nan_in_a_column_is_corrupt(tmp_path, column):
    rows = [{"epoch": e, "env_steps": 100 * e, "updates": e, "wall_s": 1.0 + e, "success_rate": 0.5,
             "mean_return": -25.0} for e in range(3)]  # fmt: skip
    run = tmp_path / "run"
    write_finished_run(run, {"budget": {"epochs": 2}}, {}, rows, {})
    lines = (run / CURVE_FILE).read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[2].split(",")
    cells[header.index(column)] = "nan"
    (run / CURVE_FILE).write_text("\n".join([lines[0], lines[1], ",".join(cells), *lines[3:]]) + "\n")
    with pytest.raises(CorruptRunError, match=f"{column} = nan is not a finite number"):
        read_run(run)


# --- 9. the report's table of declared pairs holds every pair -----------------------------------
# bug: only a scenario's (or an arm's) first declared pair shown

TTT_TRANSFER = [[0, 1, 1, 1, 1, 1, 1], [0, 0, 0, 1, 1, 1, 1]]  # running mean of 3 at 60%: epochs 2, 4
TTT_REFERENCE = [[0, 0, 0, 0, 0, 1, 1], [0, 0, 0, 0, 1, 0, 1]]  # epochs 6, 6 (a lone 1 at epoch 4)


def _paired_results(tmp_path: Path) -> ResultSet:
    return load_result_set(_write_results(tmp_path / "pairs", [{
        "name": "toy", "target": TOY_PUSH,
        "arms": [("mddpg-from-reach", "mddpg", TTT_TRANSFER), ("mddpg-scratch", "mddpg", TTT_REFERENCE),
                 ("finetune", "finetune", TTT_TRANSFER), ("ddpg_her-scratch", "ddpg_her", TTT_REFERENCE)],
        "compare": [["mddpg-from-reach", "mddpg-scratch"], ["mddpg-from-reach", "finetune"],
                    ["ddpg_her-scratch", "mddpg-from-reach"]],
    }], epochs=6))  # fmt: skip


def test_every_declared_pair_is_in_the_reports_tables(tmp_path):
    from modbench.reporting.tables import markdown, metric_tables

    results = _paired_results(tmp_path)
    rows = metric_rows(results)
    tables = metric_tables(results, rows, results.scenarios[0])
    pairs = {(r["arm"], r["twin"], r["quantity"]) for r in tables["pairs"]}
    declared = [("mddpg-from-reach", "mddpg-scratch"), ("mddpg-from-reach", "finetune"),
                ("ddpg_her-scratch", "mddpg-from-reach")]  # fmt: skip
    quantities = ("task success", "module reach_object", "module push")
    assert pairs == {(a, b, q) for a, b in declared for q in quantities}
    text = markdown(results, rows, run_rows(results), [], [])
    for against in ("mddpg-scratch", "finetune"):
        assert f"(vs `{against}`)" in text


# --- 10. the IQM's interval: the range from 2-4 seeds, rliable's bootstrap from 5 -----------------
# bug: the interval halved (or narrowed in any other way)


def _aggregate_results(arm_scores: list[list[float]], reference_scores: list[list[float]]) -> ResultSet:
    """Two scenarios; each run's success constant over its 5 evaluations, so its area is that value."""
    scenarios, arms = [], {}
    for j, name in enumerate(("s1", "s2")):
        pair = (("mddpg", "mddpg"), ("ddpg_her", "ddpg_her"))
        scenarios.append(ScenarioInfo(name, "", "t", pair))
        for (arm, agent), scores in zip(pair, (arm_scores, reference_scores), strict=True):
            arms[(name, arm)] = _arm(name, arm, agent, [[run[j]] * 5 for run in scores])
    return ResultSet(Path("r"), "m", "", {}, (), scenarios, arms, [], [], [])


def _task_aggregate(results: ResultSet, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # arch's RandomState deprecation, inside rliable
        found = aggregates(results, **kwargs)
    return next(a for a in found if (a.arm, a.score) == ("mddpg", "task success AUC"))


def test_the_iqm_range_from_three_seeds_is_the_iqm_of_the_extreme_resamples():
    # runs x scenarios; IQM = rliable's: trim 25% of all values at each end, then the mean
    arm = [[0.125, 0.5], [0.25, 0.625], [0.5, 0.875]]
    reference = [[0.0, 0.5], [0.125, 0.5], [0.25, 0.75]]
    found = _task_aggregate(_aggregate_results(arm, reference))
    # point: [.125 .25 .5 .5 .625 .875] -> [.25 .5 .5 .625]; low: every scenario's worst run,
    # [.125 .125 .125 .5 .5 .5] -> [.125 .125 .5 .5]; high: the best, [.5 .5 .5 .875 .875 .875] -> ...
    assert found.iqm == pytest.approx((0.46875, 0.3125, 0.6875))
    assert found.iqm_label == "range (n=3)"
    # P(arm > reference), ties half, per scenario then averaged: s1 (1.5 + 2.5 + 3) / 9, s2 (1 + 2 + 3) / 9;
    # its range: every scenario's worst run of the arm against the reference's best (0 in both), and
    # the reverse (1 in both)
    assert found.improvement == pytest.approx((13 / 18, 0.0, 1.0))


FIVE_ARM = [[0.1, 0.55], [0.2, 0.65], [0.35, 0.6], [0.4, 0.9], [0.8, 0.7]]  # runs x scenarios
FIVE_REFERENCE = [[0.0, 0.5], [0.1, 0.45], [0.3, 0.3], [0.2, 0.6], [0.05, 0.2]]


@pytest.fixture
def global_numpy_state():
    """rliable's stratified bootstrap draws from numpy's global generator (below): set it, then
    put it back as it was."""
    state = np.random.get_state()
    yield
    np.random.set_state(state)


def test_the_iqm_interval_from_five_seeds_is_rliables_stratified_bootstrap(global_numpy_state):
    from rliable import library
    from rliable import metrics as rliable_metrics

    arm, reference = np.array(FIVE_ARM), np.array(FIVE_REFERENCE)
    reps = 300
    np.random.seed(0)
    found = _task_aggregate(_aggregate_results(FIVE_ARM, FIVE_REFERENCE), reps=reps, seed=0)
    np.random.seed(0)  # the same draws, in the same order: the IQM's, then the improvement's
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        point, interval = library.get_interval_estimates(
            {"x": arm}, lambda x: np.array([rliable_metrics.aggregate_iqm(x)]), reps=reps,
            random_state=np.random.RandomState(0),
        )  # fmt: skip
        p_point, p_interval = library.get_interval_estimates(
            {"x": [arm, reference]},
            lambda x, y: np.array([rliable_metrics.probability_of_improvement(x, y)]),
            reps=reps, random_state=np.random.RandomState(0),
        )  # fmt: skip
    assert found.iqm == pytest.approx((point["x"][0], interval["x"][0][0], interval["x"][1][0]))
    assert found.iqm[2] - found.iqm[1] > 0.1 and found.iqm_label == "95% CI (n=5)"
    assert found.improvement == pytest.approx((p_point["x"][0], p_interval["x"][0][0], p_interval["x"][1][0]))


def test_the_five_seed_intervals_follow_the_seed_alone(global_numpy_state):
    results = _aggregate_results(FIVE_ARM, FIVE_REFERENCE)
    np.random.seed(1)
    first = _task_aggregate(results, reps=300, seed=0)
    np.random.seed(2)  # another state of the global generator, the same seed asked for
    again = _task_aggregate(results, reps=300, seed=0)
    assert (first.iqm, first.improvement) == (again.iqm, again.improvement)


# --- 11. every learner default is OpenAI baselines HER's -------------------------------------------
# bug: a default moved (random_eps 0.3 -> 0, say)

HER_DEFAULTS = {
    "hidden": (256, 256, 256), "lr_actor": 1e-3, "lr_critic": 1e-3, "buffer_size": 1_000_000, "polyak": 0.95,
    "action_l2": 1.0, "clip_obs": 200.0, "batch_size": 256, "random_eps": 0.3, "noise_eps": 0.2,
    "replay_k": 4, "norm_eps": 0.01, "norm_clip": 5.0, "max_u": 1.0, "gamma": None,  # None: 1 - 1/T
}  # fmt: skip


@pytest.mark.parametrize(
    ("name", "settings"),
    [("ddpg_her", {}), ("mddpg", {}), *((b, {"sources": [TOY_REACH]}) for b in
     ("finetune", "mtl_onehot", "mtl_multihead", "reptile", "maml_fo"))],
)  # fmt: skip
def test_every_learner_agent_defaults_to_baselines_her(name, settings):
    resolved = make_agent(name, **settings).settings()
    assert {
        k: tuple(v) if k == "hidden" else v for k, v in resolved.items() if k in HER_DEFAULTS
    } == HER_DEFAULTS
    assert make_agent(name, **settings).batch_size(Budget(workers_equivalent=2)) == 512


# --- 12. time to threshold: the running mean of 3, and the reduction's direction ------------------
# bugs: the first single crossing taken for the running-mean rule; the reduction's arms swapped


def test_time_to_threshold_is_read_at_the_last_of_three_evaluations_averaging_the_threshold():
    curves = np.array(TTT_TRANSFER + TTT_REFERENCE, dtype=np.float64)
    epochs = np.arange(7.0)
    assert metrics.time_to_threshold(curves, epochs).tolist() == [2.0, 4.0, 6.0, 6.0]
    assert metrics.time_to_threshold(curves, epochs, window=1).tolist() == [1.0, 3.0, 5.0, 4.0]
    assert metrics.time_to_threshold(np.array([[0, 1, 0, 0, 1, 0]], float), np.arange(6.0))[0] == math.inf
    assert metrics.ttt_reduction(np.array([2.0, 4.0]), np.array([6.0, 6.0]), 6.0) == metrics.Reduction(
        0.5, "exact"
    )
    assert metrics.ttt_reduction(np.array([6.0, 6.0]), np.array([2.0, 4.0]), 6.0) == metrics.Reduction(
        -1.0, "exact"
    )


def test_the_metric_rows_read_the_running_mean_rule_and_each_pair_its_own_way(tmp_path):
    results = _paired_results(tmp_path)
    rows = metric_rows(results)

    def value(arm: str, metric: str) -> float:
        found = find_row(rows, "toy", arm, "task", metric)
        assert found is not None, (arm, metric)
        return found.value

    assert value("mddpg-from-reach", "ttt_epochs") == pytest.approx(3.0)  # the mean of 2 and 4
    assert value("mddpg-from-reach", "ttt_epochs_first_crossing") == pytest.approx(2.0)  # of 1 and 3
    assert value("ddpg_her-scratch", "ttt_epochs") == pytest.approx(6.0)
    assert value("ddpg_her-scratch", "ttt_epochs_first_crossing") == pytest.approx(4.5)  # of 5 and 4
    assert value("mddpg-from-reach", "ttt_reduction") == pytest.approx(0.5)  # 1 - 3 / 6, against DDPG+HER
    assert value("ddpg_her-scratch", "ttt_reduction_vs:mddpg-from-reach") == pytest.approx(-1.0)  # 1 - 6 / 3
    assert value("mddpg-from-reach", "ttt_reduction_vs:finetune") == pytest.approx(0.0)
    runs = {(r.arm, r.seed): r.ttt_epochs for r in run_rows(results)}
    assert [runs[("mddpg-from-reach", s)] for s in (0, 1)] == [2.0, 4.0]
    assert [runs[("ddpg_her-scratch", s)] for s in (0, 1)] == [6.0, 6.0]
