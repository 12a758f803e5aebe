"""The one DDPG+HER learner every agent trains with, faithful to OpenAI baselines HER.

What acts (``Policy``: observation/goal normalizers and the actor; what a module repository
stores and transfers) is separate from what learns (``DDPGLearner``: critic, target networks,
optimizers and the HER replay buffer). How a learner starts from stored modules (M-DDPG's
transfer) is not the learner's business: ``modbench.mddpg.transfer``.

Baselines details kept: observations and goals clipped to +-clip_obs, then normalized with
running statistics updated from HER-relabelled samples of each stored batch of episodes;
Xavier-uniform initialization with zero biases (TensorFlow's dense default); actor
``max_u * tanh``; critic input ``[o, g, u / max_u]``; target ``r + gamma Q'(o', g, pi'(o', g))``
clipped to ``[-1/(1-gamma), 0]``; actor loss ``-Q(o, g, pi) + action_l2 * mean((pi/max_u)^2)``
with the actor's gradient taken against the critic before its update; Adam; target networks
moved by Polyak averaging once per cycle; exploration ``pi + noise_eps * N(0, 1)``, clipped,
replaced by a uniform random action with probability random_eps.
"""

from __future__ import annotations

import copy
import itertools
from dataclasses import dataclass, fields

import numpy as np
import torch
from torch import nn

from modbench.core.errors import ModbenchError
from modbench.core.validate import check_dataclass
from modbench.learn.normalizer import Normalizer
from modbench.learn.replay import Batch, HERBuffer, RewardFn, Segment


@dataclass(frozen=True)
class DDPGConfig:
    """Hyper-parameters; defaults are OpenAI baselines HER's (``baselines/her/experiment/config.py``)."""

    hidden: tuple[int, ...] = (256, 256, 256)  # hidden layer sizes of actor and critic
    lr_actor: float = 1e-3  # Adam learning rates
    lr_critic: float = 1e-3
    polyak: float = 0.95  # target <- polyak * target + (1 - polyak) * main, after each cycle
    action_l2: float = 1.0  # weight of the actor's penalty on the squared (max_u-scaled) action
    clip_obs: float = 200.0  # observations and goals are clipped to +-clip_obs before normalizing
    norm_eps: float = 0.01  # the normalizer's smallest standard deviation
    norm_clip: float = 5.0  # normalized inputs are clipped to +-norm_clip
    batch_size: int = 256  # samples per update (times the budget's workers_equivalent)
    buffer_size: int = 1_000_000  # replay capacity, in transitions
    replay_k: int = 4  # HER: relabelled goals per real one (future strategy, p = 1 - 1/(1+k))
    random_eps: float = 0.3  # exploration: chance of a uniformly random action ...
    noise_eps: float = 0.2  # ... else Gaussian noise of this std (times max_u) on the policy's action
    max_u: float = 1.0  # the action bound
    gamma: float | None = None  # None: 1 - 1/T for episode length T

    def __post_init__(self) -> None:
        check_dataclass(self, "ddpg config")
        if self.gamma is not None and not 0.0 < self.gamma < 1.0:  # the return bound is 1 / (1 - gamma)
            raise ModbenchError(f"ddpg config: gamma must lie in (0, 1), got {self.gamma}")
        for name in ("max_u", "norm_eps"):  # an action bound of 0 never moves; std 0 divides by zero
            if getattr(self, name) <= 0:
                raise ModbenchError(f"ddpg config: {name} must be > 0, got {getattr(self, name)}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "hidden":
                if not value or any(h <= 0 for h in value):
                    raise ModbenchError(f"ddpg config: hidden must be positive layer sizes, got {value}")
            elif value is not None and value < 0:
                raise ModbenchError(f"ddpg config: {f.name} must be >= 0, got {value}")
        _check_hidden(self.hidden)
        if self.batch_size < 1 or self.buffer_size < 1:
            raise ModbenchError("ddpg config: batch_size and buffer_size must be >= 1")
        if not 0.0 <= self.polyak <= 1.0 or not 0.0 <= self.random_eps <= 1.0:
            raise ModbenchError("ddpg config: polyak and random_eps must lie in [0, 1]")


#: The widest hidden layer, the most hidden layers and the most parameters between the hidden
#: layers of one network that a config may ask for: beyond them a network (times four: actor,
#: critic and their targets, and Adam's moments besides) would not fit a machine's memory, or would
#: train for ever; the thesis' networks are 3 x 256.
MAX_LAYER_WIDTH = 8192
MAX_HIDDEN_LAYERS = 64
MAX_HIDDEN_PARAMETERS = 100_000_000


def _check_hidden(hidden: tuple[int, ...]) -> None:
    wide = [h for h in hidden if h > MAX_LAYER_WIDTH]
    if wide:
        raise ModbenchError(
            f"ddpg config: hidden: a layer of {wide[0]} units is wider than {MAX_LAYER_WIDTH} (its weights "
            "would not fit this machine's memory); use narrower layers"
        )
    if len(hidden) > MAX_HIDDEN_LAYERS:
        raise ModbenchError(f"ddpg config: hidden: {len(hidden)} layers, more than {MAX_HIDDEN_LAYERS}")
    parameters = sum(a * b + b for a, b in itertools.pairwise(hidden))
    if parameters > MAX_HIDDEN_PARAMETERS:
        raise ModbenchError(
            f"ddpg config: hidden: {list(hidden)} has {parameters:,} parameters between its layers, "
            f"more than {MAX_HIDDEN_PARAMETERS:,} (each of actor, critic and their targets would need "
            f"{4 * parameters / 2**30:,.1f} GiB); use fewer or narrower layers"
        )


def mlp(sizes: list[int], out_activation: nn.Module | None = None) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        linear = nn.Linear(sizes[i], sizes[i + 1])
        nn.init.xavier_uniform_(linear.weight)
        nn.init.zeros_(linear.bias)
        layers.append(linear)
        if i < len(sizes) - 2:
            layers.append(nn.ReLU(inplace=True))  # on the layer's own output: the same values, no copy
    if out_activation is not None:
        layers.append(out_activation)
    return nn.Sequential(*layers)


class Policy:
    """What acts: normalizers and the deterministic actor ``pi(o, g)`` (what transfers)."""

    def __init__(self, obs_dim: int, goal_dim: int, action_dim: int, config: DDPGConfig, device: str) -> None:
        self.obs_dim, self.goal_dim, self.action_dim = obs_dim, goal_dim, action_dim
        self.config = config
        self.device = torch.device(device)
        self.obs_norm = Normalizer(obs_dim, config.norm_eps, config.norm_clip)
        self.goal_norm = Normalizer(goal_dim, config.norm_eps, config.norm_clip)
        actor = mlp([obs_dim + goal_dim, *config.hidden, action_dim], nn.Tanh())
        self.actor: nn.Module = actor.to(self.device)

    def inputs(self, obs: np.ndarray, goals: np.ndarray) -> torch.Tensor:
        """Clipped, normalized ``[o, g]`` as a float32 tensor: ``(n, obs_dim), (n, goal_dim) -> (n, d)``."""
        clip = self.config.clip_obs
        o = self.obs_norm.normalize(np.clip(obs, -clip, clip))
        g = self.goal_norm.normalize(np.clip(goals, -clip, clip))
        return torch.from_numpy(np.concatenate([o, g], axis=-1)).to(self.device)

    @torch.no_grad()
    def act(self, obs: np.ndarray, goal: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Action for one observation; with ``rng``, the exploration noise of baselines HER."""
        u = self.config.max_u * self.actor(self.inputs(obs[None], goal[None]))[0].cpu().numpy()
        if rng is not None:
            max_u = self.config.max_u
            u = np.clip(u + self.config.noise_eps * max_u * rng.standard_normal(u.shape), -max_u, max_u)
            if rng.random() < self.config.random_eps:
                u = rng.uniform(-max_u, max_u, u.shape)
        return u.astype(np.float32)


class DDPGLearner:
    """What learns: critic, targets, optimizers and replay for one policy (a task or a module).

    ``reward_fn(achieved, desired)`` is the batched reward of the goals the policy pursues;
    ``max_length`` the longest episode or segment it will be given.
    """

    def __init__(
        self,
        obs_dim: int,
        goal_dim: int,
        action_dim: int,
        max_length: int,
        reward_fn: RewardFn,
        config: DDPGConfig,
        seed: int,
        device: str = "cpu",
    ) -> None:
        if device.startswith("cuda") and not torch.cuda.is_available():
            raise ModbenchError(
                f"device {device!r} was asked for but CUDA is not available; use --device cpu"
            )
        self.config = config
        self.gamma = config.gamma if config.gamma is not None else 1.0 - 1.0 / max_length
        self.clip_return = 1.0 / (1.0 - self.gamma)
        self.rng = np.random.default_rng(seed)
        torch.manual_seed(seed)
        self.policy = Policy(obs_dim, goal_dim, action_dim, config, device)
        self.device = self.policy.device
        self.use_networks(self.policy.actor, mlp([obs_dim + goal_dim + action_dim, *config.hidden, 1]))
        self.buffer = HERBuffer(
            obs_dim, goal_dim, action_dim, max_length, config.buffer_size, reward_fn, config.replay_k
        )

    def store(self, segments: list[Segment]) -> None:
        """Store a batch of episodes/segments, then update the normalizers from HER samples of them."""
        if not segments:
            return
        for segment in segments:
            self.buffer.store(segment)
        # baselines: normalizer statistics from as many HER-relabelled samples as the batch has steps
        sample = self.buffer.sample(sum(len(s) for s in segments), self.rng, recent=len(segments))
        clip = self.config.clip_obs
        self.policy.obs_norm.update(np.clip(sample.obs, -clip, clip))
        self.policy.goal_norm.update(np.clip(sample.goals, -clip, clip))
        self.policy.obs_norm.recompute()
        self.policy.goal_norm.recompute()

    def sample(self, batch_size: int | None = None) -> Batch:
        return self.buffer.sample(batch_size or self.config.batch_size, self.rng)

    def update(self, batch_size: int | None = None) -> tuple[float, float]:
        """One gradient step of actor and critic on a fresh HER batch; returns (critic, actor) loss."""
        return self.update_on(self.sample(batch_size))

    def losses(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """(critic loss, actor loss) on ``batch`` at the current parameters, graphs attached."""
        max_u = self.config.max_u
        x = self.policy.inputs(batch.obs, batch.goals)
        x_next = self.policy.inputs(batch.next_obs, batch.goals)
        u = torch.from_numpy(batch.actions / max_u).to(self.device)
        r = torch.from_numpy(batch.rewards).to(self.device).unsqueeze(1)
        with torch.no_grad():
            next_u = self.target_actor(x_next)
            q_next = self.target_critic(torch.cat([x_next, next_u], dim=1))
            target = torch.clamp(r + self.gamma * q_next, -self.clip_return, 0.0)
        critic_loss = (self.critic(torch.cat([x, u], dim=1)) - target).pow(2).mean()
        pi = self.policy.actor(x)
        actor_loss = -self.critic(torch.cat([x, pi], dim=1)).mean() + self.config.action_l2 * pi.pow(2).mean()
        return critic_loss, actor_loss

    def update_on(self, batch: Batch) -> tuple[float, float]:
        critic_loss, actor_loss = self.losses(batch)
        # both gradients against the critic as it was before this step, as baselines computes them
        actor_params = list(self.policy.actor.parameters())
        actor_grads = torch.autograd.grad(actor_loss, actor_params)
        self.critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        for p, grad in zip(actor_params, actor_grads, strict=True):
            p.grad = grad
        self.critic_optimizer.step()
        self.actor_optimizer.step()
        return float(critic_loss.detach()), float(actor_loss.detach())

    def use_networks(self, actor: nn.Module, critic: nn.Module) -> None:
        """Install actor and critic (the constructor's, or task-conditioned ones), with their target
        copies and fresh optimizers."""
        self.policy.actor = actor.to(self.device)
        self.critic: nn.Module = critic.to(self.device)
        self.target_actor: nn.Module = copy.deepcopy(self.policy.actor)
        self.target_critic: nn.Module = copy.deepcopy(self.critic)
        for p in (*self.target_actor.parameters(), *self.target_critic.parameters()):
            p.requires_grad_(False)
        # fused Adam: the same update rule in one kernel per step (about 10% faster here)
        self.actor_optimizer = torch.optim.Adam(
            self.policy.actor.parameters(), lr=self.config.lr_actor, fused=True
        )
        self.critic_optimizer = torch.optim.Adam(
            self.critic.parameters(), lr=self.config.lr_critic, fused=True
        )

    @torch.no_grad()
    def update_targets(self) -> None:
        """Polyak averaging: ``target <- polyak * target + (1 - polyak) * main``."""
        polyak = self.config.polyak
        for net, target in ((self.policy.actor, self.target_actor), (self.critic, self.target_critic)):
            targets: list[torch.Tensor] = list(target.parameters())
            sources: list[torch.Tensor] = list(net.parameters())
            torch._foreach_mul_(targets, polyak)  # the same elementwise arithmetic, one call per net
            torch._foreach_add_(targets, sources, alpha=1.0 - polyak)


# --- a learner's weights as arrays (what checkpoints and the module repository store) -----------


def learner_tensors(learner: DDPGLearner) -> dict[str, np.ndarray]:
    """Actor, critic and normalizer statistics as named numpy arrays."""
    out = {f"actor.{k}": v.detach().cpu().numpy() for k, v in learner.policy.actor.state_dict().items()}
    out.update({f"critic.{k}": v.detach().cpu().numpy() for k, v in learner.critic.state_dict().items()})
    for name, norm in (("obs_norm", learner.policy.obs_norm), ("goal_norm", learner.policy.goal_norm)):
        out.update({f"{name}.{k}": v for k, v in norm.state().items()})
    return out


def load_learner_tensors(
    learner: DDPGLearner, tensors: dict[str, np.ndarray], partial: bool = False
) -> list[str]:
    """Initialize actor, critic (and their targets) and normalizers from ``tensors`` (a checkpoint's,
    or a stored module's: M-DDPG's hard copy, ``modbench.mddpg.transfer``).

    With ``partial``, parameters whose shapes differ are left as initialized and their names
    returned; without it any mismatch raises ``ModbenchError``.
    """
    skipped = []
    for prefix, net in (("actor", learner.policy.actor), ("critic", learner.critic)):
        state = net.state_dict()
        for key, current in state.items():
            source = tensors.get(f"{prefix}.{key}")
            if source is None or tuple(source.shape) != tuple(current.shape):
                if not partial:
                    got = None if source is None else tuple(source.shape)
                    raise ModbenchError(
                        f"cannot copy {prefix}.{key}: shape {got} into {tuple(current.shape)}"
                    )
                skipped.append(f"{prefix}.{key}")
                continue
            state[key] = torch.from_numpy(np.array(source)).to(current.dtype)
        net.load_state_dict(state)
    for name, norm in (("obs_norm", learner.policy.obs_norm), ("goal_norm", learner.policy.goal_norm)):
        state = {k: tensors[f"{name}.{k}"] for k in ("sum", "sumsq", "count") if f"{name}.{k}" in tensors}
        if len(state) == 3 and state["sum"].shape == (norm.size,):
            norm.load_state(state)
        elif not partial:
            raise ModbenchError(f"cannot copy {name}: statistics missing or of another size")
        else:
            skipped.append(name)
    learner.target_actor.load_state_dict(learner.policy.actor.state_dict())
    learner.target_critic.load_state_dict(learner.critic.state_dict())
    return skipped
