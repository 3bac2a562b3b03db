"""From tracks and landmarks to fruit counts: the tracks of one fruit joined (fruits), the correction
by size, depth and duplicates (correct), one tree's count and its tracks' fates (counting), a row's
fruit to its trees (rows), size in mm and yield in kg (harvest), and the rules fitted to ground
truth (fit).

Modules: fruits, correct, counting, rows, harvest, fit.
"""

from __future__ import annotations

from ..core.face import public_face

__all__, __getattr__ = public_face(__name__, {
    "correct": ("correct",),
    "counting": ("Counter", "DetectionSummary", "TreeView", "count_tree", "fruit_tracks", "track_fates",
        "with_warnings"),
    "fit": ("fit_rules",),
    "harvest": ("SOURCE_CALIPER", "SOURCE_CALIPER_TREE", "UNCERTAINTY", "focal_px", "harvest", "sphere_grams", "with_harvest"),
    "rows": ("RowSections", "gap_warnings", "split_row"),
})
