"""Counting: a tree's cached tracks and landmarks plus the thresholds -> its count and what it shows.

The cheap step after the stages, run on every count and every threshold change (never cached):
tracks that reach the age threshold are counted (paper: "counting by track age"), then the count
correction (correct.py) gives each counted landmark a reason; the kept ones are the corrected count.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from statistics import median
from typing import Any

import numpy as np

from ..core.config import CorrectConfig
from ..core.types import (
    Correction,
    Fate,
    FruitTracks,
    Landmarks,
    Reason,
    SequenceDetections,
    SequenceTracks,
    TrackFate,
    TreeResult,
)
from .correct import correct as apply_correction
from .fruits import associate, fruit_landmarks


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


def fruit_tracks(outputs: Mapping[str, Any]) -> FruitTracks:
    """The tracks a tree's count counts, with their landmarks: the fruit stage's (the landmark-aided
    tracks, run/stages.py), else the 2D tracks and theirs."""
    if "fruit" in outputs:
        return outputs["fruit"]
    return FruitTracks(outputs["tracks"], outputs["landmarks"])


def correct_counted(tracks: SequenceTracks, landmarks: Landmarks, correct: CorrectConfig,
                    fruit: FruitTracks | None = None) -> tuple[int, Correction]:
    """The age threshold in use, and the correction of what reaches it: the fruit whose tracks together
    were seen that long, each track of such a fruit in the correction (the ones merged into the
    fruit's track as MERGED); with ``merge_tracks`` off, the tracks that reach it (the paper's).
    ``fruit``: the landmark-aided pass's tracks these are (``fruits.associate``)."""
    min_age = correct.min_age(tracks)
    row_of = {int(t): i for i, t in enumerate(landmarks.track_ids)}
    if not correct.merge_tracks:
        subset = landmarks[np.array([row_of[t.track_id] for t in tracks.counted(min_age)], dtype=np.int64)]
        return min_age, apply_correction(subset, correct)
    per_track = landmarks[np.array([row_of[t.track_id] for t in tracks.tracks], dtype=np.int64)]
    groups = associate(tracks, per_track, correct, source=landmarks, fruit=fruit)
    rows = np.flatnonzero(groups.ages >= min_age)
    ids = per_track.track_ids[rows]
    merged_into = np.where(groups.fruit_of[rows] == ids, -1, groups.fruit_of[rows])
    return min_age, apply_correction(fruit_landmarks(per_track, groups, rows), correct, merged_into)


def count_tree(tree: str, outputs: Mapping[str, Any], correct: CorrectConfig, ground_truth: int | None) -> TreeView:
    """Count by track age, then correct with the landmarks (uncorrected when SfM failed)."""
    fruit = fruit_tracks(outputs)
    min_age, correction = correct_counted(fruit.tracks, fruit.landmarks, correct, fruit)
    counted = int(correction.fruit.sum())
    sfm = outputs["sfm"]
    notes = [sfm.message] if sfm.message else []
    if sfm.mode == "failed":
        result = TreeResult(tree, counted, counted, ground_truth, sfm_mode="failed",
                            note="; ".join(notes + ["not corrected: no 3D model"]), min_age=min_age)
        return TreeView(result, correction, min_age)
    unlocalized = int((~correction.landmarks.localized & correction.fruit).sum())
    if unlocalized:
        notes.append(f"{unlocalized} counted fruit could not be placed in 3D (kept)")
    result = TreeResult(tree, counted, int(correction.kept.sum()), ground_truth,
                        rejected=correction.rejected_counts(), sfm_mode=sfm.mode, note="; ".join(notes),
                        min_age=min_age)
    return TreeView(result, correction, min_age)


@dataclass(frozen=True)
class DetectionSummary:
    """What the segmentation found in one tree, in brief (``stages.detection_summary`` reads it)."""

    frames: int
    blobs_per_frame: float
    inference_scale: float

    @classmethod
    def of(cls, detections: SequenceDetections) -> DetectionSummary:
        frames = len(detections)
        return cls(frames=frames, blobs_per_frame=sum(len(d) for d in detections.frames) / max(frames, 1),
                   inference_scale=float(detections.inference_scale))


FEW_BLOBS_PER_FRAME = 1.0
"""Fewer fruit blobs per frame than this, on average, and the segmentation has most likely failed on
this tree (an orchard frame shows dozens of fruit, a bare tree a few)."""
UNUSUAL_FACTOR = 3.0
"""A tree whose inference scale or blobs per frame is this many times off the median of the other
trees of its run (at least two of them) is flagged: one camera and one orchard give similar numbers."""


def check_trees(summaries: Mapping[str, DetectionSummary]) -> dict[str, str]:
    """A warning for every tree whose detections look wrong, alone or next to its neighbours."""
    warnings: dict[str, str] = {}
    for tree, s in summaries.items():
        found = []
        if s.blobs_per_frame < FEW_BLOBS_PER_FRAME:
            found.append(f"only {s.blobs_per_frame:.1f} fruit blobs per frame (inference scale {s.inference_scale:.2f}): "
                         "the segmentation may have failed here; check the frames, or fine-tune a model on them")
        others = [o for t, o in summaries.items() if t != tree]
        if len(others) >= 2:
            scale = median(o.inference_scale for o in others)
            blobs = median(o.blobs_per_frame for o in others)
            if not scale / UNUSUAL_FACTOR <= s.inference_scale <= scale * UNUSUAL_FACTOR:
                found.append(f"inference scale {s.inference_scale:.2f} against {scale:.2f} for the other trees")
            if blobs > 0 and s.blobs_per_frame < blobs / UNUSUAL_FACTOR and s.blobs_per_frame >= FEW_BLOBS_PER_FRAME:
                found.append(f"{s.blobs_per_frame:.1f} fruit blobs per frame against {blobs:.1f} for the other trees")
        if found:
            warnings[tree] = "; ".join(found)
    return warnings


def with_warnings(views: Mapping[str, TreeView], summaries: Mapping[str, DetectionSummary]) -> dict[str, TreeView]:
    """``views`` with each tree's :func:`check_trees` warning in its result."""
    warnings = check_trees({t: s for t, s in summaries.items() if t in views})
    return {tree: dataclasses.replace(view, result=dataclasses.replace(view.result, warning=warnings[tree]))
            if tree in warnings else view for tree, view in views.items()}


def track_fates(tracks: SequenceTracks, view: TreeView) -> dict[int, TrackFate]:
    """Every track of a tree with its fate under ``view``'s rules (by track id): the one reading of a
    correction that the tree view, the 3D map, the report and the per-fruit metrics share. Without a
    3D model (SfM failed) every counted track stays counted; without a correction the tracks that
    reach the age are."""
    correction = view.correction
    decided = {}
    if correction is not None:
        failed = view.result.sfm_mode == "failed"
        for i, track_id in enumerate(correction.track_ids.tolist()):
            reason = Reason(int(correction.reasons[i]))
            fate = Fate.COUNTED if failed and reason != Reason.MERGED else Fate.of_reason(reason)
            decided[int(track_id)] = (fate, int(correction.duplicate_of[i]), float(correction.relative_sizes[i]),
                                      float(correction.relative_depths[i]))
    by_id = {int(t.track_id): t for t in tracks.tracks}
    pieces: dict[int, list[np.ndarray]] = {}
    for tid, (fate, into, _, _) in decided.items():
        if fate is Fate.MERGED and tid in by_id:
            pieces.setdefault(into, []).append(by_id[tid].frames)
    fates = {}
    for track in tracks.tracks:
        tid = int(track.track_id)
        if tid in decided:
            fate, duplicate_of, size, depth = decided[tid]
        elif track.age >= view.min_age and correction is None:
            fate, duplicate_of, size, depth = Fate.COUNTED, -1, float("nan"), float("nan")
        else:
            fate, duplicate_of, size, depth = Fate.TOO_SHORT, -1, float("nan"), float("nan")
        # the track that stands for a fruit of several tracks speaks for the whole fruit: its span and
        # the frames any of its tracks was seen in
        seen = np.unique(np.concatenate([track.frames, *pieces[tid]])) if tid in pieces else track.frames
        fates[tid] = TrackFate(tid, fate, int(seen[0]), int(seen[-1]), len(seen),
                               duplicate_of if fate in (Fate.DUPLICATE, Fate.MERGED) else -1, size, depth,
                               tracks=1 + len(pieces.get(tid, ())))
    return fates

