"""Learning: the agent protocol and budget, normalizers, HER replay, the DDPG+HER learner, the
shared training loop, checkpoints and the kept policy of a run. Imports only ``modbench.core``."""
