"""How good a count, a detection or a track is: the per-tree error and the paper's L1, mean and std
(counts), blob precision/recall/F1 (counts.DetectionMetrics), MOTChallenge export and metrics (mot),
and the tables every output formats them into (tables: counts.csv, the paper's table).

Modules: counts, mot, tables.
"""
