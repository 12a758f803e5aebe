"""Baseline agents, installed as ``modbench.baselines``; importing it registers them.

- ``ddpg_her``: monolithic DDPG+HER from scratch (the thesis' baseline);
- ``sb3_ddpg_her``: Stable-Baselines3 DDPG + HerReplayBuffer, the independent reference.

Planned (see the issues): multi-task,
MAML-style and fine-tuning baselines.
"""

from modbench.agents import register_agent
from modbench.baselines.ddpg_her import DDPGHerAgent
from modbench.baselines.sb3_ddpg_her import SB3DDPGHerAgent

register_agent("ddpg_her", DDPGHerAgent)
register_agent("sb3_ddpg_her", SB3DDPGHerAgent)
