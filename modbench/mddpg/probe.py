"""The similarity probe (README "Modules, the repository and transfer": ``--probe N``): the zero-shot
success of a stored module's actor on a module of a task, measured by running episodes of the task.
It builds an environment; ``modbench.mddpg.similarity`` folds its result into a score
(``probed_ranking``) and builds none.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from modbench.core.checks import seeking_action
from modbench.core.episodes import module_successes, run_episode
from modbench.core.features import ACTION_DIM
from modbench.core.modules import Composer
from modbench.core.registry import make_task, task_spec
from modbench.learn.ddpg import DDPGConfig, DDPGLearner, Policy, load_learner_tensors
from modbench.mddpg.repository import StoredModule


class ProbeController:
    """Acts in a probe episode: modules before the probed one (``index``) seek their sub-goals by
    script, the probed one acts with ``policy`` (deterministically), later ones stay still."""

    def __init__(self, composer: Composer, index: int, policy: Policy) -> None:
        self.composer, self.index, self.policy = composer, index, policy
        self.view = composer.views[index]

    def act(self, obs: dict[str, Any], active: int, rng: Any) -> Any:
        if active < self.index:
            return seeking_action(self.composer, obs, np.zeros(ACTION_DIM))
        if active > self.index:
            return np.zeros(ACTION_DIM, dtype=np.float32)
        step = self.view.observe(obs["observation"], obs["desired_goal"])
        return self.policy.act(step.observation, step.desired_goal)


def probe_success(
    task_id: str, module_name: str, stored: StoredModule, episodes: int, seed: int = 0, partial: bool = False
) -> float:
    """Zero-shot success of a stored module's actor on one module of a task, over ``episodes`` episodes.

    Modules before the probed one are driven by the sub-goal-seeking script of ``check_task``
    (so that the probed module gets control in its usual states); later modules stay still. With
    ``partial`` the parameters whose shapes fit are copied and the others stay as initialized:
    what ``force`` would start the module from.
    """
    spec = task_spec(task_id)
    composer = Composer(spec)
    index = spec.module_names.index(module_name)
    view = composer.views[index]
    config = DDPGConfig(hidden=stored.descriptor.hidden)
    learner = DDPGLearner(
        view.obs_dim, view.goal_dim, ACTION_DIM, spec.max_episode_steps, view.compute_reward, config, seed
    )
    load_learner_tensors(learner, stored.tensors, partial=partial)
    controller = ProbeController(composer, index, learner.policy)
    env = make_task(task_id)
    env.reset(seed=seed)
    try:
        results = [run_episode(env, composer, controller, None) for _ in range(episodes)]
    finally:
        env.close()
    return float(np.mean([module_successes(e, spec.module_names)[module_name] for e in results]))
