"""How good a count, a detection or a track is, one module per measure (as TrackEval has one class
per metric): counts (the per-tree error, the paper's L1, mean and std, summary.json), fruits (a count
judged fruit by fruit against a renderer's truth), detection (blob precision / recall / F1, pixel
IoU), mot (MOTChallenge files and tracking metrics), yields (the block's yield and calibres); and
tables, the files they are written to (counts.csv, the paper's table).

Modules: counts, fruits, detection, mot, yields, tables.
"""
