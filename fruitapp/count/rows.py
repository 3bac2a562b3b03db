"""A row's fruit to its trees: one pass past several trees, mapped in 3D once, cut into tree sections.

The stages run once over the whole pass (one tracker, one SfM model), so a fruit seen from two trees'
stretches of frames is one track and one landmark. Each track then goes to one tree:

* **In 3D** (a landmark placed by SfM): the row's axis is the main direction of the registered camera
  centres, pointing the way the camera walks. A tree boundary is where the camera looks at the
  boundary frame between two trees of ``trees.csv`` (half-way between one tree's last frame and the
  next one's first): the point on its optical axis at the fruit's median depth, along the row's axis,
  interpolated between registered frames. So a camera that looks ahead or behind (mounted at an
  angle) still cuts at the fruit it faces. A landmark goes to the section that holds its position
  along the axis.
* **In time** (no landmark, or a cut SfM could not place): the tree whose frames hold the middle of
  the track's frames: the camera is in front of a fruit half-way through seeing it.

The first tree starts and the last one ends where ``trees.csv`` says: where the camera looks at the
first tree's first frame and the last tree's last frame (half a frame beyond), in 3D as the cuts, or
in time. A fruit beyond them grows on a tree the pass did not film whole, and is no tree's. So is a
fruit in the frames ``trees.csv`` gives no tree between two trees (a gap: from half a frame after
one tree's last frame to half a frame before the next one's first, in 3D or in time), and each of
the two trees says so (:func:`gap_warnings`). Trees whose frames touch leave no gap: the cut between
them is all there is.

Each tree is then counted on its own tracks and landmarks (``counting.count_tree``), so the depth and
size rules compare a fruit with its own tree's, as for a tree filmed alone, and a scale drift along
a long SfM model does not matter. Nothing here depends on a threshold: the assignment is made once
per loaded run.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.types import FruitTracks, Landmarks, SequenceTracks
from .counting import fruit_tracks


@dataclass(frozen=True)
class RowSections:
    """Where a row's trees are: its axis in the SfM model and the cuts along it."""

    trees: tuple[str, ...]
    frame_cuts: np.ndarray
    """``(trees - 1,)`` boundary positions in the pass's frames (float: half-way between two frames)."""
    origin: np.ndarray | None = None
    """A point of the axis (the first registered camera centre); None without an SfM model."""
    axis: np.ndarray | None = None
    """Unit direction the camera walks along the row."""
    cuts: np.ndarray | None = None
    """``(trees - 1,)`` boundary positions along the axis (model units); NaN where unknown."""
    frame_ends: np.ndarray | None = None
    """``(2,)`` where the first tree starts and the last one ends, in the pass's frames (None: unbounded)."""
    ends: np.ndarray | None = None
    """``(2,)`` the same along the axis (model units); NaN where the SfM model does not reach."""
    frame_gaps: np.ndarray | None = None
    """``(trees - 1, 2)`` the frames between two trees that are no tree's, in the pass's frames (from
    half a frame after one tree's last to half a frame before the next one's first: empty, both the
    cut, where they touch); None: none anywhere."""
    gaps: np.ndarray | None = None
    """``(trees - 1, 2)`` the same along the axis (model units); NaN where the SfM model does not reach."""

    def along(self, points: np.ndarray) -> np.ndarray:
        """Positions of ``points`` ``(n, 3)`` along the row's axis (NaN without an axis)."""
        if self.axis is None:
            return np.full(len(points), np.nan)
        return (np.asarray(points, np.float64) - self.origin) @ self.axis

    @property
    def placed(self) -> bool:
        return self.cuts is not None and bool(np.isfinite(self.cuts).all())


def frame_cuts(spans: Sequence[tuple[str, int, int]], step: int = 1) -> np.ndarray:
    """Boundary positions between consecutive trees, in the pass's (stepped) frames."""
    return np.array([(a[2] + b[1]) / 2 / step for a, b in zip(spans, spans[1:])], np.float64)


def frame_ends(spans: Sequence[tuple[str, int, int]], step: int = 1) -> np.ndarray:
    """The first tree's start and the last tree's end, half a frame beyond, in the pass's frames."""
    return np.array([(spans[0][1] - 0.5) / step, (spans[-1][2] + 0.5) / step], np.float64)


def frame_gaps(spans: Sequence[tuple[str, int, int]], step: int = 1) -> np.ndarray | None:
    """``(trees - 1, 2)`` the frames between consecutive trees that belong to neither, in the pass's
    frames (see :attr:`RowSections.frame_gaps`); None when every tree's frames touch the next one's."""
    if all(b[1] <= a[2] + 1 for a, b in zip(spans, spans[1:])):
        return None
    return np.array([((a[2] + 0.5) / step, (b[1] - 0.5) / step) for a, b in zip(spans, spans[1:])],
                    np.float64).reshape(-1, 2)


def gap_warnings(row: str, spans: Sequence[tuple[str, int, int]]) -> dict[str, str]:
    """Per tree, the warning for the frames of its row next to it that no tree of ``trees.csv`` holds:
    the fruit seen there are counted into no tree."""
    warnings: dict[str, list[str]] = {}
    for a, b in zip(spans, spans[1:]):
        if b[1] > a[2] + 1:
            text = (f"frames {a[2] + 1}-{b[1] - 1} of row {row!r} lie between {a[0]!r} and {b[0]!r} and belong to "
                    "no tree in its trees.csv: the fruit seen there are counted into neither")
            for tree in (a[0], b[0]):
                warnings.setdefault(tree, []).append(text)
    return {tree: "; ".join(texts) for tree, texts in warnings.items()}


def row_sections(spans: Sequence[tuple[str, int, int]], cam_from_world: np.ndarray | None, registered: np.ndarray | None,
                 step: int = 1, depth: float = 0.0) -> RowSections:
    """The row's axis and tree cuts from the registered cameras looking ``depth`` ahead (model units:
    the fruit's median depth; 0 = the camera centres), time cuts only without cameras."""
    trees = tuple(s[0] for s in spans)
    in_time, time_ends, time_gaps = frame_cuts(spans, step), frame_ends(spans, step), frame_gaps(spans, step)
    if cam_from_world is None or registered is None or registered.sum() < 2:
        return RowSections(trees, in_time, frame_ends=time_ends, frame_gaps=time_gaps)
    frames = np.flatnonzero(registered)
    poses = cam_from_world[frames]
    centres = -np.einsum("kji,kj->ki", poses[:, :, :3], poses[:, :, 3])
    mean = centres.mean(axis=0)
    axis = np.linalg.svd(centres - mean)[2][0]
    if (centres[-1] - centres[0]) @ axis < 0:
        axis = -axis
    origin = centres[0]
    looked_at = centres + (depth if np.isfinite(depth) else 0.0) * poses[:, 2, :3]  # the optical axis: R's third row
    along = (looked_at - origin) @ axis
    if np.ptp((centres - origin) @ axis) < 1e-9:  # a camera that never moved along the row: no axis to cut
        return RowSections(trees, in_time, frame_ends=time_ends, frame_gaps=time_gaps)

    def at(c: float) -> float:
        return float(np.interp(c, frames, along)) if frames[0] - 0.5 <= c <= frames[-1] + 0.5 else np.nan

    cuts = np.array([at(c) for c in in_time])
    if np.isfinite(cuts).all():
        cuts = np.maximum.accumulate(cuts)  # a jitter of the camera never orders two cuts backwards
    gaps = None
    if time_gaps is not None:
        gaps = np.array([at(c) for c in time_gaps.reshape(-1)])
        if np.isfinite(gaps).all():
            gaps = np.maximum.accumulate(gaps)
        gaps = gaps.reshape(-1, 2)
    return RowSections(trees, in_time, origin, axis, cuts, time_ends, np.array([at(c) for c in time_ends]),
                       time_gaps, gaps)


def assign_tracks(tracks: SequenceTracks, landmarks: Landmarks | None, sections: RowSections) -> np.ndarray:
    """``(tracks,)`` the index of each track's tree (see the module docstring), -1 beyond the first and
    last trees; by time alone without landmarks."""
    middle = np.array([(t.first_frame + t.last_frame) / 2 for t in tracks.tracks], np.float64)
    by_time = np.searchsorted(sections.frame_cuts, middle, side="right")
    if sections.frame_ends is not None:
        by_time = np.where((middle < sections.frame_ends[0]) | (middle > sections.frame_ends[1]), -1, by_time)
    if sections.frame_gaps is not None:
        by_time = np.where(_in_gaps(middle, sections.frame_gaps), -1, by_time)
    if landmarks is None or not sections.placed or not len(tracks.tracks):
        return by_time
    row_of = {int(t): i for i, t in enumerate(landmarks.track_ids)}
    rows = np.array([row_of.get(int(t.track_id), -1) for t in tracks.tracks])
    placed = rows >= 0
    positions = np.full((len(rows), 3), np.nan)
    positions[placed] = landmarks.positions_world[rows[placed]]
    along = sections.along(positions)
    by_place = np.searchsorted(sections.cuts, np.nan_to_num(along), side="right")
    if sections.ends is not None:
        start, end = sections.ends
        beyond = (np.isfinite(start) & (along < start)) | (np.isfinite(end) & (along > end))
        by_place = np.where(beyond, -1, by_place)
    if sections.gaps is not None:
        placed_gaps = np.isfinite(sections.gaps).all(axis=1)
        by_place = np.where(_in_gaps(along, sections.gaps[placed_gaps]), -1, by_place)
        # a gap the model does not reach is looked for in time
        by_place = np.where(_in_gaps(middle, sections.frame_gaps[~placed_gaps]), -1, by_place)
    return np.where(np.isfinite(along), by_place, by_time)


def _in_gaps(values: np.ndarray, gaps: np.ndarray) -> np.ndarray:
    """Which ``values`` lie strictly inside one of ``gaps`` (``(n, 2)``; an empty gap holds nothing)."""
    inside = np.zeros(len(values), bool)
    for low, high in gaps:
        inside |= (values > low) & (values < high)
    return inside


class TreeOutputs(Mapping[str, Any]):
    """One tree's share of its row's stage outputs: its own tracks and landmarks; the detections and
    the SfM model are the row's (read on first use, as the row's are)."""

    def __init__(self, row: Mapping[str, Any], tracks: SequenceTracks, landmarks: Landmarks | None,
                 fruit: FruitTracks | None = None):
        self._row = row
        self._own = {"tracks": tracks, **({"landmarks": landmarks} if landmarks is not None else {}),
                     **({"fruit": fruit} if fruit is not None else {})}

    def __getitem__(self, name: str) -> Any:
        return self._own[name] if name in self._own else self._row[name]

    def __iter__(self) -> Iterator[str]:
        return iter(dict.fromkeys([*self._row, *self._own]))

    def __len__(self) -> int:
        return len(set(self._row) | set(self._own))


def split_row(outputs: Mapping[str, Any], spans: Sequence[tuple[str, int, int]], step: int = 1
              ) -> tuple[dict[str, TreeOutputs], RowSections]:
    """Each tree's outputs (:class:`TreeOutputs`) and the row's sections, from the row's outputs."""
    counted = fruit_tracks(outputs) if "landmarks" in outputs or "fruit" in outputs else None
    tracks: SequenceTracks = counted.tracks if counted is not None else outputs["tracks"]
    landmarks: Landmarks | None = counted.landmarks if counted is not None else None
    poses = outputs["sfm"].poses() if "sfm" in outputs else (None, None)
    depths = landmarks.depths[landmarks.localized] if landmarks is not None else np.zeros(0)
    sections = row_sections(spans, *poses, step=step, depth=float(np.median(depths)) if len(depths) else 0.0)
    tree_of = assign_tracks(tracks, landmarks, sections)
    row_of = {} if landmarks is None else {int(t): i for i, t in enumerate(landmarks.track_ids)}
    trees: dict[str, TreeOutputs] = {}
    for index, (tree, _, _) in enumerate(spans):
        mine = np.flatnonzero(np.asarray(tree_of) == index)
        own = [tracks.tracks[i] for i in mine]
        own_tracks = SequenceTracks(tuple(own), tracks.num_frames, tracks.frames_in_view)
        own_landmarks = None
        if landmarks is not None:
            own_landmarks = landmarks[np.array([row_of[int(t.track_id)] for t in own if int(t.track_id) in row_of],
                                               dtype=np.int64)]
        own_fruit = counted.subset(mine, own_tracks, own_landmarks) if counted is not None else None
        trees[tree] = TreeOutputs(outputs, own_tracks, own_landmarks, own_fruit)
    return trees, sections
