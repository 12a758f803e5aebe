"""``check_task``: small named checks that a task honours the GoalTask contract.

Each check returns a short message when it passes and raises ``CheckFailed`` with an actionable
message when it does not; ``check_task`` runs them all and never stops at the first failure.
Beyond Gymnasium's own checker, it relabels ``desired := achieved`` and expects the success
reward (robosuite's gym wrapper, for one, ignores the goals it is given, which breaks HER
silently), and it follows the module graph with a sub-goal-seeking scripted policy.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np
from gymnasium.utils.env_checker import check_env

from modbench.core.episodes import run_episode
from modbench.core.features import ACTION_DIM, FeatureLayout
from modbench.core.modules import Composer
from modbench.core.registry import make_task, task_spec
from modbench.core.spec import TaskSpec

SEEKING_GAIN = 10.0
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


class CheckFailed(Exception):
    """A check found the task in breach of its contract; the message says what to fix."""


@dataclass(frozen=True)
class CheckResult:
    name: str
    passed: bool
    message: str


@dataclass
class Rollout:
    """One episode: ``observations[t]`` precedes ``actions[t]``, which yields ``rewards[t]``, ``infos[t]``."""

    observations: list[dict[str, np.ndarray]]
    actions: list[np.ndarray]
    rewards: list[float]
    infos: list[dict[str, Any]]
    active_modules: list[int]


def seeking_action(composer: Composer, obs: dict[str, np.ndarray], noise: np.ndarray) -> np.ndarray:
    """Move the end-effector toward the active module's sub-goal (plus ``noise``)."""
    view = composer.views[composer.active]
    ee = composer.layout.get(obs["observation"], "ee_pos")
    target = view.subgoal(obs["observation"], obs["desired_goal"])
    action = np.zeros(ACTION_DIM)
    action[:3] = SEEKING_GAIN * (target - ee)
    return np.clip(action + noise, -1.0, 1.0).astype(np.float32)


class _Scripted:
    """Acts at random (the env's own action space) or by the sub-goal-seeking script, plus noise."""

    def __init__(self, env: gymnasium.Env, composer: Composer, policy: str, noise: float, seed: int) -> None:
        self.env, self.composer, self.policy, self.noise = env, composer, policy, noise
        self.rng = np.random.default_rng(seed)

    def act(self, obs: dict[str, np.ndarray], active: int, rng: np.random.Generator | None) -> np.ndarray:
        if self.policy == "random":
            return np.asarray(self.env.action_space.sample())
        return seeking_action(self.composer, obs, self.noise * self.rng.standard_normal(ACTION_DIM))


def rollout(env: gymnasium.Env, spec: TaskSpec, seed: int, policy: str, noise: float = 0.0) -> Rollout:
    """Run one episode with ``policy`` "random" or "seeking" (the sub-goal-seeking script), at most
    ``spec.max_episode_steps`` steps (an adapter that never truncates is still stopped)."""
    composer = Composer(spec)
    env.action_space.seed(seed)
    infos: list[dict[str, Any]] = []
    limited = gymnasium.wrappers.TimeLimit(env, spec.max_episode_steps)
    episode = run_episode(limited, composer, _Scripted(env, composer, policy, noise, seed), None, seed, infos)
    observations = [
        {"observation": o, "achieved_goal": a, "desired_goal": d}
        for o, a, d in zip(episode.observations, episode.achieved_goals, episode.desired_goals, strict=True)
    ]
    return Rollout(observations, list(episode.actions), [float(r) for r in episode.rewards], infos,
                   [int(m) for m in episode.active])  # fmt: skip


def _stack(rollouts: list[Rollout], key: str) -> np.ndarray:
    return np.stack([o[key] for r in rollouts for o in r.observations[1:]])


# --- the checks ------------------------------------------------------------------------------


def check_gymnasium_api(env: gymnasium.Env, spec: TaskSpec, seed: int) -> str:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            check_env(env.unwrapped, skip_render_check=True, skip_close_check=True)
        except Exception as exc:  # noqa: BLE001 - report whatever Gymnasium's checker raised
            raise CheckFailed(f"gymnasium.utils.env_checker.check_env failed: {exc}") from exc
    notes = sorted({_ANSI.sub("", str(w.message)).splitlines()[0][:100] for w in caught})
    return "passed" + (f" with {len(notes)} warning(s): " + "; ".join(notes) if notes else "")


def check_canonical_spaces(env: gymnasium.Env, spec: TaskSpec, seed: int) -> str:
    space = env.action_space
    if not isinstance(space, gymnasium.spaces.Box) or space.shape != (ACTION_DIM,):
        raise CheckFailed(f"action space must be Box(-1, 1, ({ACTION_DIM},)), got {space}")
    if not (np.all(space.low == -1.0) and np.all(space.high == 1.0)):
        raise CheckFailed(f"action bounds must be [-1, 1], got [{space.low}, {space.high}]")
    obs_space = env.observation_space
    if not isinstance(obs_space, gymnasium.spaces.Dict):
        raise CheckFailed(f"observation space must be a Dict, got {type(obs_space).__name__}")
    keys = set(obs_space.spaces)
    if keys != {"observation", "achieved_goal", "desired_goal"}:
        raise CheckFailed(
            f"observation keys must be observation/achieved_goal/desired_goal, got {sorted(keys)}"
        )
    size = FeatureLayout(spec.features).size
    shapes = {k: obs_space.spaces[k].shape for k in keys}
    if shapes["observation"] != (size,):
        raise CheckFailed(
            f"observation has shape {shapes['observation']} but the spec's features {list(spec.features)} "
            f"make ({size},)"
        )
    if shapes["achieved_goal"] != (3,) or shapes["desired_goal"] != (3,):
        raise CheckFailed(f"goals must have shape (3,), got {shapes}")
    return f"action Box(-1, 1, ({ACTION_DIM},)); observation ({size},) = {'+'.join(spec.features)}"


def check_seeding(env: gymnasium.Env, spec: TaskSpec, seed: int) -> str:
    first = rollout(env, spec, seed, "random")
    second = rollout(env, spec, seed, "random")
    for t, (a, b) in enumerate(zip(first.observations, second.observations, strict=True)):
        for key in a:
            if not np.array_equal(a[key], b[key]):
                raise CheckFailed(
                    f"reset(seed={seed}) then the same actions gave different {key!r} at step {t}: "
                    "seed every random generator from reset's seed (self.np_random)"
                )
    other = rollout(env, spec, seed + 1, "random")
    if np.array_equal(other.observations[0]["desired_goal"], first.observations[0]["desired_goal"]):
        raise CheckFailed(f"reset(seed={seed}) and reset(seed={seed + 1}) gave the same goal")
    return f"two episodes with seed {seed} identical over {len(first.actions)} steps; seed {seed + 1} differs"


def check_batched_reward(env: gymnasium.Env, spec: TaskSpec, seed: int) -> str:
    rollouts = [rollout(env, spec, seed + i, "seeking", noise=0.3) for i in range(3)]
    achieved, desired = _stack(rollouts, "achieved_goal"), _stack(rollouts, "desired_goal")
    infos = [i for r in rollouts for i in r.infos[1:]]
    # relabel half of the rows with other rows' achieved goals, as HER does
    rng = np.random.default_rng(seed)
    desired = np.where(rng.random((len(desired), 1)) < 0.5, achieved[rng.permutation(len(achieved))], desired)
    batched = np.asarray(env.unwrapped.compute_reward(achieved, desired, infos))  # type: ignore[attr-defined]
    if batched.shape != (len(achieved),):
        raise CheckFailed(
            f"compute_reward on a batch of {len(achieved)} goals returned shape {batched.shape}: "
            "compute distances over the last axis only"
        )
    rows = np.array(
        [env.unwrapped.compute_reward(a, d, i) for a, d, i in zip(achieved, desired, infos, strict=True)]  # type: ignore[attr-defined]
    )
    bad = np.flatnonzero(rows != batched)
    if bad.size:
        raise CheckFailed(f"batched compute_reward differs from row-by-row calls at rows {bad[:5].tolist()}")
    return f"{len(achieved)} relabelled rows agree ({int((batched == 0).sum())} successes)"


def check_reward_consistency(env: gymnasium.Env, spec: TaskSpec, seed: int) -> str:
    rollouts = [rollout(env, spec, seed, "random"), rollout(env, spec, seed + 1, "seeking", noise=0.1)]
    for r in rollouts:
        if "is_success" not in r.infos[0]:
            raise CheckFailed("reset's info has no 'is_success'")
        for t, (reward, obs, info) in enumerate(zip(r.rewards, r.observations[1:], r.infos[1:], strict=True)):
            if "is_success" not in info:
                raise CheckFailed(f"step {t}: info has no 'is_success'")
            expected = float(
                env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)  # type: ignore[attr-defined]
            )
            if reward != expected:
                raise CheckFailed(
                    f"step {t}: reward {reward} != compute_reward(achieved_goal, desired_goal, info)"
                    f" = {expected}"
                )
            if bool(info["is_success"]) != (reward == 0.0):
                raise CheckFailed(f"step {t}: is_success={info['is_success']} disagrees with reward {reward}")
    steps = sum(len(r.rewards) for r in rollouts)
    return f"reward == compute_reward(...) and is_success agree on {steps} steps"


def check_relabel_to_success(env: gymnasium.Env, spec: TaskSpec, seed: int) -> str:
    r = rollout(env, spec, seed, "random")
    achieved = np.stack([o["achieved_goal"] for o in r.observations])
    compute = env.unwrapped.compute_reward  # type: ignore[attr-defined]
    relabelled = np.asarray(compute(achieved, achieved.copy(), r.infos))
    if not np.all(relabelled == 0.0):
        raise CheckFailed(
            "compute_reward(achieved, desired=achieved) is not the success reward 0 on "
            f"{int((relabelled != 0).sum())} of {len(achieved)} rows: the reward must be computed from "
            "the goals it is given (HER relabels them)"
        )
    far = np.asarray(compute(achieved, achieved + 10.0, r.infos))
    if not np.all(far == -1.0):
        raise CheckFailed("compute_reward with goals 10 m away is not -1: the reward ignores the goals")
    return f"desired := achieved gives reward 0 on all {len(achieved)} rows; goals 10 m away give -1"


def check_module_views(env: gymnasium.Env, spec: TaskSpec, seed: int) -> str:
    r = rollout(env, spec, seed, "random")
    observation = np.stack([o["observation"] for o in r.observations])
    desired = np.stack([o["desired_goal"] for o in r.observations])
    parts = []
    for view in Composer(spec).views:
        declared = FeatureLayout(view.spec.features).size
        step = view.observe(observation, desired)
        n = len(observation)
        expected = {"observation": (n, declared), "achieved_goal": (n, 3), "desired_goal": (n, 3)}
        got = {
            "observation": step.observation.shape,
            "achieved_goal": step.achieved_goal.shape,
            "desired_goal": step.desired_goal.shape,
        }
        if got != expected:
            raise CheckFailed(f"module {view.spec.name!r}: view shapes {got}, spec declares {expected}")
        single = view.observe(observation[0], desired[0])
        if single.observation.shape != (declared,):
            raise CheckFailed(
                f"module {view.spec.name!r}: unbatched view has shape {single.observation.shape}"
            )
        if not np.all(view.compute_reward(step.achieved_goal, step.achieved_goal) == 0.0):
            raise CheckFailed(f"module {view.spec.name!r}: relabelling desired := achieved is not a success")
        parts.append(f"{view.spec.name} obs ({declared},) goal (3,)")
    return "; ".join(parts)


def check_module_graph(env: gymnasium.Env, spec: TaskSpec, seed: int, episodes: int = 5) -> str:
    names = spec.module_names
    handovers = 0
    for i in range(episodes):
        r = rollout(env, spec, seed + i, "seeking", noise=0.1)
        sequence = r.active_modules
        previous = 0
        for t, active in enumerate(sequence):
            if active != previous:
                hops, node = [], names[previous]
                while node != names[active]:
                    nxt = spec.successor(node)
                    if nxt is None:
                        raise CheckFailed(
                            f"episode {i} step {t}: control moved {names[previous]} -> {names[active]}, "
                            "which no path of the module graph allows"
                        )
                    hops.append(nxt)
                    node = nxt
                handovers += len(hops)
            previous = active
    if len(names) > 1 and handovers == 0:
        raise CheckFailed(
            f"in {episodes} episodes of a sub-goal-seeking policy, {names[0]!r} never handed over: "
            f"check its sub-goal and handover_threshold ({spec.modules[0].handover_threshold} m)"
        )
    graph = " -> ".join(names)
    return f"graph {graph}; {handovers} hand-over(s) in {episodes} scripted episodes, all along edges"


CHECKS: dict[str, Callable[[gymnasium.Env, TaskSpec, int], str]] = {
    "gymnasium_api": check_gymnasium_api,
    "canonical_spaces": check_canonical_spaces,
    "seeding": check_seeding,
    "batched_reward": check_batched_reward,
    "reward_consistency": check_reward_consistency,
    "relabel_to_success": check_relabel_to_success,
    "module_views": check_module_views,
    "module_graph": check_module_graph,
}


def check_task(task: str | TaskSpec, seed: int = 0) -> list[CheckResult]:
    """Run every check of ``CHECKS`` on a registered task (an id or its spec)."""
    spec = task if isinstance(task, TaskSpec) else task_spec(task)
    env = make_task(spec.id)
    results = []
    try:
        for name, check in CHECKS.items():
            try:
                results.append(CheckResult(name, True, check(env, spec, seed)))
            except CheckFailed as failure:
                results.append(CheckResult(name, False, str(failure)))
    finally:
        env.close()
    return results
