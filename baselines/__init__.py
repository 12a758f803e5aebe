"""Baseline agents, installed as ``modbench.baselines``.

Planned (see the issues): ``ddpg_her`` (DDPG+HER from scratch, the thesis' baseline),
``sb3_ddpg_her`` (Stable-Baselines3 reference), multi-task, MAML-style and fine-tuning baselines.
No agent is implemented yet.
"""
