"""A small but real two-stage pipeline for testing the run folder and caching machinery.

The stages do honest work on the conftest frames (a red disc per frame): detection thresholds red
pixels into one blob per frame, tracking links consecutive frames' blobs. Each call is counted, and
the tracking stage can be made slow (``TOY_SLOW_TRACKS`` seconds) so a test can kill it mid-stage.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from collections.abc import Mapping
from typing import Any

import numpy as np

from fruitapp.core.config import CorrectConfig
from fruitapp.core.types import Detections, SequenceDetections, SequenceTracks, Track, TreeResult
from fruitapp.count.counting import TreeView
from fruitapp.run.stages import Pipeline, Stage, StageContext, npz_codec

calls: Counter[str] = Counter()


def detect(ctx: StageContext) -> SequenceDetections:
    calls["detections"] += 1
    source = ctx.sequence.open(step=ctx.config.input.frame_step)
    frames, size = [], (0, 0)
    for frame in source:
        image = frame.image.astype(int)
        size = (image.shape[1], image.shape[0])
        ys, xs = np.nonzero(image[:, :, 2] - image[:, :, 1] > 100)
        if len(xs) < ctx.config.segment.min_area_px:
            frames.append(Detections.empty())
        else:
            frames.append(Detections.from_boxes([[xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]]))
        ctx.progress("detections", frame.index + 1, len(source))
    return SequenceDetections(frame_names=source.names, image_size=size, frames=tuple(frames))


def track(ctx: StageContext) -> SequenceTracks:
    calls["tracks"] += 1
    slow = float(os.environ.get("TOY_SLOW_TRACKS", "0"))
    if slow:
        marker = os.environ.get("TOY_STARTED_FILE")
        if marker:
            open(marker, "w").close()
        time.sleep(slow)
    detections: SequenceDetections = ctx.upstream["detections"]
    tracks, current = [], None
    for index, frame in enumerate(detections.frames):
        if len(frame) == 0:
            current = None
            continue
        if current is None:
            current = {"frames": [], "centers": [], "boxes": [], "areas": []}
            tracks.append(current)
        current["frames"].append(index)
        current["centers"].append(frame.centers[0])
        current["boxes"].append(frame.boxes[0])
        current["areas"].append(frame.areas[0])
    built = tuple(Track(track_id=i, frames=t["frames"], detection_indices=np.zeros(len(t["frames"])),
                        centers=t["centers"], boxes=t["boxes"], areas=t["areas"]) for i, t in enumerate(tracks))
    return SequenceTracks(tracks=built, num_frames=len(detections), frames_in_view=len(detections))


def count(tree: str, outputs: Mapping[str, Any], correct: CorrectConfig, truth: int | None) -> TreeView:
    tracks: SequenceTracks = outputs["tracks"]
    min_age = correct.min_age(tracks)
    n = len(tracks.counted(min_age))
    return TreeView(TreeResult(tree=tree, uncorrected=n, corrected=n, ground_truth=truth), None, min_age)


PIPELINE = Pipeline(
    stages=(
        Stage("detections", ("input", "segment"), (), True, 1, detect, *npz_codec(SequenceDetections)),
        Stage("tracks", ("track",), ("detections",), False, 1, track, *npz_codec(SequenceTracks)),
    ),
    counter=count,
)
