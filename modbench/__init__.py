"""modbench: a benchmark suite for modular transfer reinforcement learning on robot arms."""

__version__ = "0.1.0"
