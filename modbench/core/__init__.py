"""The vocabulary every other part speaks: errors and validation, canonical features, task and
module specifications, the goal-conditioned task interface, module views and their composer,
the task registry, decompositions, the adapter checks and run provenance. Imports nothing above it."""
