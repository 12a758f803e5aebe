"""Experiments: scenarios and profiles as data, matrices, the runner and the results store."""
