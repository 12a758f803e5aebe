"""Developer measurements, not needed to run a benchmark: throughput (``perf``) and fidelity to
the reference implementation (``fidelity``), reached through ``modbench perf`` and ``modbench fidelity``."""
