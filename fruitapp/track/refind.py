"""A lost fruit found again: the later tracks that start where a lost track's fruit would be by then.

The tracker loses a fruit at its first missed detection (a leaf passes over it) and starts a new
track when it shows again. In the image the fruit has moved on meanwhile, at its own speed (or, for
a track too short to have one, at the image's typical speed: the camera's walk as the fruit see
it). These candidates are measured once per tree; the fruit association (count.fruits) joins the
near ones with a blob of the same size, and the landmarks (sfm.landmarks) test each one in 3D.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.types import SequenceTracks

OWN_SPEED_MIN_AGE = 3
"""A track seen in at least this many frames moves at its own image speed; a shorter one at the image's."""


@dataclass(frozen=True)
class RefindCandidates:
    """Track pairs (i, j), indices in ``tracks.tracks``, where j starts at most ``max_gap`` frames
    after i ends.

    Attributes:
        pairs: ``(m, 2)`` int64 (i, j).
        gaps: ``(m,)`` frames from i's last to j's first.
        reaches: ``(m,)`` distance from j's first centre to where i's fruit would be by then, in i's
            blob radii.
        area_ratios: ``(m,)`` j's blob area where it starts over i's where it ends.
    """

    pairs: np.ndarray
    gaps: np.ndarray
    reaches: np.ndarray
    area_ratios: np.ndarray
    max_gap: int

    def within(self, max_gap: int, reach: float) -> np.ndarray:
        """Which candidates lie within ``max_gap`` frames and ``reach`` radii."""
        return (self.gaps <= max_gap) & (self.reaches <= reach)


def image_motion(tracks: SequenceTracks) -> np.ndarray:
    """``(frames, 2)`` the image's typical motion up to each frame: the cumulative median step of the
    tracks' centres from one frame to the next."""
    steps: dict[int, list[np.ndarray]] = {}
    for track in tracks.tracks:
        for k in np.flatnonzero(np.diff(track.frames) == 1):
            steps.setdefault(int(track.frames[k]), []).append(track.centers[k + 1] - track.centers[k])
    frames = max((int(t.last_frame) for t in tracks.tracks), default=0) + 1
    median = np.zeros((frames, 2))
    for frame, found in steps.items():
        median[frame + 1] = np.median(np.array(found), axis=0)
    return np.cumsum(median, axis=0)


def refind_candidates(tracks: SequenceTracks, max_gap: int) -> RefindCandidates:
    """Every pair of a track and a later one starting at most ``max_gap`` frames after it ends."""
    motion = image_motion(tracks)
    items = tracks.tracks
    first = np.array([t.first_frame for t in items], dtype=np.int64)
    last = np.array([t.last_frame for t in items], dtype=np.int64)
    starts = np.array([t.centers[0] for t in items]).reshape(-1, 2)
    start_areas = np.array([np.median(t.areas[:3]) for t in items])
    pairs, gaps, reaches, ratios = [], [], [], []
    for i, a in enumerate(items):
        later = np.flatnonzero((first > last[i]) & (first <= last[i] + max_gap))
        if not len(later):
            continue
        gap = (first[later] - last[i]).astype(np.float64)
        if a.age >= OWN_SPEED_MIN_AGE:
            moved = gap[:, None] * ((a.centers[-1] - a.centers[0]) / max(a.last_frame - a.first_frame, 1))
        else:
            moved = motion[first[later]] - motion[last[i]]
        radius = max(float(np.median(a.radii)), 1.0)
        pairs.append(np.c_[np.full(len(later), i), later])
        gaps.append(gap)
        reaches.append(np.linalg.norm(starts[later] - (a.centers[-1] + moved), axis=1) / radius)
        ratios.append(start_areas[later] / max(float(np.median(a.areas[-3:])), 1e-9))
    if not pairs:
        return RefindCandidates(np.zeros((0, 2), np.int64), np.zeros(0), np.zeros(0), np.zeros(0), max_gap)
    return RefindCandidates(np.concatenate(pairs).astype(np.int64), np.concatenate(gaps), np.concatenate(reaches),
                            np.concatenate(ratios), max_gap)
