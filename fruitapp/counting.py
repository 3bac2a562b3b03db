"""Counting: a tree's cached tracks and landmarks plus the thresholds -> its count and what it shows.

The cheap step after the stages, run on every count and every threshold change (never cached):
tracks that reach the age threshold are counted (paper: "counting by track age"), then the count
correction (correct.py) gives each counted landmark a reason; the kept ones are the corrected count.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import CorrectConfig
from .correct import correct as apply_correction
from .types import Correction, Landmarks, SequenceTracks, TreeResult


@dataclass(frozen=True)
class TreeView:
    """One tree at the current thresholds: its count, what the correction decided, the age used."""

    result: TreeResult
    correction: Correction | None
    """The counted tracks' landmarks with their reasons; None for a pipeline without landmarks."""
    min_age: int
    """The track-age threshold in use (auto resolved)."""


Counter = Callable[[str, Mapping[str, Any], CorrectConfig, "int | None"], TreeView]
"""(tree, its stage outputs, thresholds, ground truth) -> its TreeView."""


def correct_counted(tracks: SequenceTracks, landmarks: Landmarks, correct: CorrectConfig) -> tuple[int, Correction]:
    """The age threshold in use, and the correction of the tracks that reach it."""
    min_age = correct.min_age(tracks)
    counted = tracks.counted(min_age)
    row_of = {int(t): i for i, t in enumerate(landmarks.track_ids)}
    subset = landmarks[np.array([row_of[t.track_id] for t in counted], dtype=np.int64)]
    return min_age, apply_correction(subset, correct)


def count_tree(tree: str, outputs: Mapping[str, Any], correct: CorrectConfig, ground_truth: int | None) -> TreeView:
    """Count by track age, then correct with the landmarks (uncorrected when SfM failed)."""
    min_age, correction = correct_counted(outputs["tracks"], outputs["landmarks"], correct)
    counted = len(correction)
    sfm = outputs["sfm"]
    notes = [sfm.message] if sfm.message else []
    if sfm.mode == "failed":
        result = TreeResult(tree, counted, counted, ground_truth, sfm_mode="failed",
                            note="; ".join(notes + ["not corrected: no 3D model"]))
        return TreeView(result, correction, min_age)
    unlocalized = int((~correction.landmarks.localized).sum())
    if unlocalized:
        notes.append(f"{unlocalized} counted fruit could not be placed in 3D (kept)")
    result = TreeResult(tree, counted, int(correction.kept.sum()), ground_truth,
                        rejected=correction.rejected_counts(), sfm_mode=sfm.mode, note="; ".join(notes))
    return TreeView(result, correction, min_age)
