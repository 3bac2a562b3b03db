"""How good a count, a detection or a track is, one module per measure (as TrackEval has one class
per metric): counts (the per-tree error, the paper's L1, mean and std, summary.json), fruits (a count
judged fruit by fruit against a renderer's truth), detection (blob precision / recall / F1, pixel
IoU), mot (MOTChallenge files and tracking metrics), yields (the block's yield and calibres); and
tables, the files they are written to (counts.csv, the paper's table).

Modules: counts, fruits, detection, mot, yields, tables.
"""

from __future__ import annotations

from ..core.face import public_face

__all__, __getattr__ = public_face(__name__, {
    "counts": ("count_metrics", "error_pct", "summarize"),
    "detection": ("DetectionMetrics", "detection_matches", "match_detections", "matched_detections"),
    "fruits": ("FruitErrors", "SEEN_CLASSES", "fruit_errors", "match_observations", "peak_visibility"),
    "mot": ("mot_text", "read_mot", "tracking_metrics", "tracks_to_rows", "write_mot"),
    "tables": ("REJECTION_COLUMNS", "counts_csv_text", "paper_table_markdown", "read_counts", "row_totals",
        "summary_text"),
    "yields": ("block_yield",),
})
