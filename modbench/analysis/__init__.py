"""Analysis of a results folder: its arrays, the metrics, intervals, thesis claims, the trivial
floor and the regression gate."""
