"""ByteTrack (Zhang et al. 2022, the `trackers` package's clean-room implementation) as a second
tracker behind the same seam as the paper's (``TrackConfig.method = "bytetrack"``).

ByteTrack associates boxes by IoU with a constant-velocity Kalman filter and keeps low-score
detections for a second round; it uses no optical flow. Its output boxes are its filter's, so each
is tied back to the detection it was matched with (the best IoU in that frame), and a track keeps
only the frames where it has one: the landmarks and the count read detections, never filter boxes.
The frames a fruit stays in view come from the tracks' own motion (the median shift of the fruit
seen in consecutive frames), where the paper's tracker measures it with KLT.

Needs the optional packages: ``pip install 'fruitapp[bytetrack]'`` and ``pip install --no-deps
trackers==2.6.1 supervision==0.31.3`` (their opencv-python pin would replace the headless OpenCV);
``make install`` does both.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

from ..core.config import TrackConfig
from ..core.errors import ConfigError
from ..core.types import SequenceDetections, SequenceTracks, Track
from ..geometry.boxes import box_iou
from .tracker import frames_in_view

MIN_IOU_TO_DETECTION = 0.5
"""An output box is the detection it overlaps this much (ByteTrack's box is its filter's, near it)."""
FRAME_RATE = 10.0
"""The rate ByteTrack's buffers are set for: orchard passes are filmed or sampled at about 10 Hz."""


def _tracker():
    try:
        import supervision  # lazy: supervision is slow to import
        import trackers  # lazy: trackers is slow to import
    except ImportError as exc:
        raise ConfigError(f"track.method 'bytetrack' needs the packages trackers and supervision ({exc}); "
                          "install them with: pip install --no-deps trackers==2.6.1 supervision==0.31.3, and "
                          "pip install 'fruitapp[bytetrack]' for what they import") from None
    # every frame of a track is a detection of its fruit: the count, not the tracker, decides by age
    return trackers.ByteTrackTracker(frame_rate=FRAME_RATE, minimum_consecutive_frames=1), supervision


def _frame_shifts(observations: dict[int, list[tuple[int, int, np.ndarray]]], frames: int) -> list[np.ndarray]:
    """The median shift of the fruit seen in each pair of consecutive frames (the image's motion)."""
    shifts: list[list[np.ndarray]] = [[] for _ in range(max(frames - 1, 0))]
    for seen in observations.values():
        for (k, _, a), (k1, _, b) in zip(seen, seen[1:]):
            if k1 == k + 1:
                shifts[k].append(b - a)
    return [np.median(np.array(s), axis=0) for s in shifts if s]


def _first_sighting(k: int, box: np.ndarray, unmatched: set[int], frames) -> list[tuple[int, int, np.ndarray]]:
    """A new track's frame before: ByteTrack starts a track from a detection it saw alone the frame
    before and names it only from the second; that detection (the untaken one nearest the box) is
    the fruit's first sighting."""
    if k == 0 or not unmatched:
        return []
    before = frames[k - 1]
    rows = sorted(unmatched)
    overlap = box_iou(box[None], before.boxes[rows])[0]
    best = int(np.argmax(overlap))
    if overlap[best] <= 0:
        return []
    unmatched.discard(rows[best])
    return [(k - 1, rows[best], before.centers[rows[best]])]


def track_sequence_bytetrack(grays: Iterable[np.ndarray], detections: SequenceDetections,
                             config: TrackConfig = TrackConfig(),
                             progress: Callable[[int, int], None] | None = None) -> SequenceTracks:
    """Every fruit of a sequence tracked by ByteTrack; the same SequenceTracks as the paper's tracker."""
    tracker, sv = _tracker()
    frames = list(detections.frames)
    total = len(frames)
    observations: dict[int, list[tuple[int, int, np.ndarray]]] = {}  # id -> (frame, detection, centre)
    seen = 0
    unmatched: set[int] = set()  # the detections of the frame before that no track took
    for k, _gray in enumerate(grays):
        if k >= total:
            break
        seen = k + 1
        current = frames[k]
        found = sv.Detections(xyxy=current.boxes.astype(np.float32).reshape(-1, 4),
                              confidence=current.scores.astype(np.float32), class_id=np.zeros(len(current), dtype=int))
        out = tracker.update(found)
        waiting = set(range(len(current)))
        if out.tracker_id is not None and len(out) and len(current):
            iou = box_iou(out.xyxy, current.boxes)
            taken: dict[int, tuple[float, int]] = {}
            for row, tid in enumerate(out.tracker_id.tolist()):
                j = int(np.argmax(iou[row]))
                if tid >= 0 and iou[row, j] >= MIN_IOU_TO_DETECTION and iou[row, j] > taken.get(j, (0.0, -1))[0]:
                    taken[j] = (float(iou[row, j]), int(tid))
            for j, (_, tid) in taken.items():
                if tid not in observations:
                    observations[tid] = _first_sighting(k, current.boxes[j], unmatched, frames)
                observations[tid].append((k, j, current.centers[j]))
                waiting.discard(j)
        unmatched = waiting
        if progress is not None:
            progress(k + 1, total)
    if seen < total:
        raise ValueError(f"got {seen} frames for {total} frames of detections")
    tracks = []
    for new_id, tid in enumerate(sorted(observations, key=lambda t: (observations[t][0][0], t))):
        seen_at = sorted(observations[tid], key=lambda o: o[0])
        ks = np.array([o[0] for o in seen_at], np.int64)
        js = np.array([o[1] for o in seen_at], np.int64)
        tracks.append(Track(new_id, ks, js, np.array([frames[k].centers[j] for k, j in zip(ks, js)]),
                            np.array([frames[k].boxes[j] for k, j in zip(ks, js)]),
                            np.array([frames[k].areas[j] for k, j in zip(ks, js)])))
    return SequenceTracks(tracks=tuple(tracks), num_frames=total,
                          frames_in_view=frames_in_view(_frame_shifts(observations, total), detections.image_size))
