"""Baseline agents, installed as ``modbench.baselines``; importing it registers them.

- ``ddpg_her``: monolithic DDPG+HER from scratch (the thesis' baseline);
- ``sb3_ddpg_her``: Stable-Baselines3 DDPG + HerReplayBuffer, the independent reference;
- ``finetune``: a monolithic network pre-trained on one source task, copied whole into the target;
- ``reptile``, ``maml_fo``: Reptile / first-order MAML initializations over the source tasks;
- ``mtl_onehot``, ``mtl_multihead``: multi-task DDPG+HER on the sources (a task one-hot input, or a
  shared trunk with one head per task), then trained on the target.

The transfer baselines pre-train on sources for a stated budget (``modbench.baselines.pretraining``).
"""

from modbench.baselines.ddpg_her import DDPGHerAgent
from modbench.baselines.finetune import FinetuneAgent
from modbench.baselines.meta import FOMAMLAgent, ReptileAgent
from modbench.baselines.mtl import MultiHeadAgent, OneHotAgent
from modbench.baselines.sb3_ddpg_her import SB3DDPGHerAgent
from modbench.learn.agents import register_agent

register_agent("ddpg_her", DDPGHerAgent)
register_agent("sb3_ddpg_her", SB3DDPGHerAgent)
register_agent("finetune", FinetuneAgent)
register_agent("reptile", ReptileAgent)
register_agent("maml_fo", FOMAMLAgent)
register_agent("mtl_onehot", OneHotAgent)
register_agent("mtl_multihead", MultiHeadAgent)
