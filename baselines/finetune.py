"""``finetune``: the non-modular fine-tuning ablation (is it modularity, or only transfer, that helps?).

A monolithic DDPG+HER network (actor, critic, normalizers: the whole of ``ddpg_her``'s learner) is
trained on one source task, then copied whole into the target's learner, which trains on the
target at the matrix budget. The source network is pre-trained here, by this agent, for the
stated budget (``pretrain_epochs`` x ``pretrain_cycles``, see ``modbench.baselines.pretraining``);
no stored network is read, so the source budget is always known and recorded in ``run_info``.

Both networks observe the canonical 25-dim input, so the copy is exact where the features agree
(Push <-> Pick-and-Place: the same 25 features) and still defined from Reach (its missing object
features are zero, the weights reading them untrained).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from modbench.baselines import pretraining
from modbench.core.budget import EvalPoint
from modbench.core.errors import ModbenchError
from modbench.learn.agents import TargetRun
from modbench.learn.base import LearnerAgent
from modbench.learn.ddpg import learner_tensors, load_learner_tensors


@dataclass(frozen=True)
class FinetuneSettings(pretraining.PretrainingSettings):
    def check(self, agent: str) -> None:
        super().check(agent)
        if len(self.pretraining.sources) != 1:
            raise ModbenchError(
                f"{agent}: copies one source network; name one source task, got "
                f"{list(self.pretraining.sources)}"
            )


class FinetuneAgent(LearnerAgent):
    """One network pre-trained on a source task, then fine-tuned on the target."""

    name, Settings = "finetune", FinetuneSettings
    own: FinetuneSettings

    def fit(self, run: TargetRun) -> list[EvalPoint]:
        started = time.perf_counter()
        budget, seed = run.budget, run.seed
        (source,) = pretraining.open_sources(self.own.pretraining, run.task_id, seed)
        try:
            cycles = self.own.pretraining.cycles_per_source("finetune", budget)
            learner = pretraining.canonical_learner(
                source.spec, source.reward_fn, self.config, seed * 1000 + 100, self.device,
                transitions=cycles * budget.episodes_per_cycle * source.spec.max_episode_steps,
            )  # fmt: skip
            controller = pretraining.CanonicalController(learner, source.spec)
            rng = pretraining.explore_rng(seed)
            updates = sum(
                pretraining.train_cycle(source, learner, controller, rng, budget, run.batch_size)
                for _ in range(cycles)
            )
            success = {source.id: source.success(controller, budget.test_episodes)}
            tensors = learner_tensors(learner)
            self.info = {
                "pretraining": pretraining.record(
                    self.own.pretraining, budget, [source], updates, started, success
                ),
                "copied": "actor, critic and normalizers of the source network",
            }
        finally:
            source.close()
        target = pretraining.canonical_learner(run.task, run.reward, self.config, seed, self.device)
        load_learner_tensors(target, tensors)
        return pretraining.train_target(target, run)
