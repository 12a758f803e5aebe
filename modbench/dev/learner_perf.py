"""The learner's speed, printed side by side in one run (``modbench perf learner``): the update
against its arithmetic floor (the FLOPs of its matrix products at the rate this core sustains at
their shapes) and a bare eager PyTorch update, a thesis epoch per phase, the training loop against
SB3 DDPG+HER, and memory.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from modbench.core.features import ACTION_DIM
from modbench.core.registry import make_task, task_spec

# --- learner ---------------------------------------------------------------------------------


def _fetch_push_like_learner(buffer_size: int, seed: int = 0) -> Any:
    """A learner of FetchPush's shapes (25-dim obs, 3-dim goal, 4-dim action, T=50), buffer filled."""
    from modbench.core.modules import sparse_reward
    from modbench.learn.ddpg import DDPGConfig, DDPGLearner
    from modbench.learn.replay import Segment

    learner = DDPGLearner(
        25,
        3,
        ACTION_DIM,
        50,
        lambda a, d: sparse_reward(a, d, 0.05),
        DDPGConfig(buffer_size=buffer_size),
        seed,
    )
    rng = np.random.default_rng(seed)
    segments = [
        Segment(
            rng.normal(size=(51, 25)),
            rng.normal(size=(51, 3)),
            rng.normal(size=(50, 3)),
            rng.uniform(-1, 1, (50, ACTION_DIM)),
        )
        for _ in range(100)
    ]
    learner.store(segments)
    return learner


class BareUpdate:
    """The compute floor: one DDPG update of the same 3x256 networks and batch, in plain PyTorch.

    Written as the usual single-file implementations do (CleanRL style): pre-made tensors, no
    sampling, no normalization; critic step, then actor step; Adam with PyTorch's defaults.
    """

    def __init__(self, obs_dim: int = 25, goal_dim: int = 3, action_dim: int = 4, batch: int = 256) -> None:
        import torch

        from modbench.learn.ddpg import mlp

        self.torch = torch
        d = obs_dim + goal_dim
        self.actor, self.critic = (
            mlp([d, 256, 256, 256, action_dim], torch.nn.Tanh()),
            mlp([d + action_dim, 256, 256, 256, 1]),
        )
        self.target_actor, self.target_critic = (
            mlp([d, 256, 256, 256, action_dim], torch.nn.Tanh()),
            mlp([d + action_dim, 256, 256, 256, 1]),
        )
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=1e-3)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=1e-3)
        self.x, self.x_next = torch.randn(batch, d), torch.randn(batch, d)
        self.u, self.r = torch.rand(batch, action_dim) * 2 - 1, -torch.ones(batch, 1)

    def __call__(self) -> None:
        torch = self.torch
        with torch.no_grad():
            q_next = self.target_critic(torch.cat([self.x_next, self.target_actor(self.x_next)], 1))
            target = (self.r + 0.98 * q_next).clamp(-50.0, 0.0)
        critic_loss = (self.critic(torch.cat([self.x, self.u], 1)) - target).pow(2).mean()
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        pi = self.actor(self.x)
        actor_loss = -self.critic(torch.cat([self.x, pi], 1)).mean() + pi.pow(2).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()


Gemm = tuple[int, int, int]  # (m, k, n): an (m, k) @ (k, n) matrix product


def update_gemms(
    obs_dim: int, goal_dim: int, action_dim: int, hidden: tuple[int, ...], batch: int
) -> list[Gemm]:
    """The matrix products of one DDPG learner update (``DDPGLearner.update_on``), in the order of
    the computation: the five forward passes (target actor and critic on the next states, the
    critic on the stored actions, the actor, the critic on the actor's actions), the critic loss'
    backward pass (weight gradients, input gradients below the first layer) and the actor loss'
    (through the critic to the actions, input gradients only; then the actor's weight and input
    gradients). Biases, activations and Adam are elementwise: left out of the floor."""
    x = obs_dim + goal_dim
    actor = list(zip([x, *hidden], [*hidden, action_dim], strict=True))
    critic = list(zip([x + action_dim, *hidden], [*hidden, 1], strict=True))

    def forward(layers: list[tuple[int, int]]) -> list[Gemm]:
        return [(batch, i, o) for i, o in layers]

    def weight_grads(layers: list[tuple[int, int]]) -> list[Gemm]:
        return [(o, batch, i) for i, o in layers]

    def input_grads(layers: list[tuple[int, int]]) -> list[Gemm]:
        return [(batch, o, i) for i, o in layers]

    return [
        *forward(actor), *forward(critic), *forward(critic), *forward(actor), *forward(critic),
        *weight_grads(critic), *input_grads(critic[1:]),
        *input_grads(critic), *weight_grads(actor), *input_grads(actor[1:]),
    ]  # fmt: skip


def gemm_flops(gemms: list[Gemm]) -> float:
    return float(sum(2 * m * k * n for m, k, n in gemms))


class ArithmeticFloor:
    """One call runs every matrix product of a learner update, each at its own shape, with nothing
    else: the time no implementation of that update in fp32 on this core can go below (the
    elementwise work, a few percent of the FLOPs, is not in it)."""

    def __init__(self, gemms: list[Gemm]) -> None:
        import torch

        self.gemms = gemms
        self.operands = [(torch.randn(m, k), torch.randn(k, n), torch.empty(m, n)) for m, k, n in gemms]
        self.mm = torch.mm

    def __call__(self) -> None:
        for a, b, out in self.operands:
            self.mm(a, b, out=out)


def interleaved_ms(candidates: dict[str, Callable[[], Any]], calls: int, chunks: int) -> dict[str, float]:
    """Milliseconds per call of each candidate, timed in alternating chunks (same load for all)."""
    totals = dict.fromkeys(candidates, 0.0)
    per_chunk = max(1, calls // chunks)
    names = list(candidates)
    for fn in candidates.values():  # warm-up
        for _ in range(5):
            fn()
    for chunk in range(chunks):
        for name in names if chunk % 2 == 0 else names[::-1]:
            fn = candidates[name]
            start = time.perf_counter()
            for _ in range(per_chunk):
                fn()
            totals[name] += time.perf_counter() - start
    return {name: 1e3 * total / (per_chunk * chunks) for name, total in totals.items()}


#: What ``modbench perf learner`` asks of the learner: the update within this factor of its
#: arithmetic floor, and the ddpg_her training loop this many times SB3 DDPG+HER's env steps/s.
MAX_UPDATE_OVER_FLOOR = 1.25
MIN_LOOP_OVER_SB3 = 2.0  # printed for reference: above this CPU's per-core limit, so not a target
MIN_LOOP_OVER_LIMIT = 0.8  # the training loop's env steps/s against the per-core limit, each agent
MAX_EVALUATION_SHARE = 0.08  # of a thesis epoch, at the campaign's test episodes
TEST_EPISODES = 100  # the thesis campaign's test episodes an evaluation (thesis section 5.1)
UPDATE = "modbench learner.update"
BARE = "bare PyTorch update"
FLOOR = "arithmetic floor"


def update_cost(calls: int = 400, chunks: int = 8) -> dict[str, float]:
    """ms per update, timed side by side: modbench's learner (HER sampling + normalization +
    update), the bare eager update of the same networks, and the update's arithmetic floor."""
    learner = _fetch_push_like_learner(buffer_size=100_000)
    gemms = update_gemms(25, 3, ACTION_DIM, learner.config.hidden, learner.config.batch_size)
    return interleaved_ms(
        {UPDATE: learner.update, BARE: BareUpdate(), FLOOR: ArithmeticFloor(gemms)}, calls, chunks
    )


def training_throughput(task_id: str, cycles: int, rounds: int) -> dict[str, float]:
    """Env steps/s of the whole training loop (thesis ratio: 100 steps, 40 updates per cycle):
    modbench ``ddpg_her`` vs SB3 ``sb3_ddpg_her``, alternating rounds of one short epoch each."""
    from modbench.core.budget import Budget
    from modbench.learn.agents import make_agent

    budget = Budget(epochs=1, cycles=cycles, test_episodes=1)
    steps = dict.fromkeys(("ddpg_her", "sb3_ddpg_her"), 0.0)
    seconds = dict.fromkeys(steps, 0.0)
    for round_ in range(rounds):
        for name in list(steps) if round_ % 2 == 0 else list(steps)[::-1]:
            curve = make_agent(name).train(task_id, budget, seed=round_)
            steps[name] += curve[-1].env_steps
            seconds[name] += curve[-1].wall_s - curve[0].wall_s
    return {name: steps[name] / seconds[name] for name in steps}


class PhaseClock:
    """Exclusive wall time per phase of a training run, from wrappers put around the functions that
    make each phase (``wrap``) while the clock is entered: time spent in a phase nested in another
    counts for the inner one alone (physics inside an env step), and everything inside an
    ``opaque`` phase (the evaluation's own steps and actions) counts for that phase."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.first_entered: dict[str, float] = {}  # perf_counter when each phase first began
        self.calls: dict[str, int] = {}
        self._stack: list[tuple[str, bool]] = []
        self._since = 0.0
        self._restore: list[tuple[Any, str, Any]] = []

    def wrap(self, owner: Any, attribute: str, phase: str, opaque: bool = False) -> None:
        original = getattr(owner, attribute)
        self.seconds.setdefault(phase, 0.0)

        def timed(*args: Any, **kwargs: Any) -> Any:
            if self._stack and self._stack[-1][1]:
                return original(*args, **kwargs)
            self._switch()
            self.first_entered.setdefault(phase, self._since)
            self.calls[phase] = self.calls.get(phase, 0) + 1
            self._stack.append((phase, opaque))
            try:
                return original(*args, **kwargs)
            finally:
                self._switch()
                self._stack.pop()

        self._restore.append((owner, attribute, original))
        setattr(owner, attribute, timed)

    def _switch(self) -> None:
        """Credit the time since the last switch to the phase on top of the stack."""
        now = time.perf_counter()
        if self._stack:
            self.seconds[self._stack[-1][0]] += now - self._since
        self._since = now

    def __enter__(self) -> PhaseClock:
        return self

    def __exit__(self, *exc: object) -> None:
        for owner, attribute, original in reversed(self._restore):
            setattr(owner, attribute, original)
        self._restore.clear()


PHASES = {
    "physics": "physics (MuJoCo mj_step)",
    "step": "env step (adapter and simulator Python)",
    "act": "acting (policy forward)",
    "store": "storing (buffer write, normalizer update)",
    "sample": "HER sampling of update batches",
    "update": "update (forward, backward, Adam)",
    "targets": "target update (Polyak)",
    "evaluation": "evaluation (test episodes)",
    "episode": "episode loop (observations, hand-over, bookkeeping)",
    "other": "the rest of the training loop",
}


def epoch_breakdown(
    agent_name: str, task_id: str, cycles: int, test_episodes: int = TEST_EPISODES, **settings: Any
) -> dict[str, Any]:
    """Seconds per phase of ``cycles`` thesis cycles (2 episodes, 40 updates each) and one
    evaluation of ``test_episodes`` test episodes, for ``agent_name`` on ``task_id`` (a MuJoCo task)."""
    import mujoco

    from modbench.core.budget import Budget
    from modbench.learn import training
    from modbench.learn.agents import make_agent
    from modbench.learn.ddpg import DDPGLearner, Policy

    agent = make_agent(agent_name, **settings)
    adapter, horizon = type(make_task(task_id).unwrapped), task_spec(task_id).max_episode_steps
    with PhaseClock() as clock:
        clock.wrap(mujoco, "mj_step", PHASES["physics"])
        clock.wrap(adapter, "step", PHASES["step"])
        clock.wrap(Policy, "act", PHASES["act"])
        clock.wrap(DDPGLearner, "store", PHASES["store"])
        clock.wrap(DDPGLearner, "sample", PHASES["sample"])
        clock.wrap(DDPGLearner, "update_on", PHASES["update"])
        clock.wrap(DDPGLearner, "update_targets", PHASES["targets"])
        clock.wrap(training, "run_episode", PHASES["episode"])
        clock.wrap(training, "evaluate", PHASES["evaluation"], opaque=True)
        start = time.perf_counter()
        curve = agent.train(task_id, Budget(epochs=1, cycles=cycles, test_episodes=test_episodes), seed=0)
        end = time.perf_counter()
    setup = min(clock.first_entered.values()) - start  # environments and networks, once per run
    seconds = dict(clock.seconds)
    seconds[PHASES["other"]] = (end - start) - setup - sum(clock.seconds.values())
    seconds[PHASES["evaluation"]] /= 2  # epoch 0's evaluation and epoch 1's: one per epoch
    return {
        "agent": agent_name, "cycles": cycles, "env_steps": curve[-1].env_steps, "seconds": seconds,
        "learner_updates": clock.calls.get(PHASES["update"], 0), "setup_s": setup,
        "evaluation_steps": test_episodes * horizon,  # Fetch ends no episode before its horizon
    }  # fmt: skip


def peak_memory_mb(task_id: str, buffer_size: int = 1_000_000, cycles: int = 2) -> dict[str, float]:
    """Peak resident memory (MB) of a child process training ``ddpg_her`` with a full-size buffer."""
    import json
    import subprocess
    import sys

    code = (
        "import json, resource, torch; torch.set_num_threads(1)\n"
        "import modbench.tasks, modbench.baselines\n"
        "from modbench.core.budget import Budget\nfrom modbench.learn.agents import make_agent\n"
        f"agent = make_agent('ddpg_her', buffer_size={buffer_size})\n"
        f"agent.train({task_id!r}, Budget(epochs=1, cycles={cycles}, test_episodes=1), seed=0)\n"
        "print(json.dumps({'peak_rss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    result: dict[str, float] = json.loads(out.strip().splitlines()[-1])
    # the buffer's arrays are allocated in full but only touched as episodes arrive
    obs, goal, act, horizon = 25, 3, ACTION_DIM, 50
    episodes = buffer_size // horizon
    result["buffer_allocated_mb"] = (
        4 * episodes * ((horizon + 1) * (obs + goal) + horizon * (goal + act)) / 2**20
    )
    return result


# --- the report of ``modbench perf learner`` ----------------------------------------------------------


def learner_report(task_id: str, calls: int, cycles: int, rounds: int, breakdown_cycles: int) -> bool:
    """Print the update against its floor, a thesis epoch per phase, the training loop against
    SB3 and the memory of a full buffer; True if the update and the loop meet their targets."""
    ms = update_cost(calls=calls)
    ours, bare, floor = ms[UPDATE], ms[BARE], ms[FLOOR]
    gemms = update_gemms(25, 3, ACTION_DIM, (256, 256, 256), 256)
    gflop = gemm_flops(gemms) / 1e9
    print(f"per update (3x256 actor+critic, batch 256, FetchPush shapes; {gflop:.3f} GFLOP in "
          f"{len(gemms)} matrix products):")  # fmt: skip
    print(f"  modbench learner.update (HER sampling + normalization + update)  {ours:7.2f} ms")
    print(f"  bare eager PyTorch update of the same networks and batch          {bare:7.2f} ms")
    print(f"  arithmetic floor: the update's matrix products alone              {floor:7.2f} ms"
          f"  ({gflop / floor * 1e3:.1f} GFLOP/s)")  # fmt: skip
    update_ok = ours / floor <= MAX_UPDATE_OVER_FLOOR
    verdict = "ok" if update_ok else "FAIL"
    print(f"  ratio learner / arithmetic floor = {ours / floor:.2f}  ({verdict}: <= "
          f"{MAX_UPDATE_OVER_FLOOR}); learner / bare eager = {ours / bare:.2f}", flush=True)  # fmt: skip
    breakdown_ok = _print_breakdown(task_id, breakdown_cycles, max(40, calls // 4))
    steps = training_throughput(task_id, cycles=cycles, rounds=rounds)
    loop_ratio = steps["ddpg_her"] / steps["sb3_ddpg_her"]
    print(f"training loop on {task_id} ({cycles} cycles x 100 steps + 40 updates, {rounds} rounds):")
    print(f"  modbench ddpg_her   {steps['ddpg_her']:7.1f} env steps/s")
    print(f"  SB3 DDPG + HER      {steps['sb3_ddpg_her']:7.1f} env steps/s")
    print(f"  ratio modbench / SB3 = {loop_ratio:.2f}  (for reference: {MIN_LOOP_OVER_SB3} is above this "
          "CPU's per-core limit)", flush=True)  # fmt: skip
    memory = peak_memory_mb(task_id)
    print(
        f"memory, ddpg_her with a 1e6-transition buffer: peak RSS {memory['peak_rss_mb']:.0f} MB after "
        f"{2 * 100} episodes; the buffer's arrays hold {memory['buffer_allocated_mb']:.0f} MB when full"
    )
    return update_ok and breakdown_ok


def target_bounds(
    found: dict[str, Any], epoch_s: float, floor_s: float, eager_s: float
) -> tuple[float, float]:
    """What one agent's breakdown ``found`` (``epoch_breakdown``) allows, on this core, of a thesis
    epoch of ``epoch_s`` seconds: the loop / per-core limit of a loop that did nothing but its
    physics and its updates, each at an eager update's ``eager_s`` (the arithmetic floor being
    ``floor_s``), and the least share of the epoch an evaluation of the same episodes takes (its
    steps at the training loop's physics per step, and nothing else)."""
    physics, updates = found["seconds"][PHASES["physics"]], found["learner_updates"]
    eager_best = (physics + updates * floor_s) / (physics + updates * eager_s)
    evaluation_physics = physics / found["env_steps"] * found["evaluation_steps"] / epoch_s
    return eager_best, evaluation_physics


def _print_breakdown(task_id: str, cycles: int, calls: int) -> bool:
    """Seconds per phase of a thesis epoch for ddpg_her and mddpg (measured over ``cycles`` cycles,
    scaled to 50, and one evaluation of ``TEST_EPISODES``), their env steps/s, and the per-core
    limit: the physics alone and every learner update at the arithmetic floor. True if both
    agents' loops reach ``MIN_LOOP_OVER_LIMIT`` of the limit and their evaluations take at most
    ``MAX_EVALUATION_SHARE`` of the epoch.

    Two bounds say whether a target can be met on this core at all: the loop / limit of a loop
    that did nothing but its physics and its updates, each at the cheapest eager update measured
    (modbench's or the bare one); and the evaluation's physics alone (its steps at the training
    loop's physics per step) against the epoch, the least an evaluation of the same episodes costs
    on one core. A shared core's speed drifts from minute to minute, so the floor and the eager
    update are timed again (``calls`` each) just before and just after each agent's breakdown,
    and that agent's limit and bounds use the mean of the two."""
    # mddpg from the shipped Reach module: its push learner gets segments (and updates) from the
    # first hand-overs on, as in the thesis' transfer arms; from scratch it would wait for them
    agents: dict[str, dict[str, Any]] = {"ddpg_her": {}, "mddpg": {"transfer": "hard"}}
    found, floor_s, eager_s, around = {}, {}, {}, {}
    for name, settings in agents.items():
        before = update_cost(calls=calls)
        found[name] = epoch_breakdown(name, task_id, cycles, **settings)
        after = update_cost(calls=calls)
        floor_s[name] = (before[FLOOR] + after[FLOOR]) / 2e3
        eager_s[name] = min(before[UPDATE] + after[UPDATE], before[BARE] + after[BARE]) / 2e3
        around[name] = f"{before[FLOOR]:.2f} and {after[FLOOR]:.2f} ms"
    evaluation = PHASES["evaluation"]
    per_epoch = {
        name: {phase: s * (1 if phase == evaluation else 50 / cycles) for phase, s in r["seconds"].items()}
        for name, r in found.items()
    }
    epoch_s = {name: sum(phases.values()) for name, phases in per_epoch.items()}
    print(f"a thesis epoch on {task_id} (50 cycles x 2 episodes x 40 updates, then {TEST_EPISODES} test "
          f"episodes), seconds per phase (measured over {cycles} cycles, scaled):")  # fmt: skip
    print(f"  {'phase':56s}" + "".join(f"{name:>16s}" for name in agents))
    for phase in PHASES.values():
        shares = {n: 100 * per_epoch[n][phase] / epoch_s[n] for n in agents}
        cells = [f"{per_epoch[n][phase]:9.2f} s {shares[n]:3.0f}%" for n in agents]
        print(f"  {phase:56s}" + "".join(f"{c:>16s}" for c in cells))
    print(f"  {'total':56s}" + "".join(f"{epoch_s[n]:9.2f} s     " for n in agents))
    print("  the arithmetic floor just before and after each breakdown: "
          + "; ".join(f"{around[n]} ({n})" for n in agents))  # fmt: skip
    training = {n: sum(r["seconds"].values()) - r["seconds"][evaluation] for n, r in found.items()}
    loop = {n: r["env_steps"] / training[n] for n, r in found.items()}
    limit = {n: r["env_steps"] / (r["seconds"][PHASES["physics"]] + r["learner_updates"] * floor_s[n])
             for n, r in found.items()}  # fmt: skip
    share = {n: per_epoch[n][evaluation] / epoch_s[n] for n in agents}
    updates = {n: r["learner_updates"] / r["env_steps"] for n, r in found.items()}
    bounds = {n: target_bounds(r, epoch_s[n], floor_s[n], eager_s[n]) for n, r in found.items()}
    eager_best = {n: b[0] for n, b in bounds.items()}
    evaluation_physics = {n: b[1] for n, b in bounds.items()}
    for label, rate in (
        ("env steps/s of the training loop (no evaluation)", loop),
        ("learner updates per env step", updates),
        ("per-core limit (physics alone, updates at the floor)", limit),
        ("ratio training loop / per-core limit", {n: loop[n] / limit[n] for n in agents}),
        ("  bound: physics and eager updates, nothing else", eager_best),
        (f"evaluation ({TEST_EPISODES} test episodes) / thesis epoch", share),
        ("  bound: the evaluation's physics alone / thesis epoch", evaluation_physics),
    ):
        print(f"  {label:56s}" + "".join(f"{rate[n]:11.2f}     " for n in agents), flush=True)
    loop_ok = all(loop[n] / limit[n] >= MIN_LOOP_OVER_LIMIT for n in agents)
    evaluation_ok = all(share[n] <= MAX_EVALUATION_SHARE for n in agents)
    print(f"  loop / limit: {'ok' if loop_ok else 'FAIL'} (>= {MIN_LOOP_OVER_LIMIT} for each agent); "
          f"evaluation share: {'ok' if evaluation_ok else 'FAIL'} "
          f"(<= {MAX_EVALUATION_SHARE:.0%})")  # fmt: skip
    out_of_reach = [
        *(f"loop / limit for {n} (bound {eager_best[n]:.2f})"
          for n in agents if eager_best[n] < MIN_LOOP_OVER_LIMIT),
        *(f"evaluation share for {n} (bound {evaluation_physics[n]:.0%})"
          for n in agents if evaluation_physics[n] > MAX_EVALUATION_SHARE),
    ]  # fmt: skip
    if out_of_reach:
        print("  out of reach on this core, whatever the loop's own overhead: " + "; ".join(out_of_reach))
    return loop_ok and evaluation_ok
