"""Reviewing what the count did, track by track: every track's final fate (counted, too small, too
large, row behind, duplicate of another, too short to count), frames drawn in the fates' colours,
and a crop of every fruit at its best view.

The tree view, the 3D map and the report's thumbnails all colour by :data:`FATE_COLOURS`, so a
fruit looks the same wherever a user meets it, and :func:`fate_counts` adds up to the table's
numbers (counted = the corrected count; the other fates = its rejection columns).
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterable, Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from ..core.types import Fate, FruitTracks, SequenceTracks, TrackFate
from .draw import draw_tracks, put_label

FATE_COLOURS = {Fate.COUNTED: "#00d000", Fate.TOO_SMALL: "#1f6fff", Fate.TOO_LARGE: "#b04cff",
                Fate.ROW_BEHIND: "#9a9a9a", Fate.DUPLICATE: "#ff9900", Fate.MERGED: "#00a5a5",
                Fate.TOO_SHORT: "#ffe600"}
FATE_HELP = {
    Fate.COUNTED: "in the corrected count",
    Fate.TOO_SMALL: "smaller than the size limit: specks, glints, fruit fragments",
    Fate.TOO_LARGE: "larger than the size limit: clusters, tags, leaves",
    Fate.ROW_BEHIND: "farther than the depth limit: the next row",
    Fate.DUPLICATE: "a second track of a fruit already counted",
    Fate.MERGED: "one more track of a fruit counted once: a piece cut off by a leaf, or the fruit found again",
    Fate.TOO_SHORT: "followed in fewer frames than the track-age threshold",
}


TREE_COLOURS = ("#e6194b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6", "#bfef45", "#469990")
"""A row's trees in turn (the 3D map's counted fruit, the neighbours' boxes in the tree view): apart
from each other and, but for the counted green, from the fates' colours."""


def _hex_rgb(value: str) -> tuple[int, int, int]:
    value = value.lstrip("#")
    return tuple(int(value[i:i + 2], 16) for i in (0, 2, 4))


def rgb(fate: Fate) -> tuple[int, int, int]:
    return _hex_rgb(FATE_COLOURS[fate])


def tree_colour(index: int) -> str:
    return TREE_COLOURS[index % len(TREE_COLOURS)]


def tree_rgb(index: int) -> tuple[int, int, int]:
    return _hex_rgb(tree_colour(index))


def bgr(fate: Fate) -> tuple[int, int, int]:
    return rgb(fate)[::-1]


def fate_counts(fates: Mapping[int, TrackFate]) -> dict[Fate, int]:
    counts = dict.fromkeys(Fate, 0)
    for f in fates.values():
        counts[f.fate] += 1
    return counts


@dataclass(frozen=True)
class Neighbour:
    """Another tree of the same row, drawn thinly in its colour with its name beside each fruit."""

    tree: str
    tracks: SequenceTracks
    """Its counted fruit."""
    bgr: tuple[int, int, int]


PREDICTED_HELP = ("a thin circle: where a fruit's place in 3D puts it in a frame it was not seen in "
                  "(predicted, not counted as seen)")


def draw_fates(image: np.ndarray, tracks: SequenceTracks, frame: int, fates: Mapping[int, TrackFate],
               shown: Collection[Fate] = tuple(Fate), highlight: int | None = None,
               neighbours: Iterable[Neighbour] = (), bridged: FruitTracks | None = None) -> np.ndarray:
    """A copy of ``image`` with the tracks seen in ``frame`` boxed in their fate's colour (the shown
    fates only), their recent path, and ``highlight``'s box doubled; the fruit ``bridged`` predicts in
    ``frame`` a thin circle in their fate's colour (``PREDICTED_HELP``); in a row, the counted fruit of
    the ``neighbours`` thinly in their tree's colour, named. The corner says the frame only: the
    counts belong to the caption, where they match the table."""
    out = image.copy()
    thickness = max(1, round(image.shape[1] / 640))
    for other in neighbours:
        draw_tracks(out, other.tracks, frame, lambda track, i, c=other.bgr: (c, thickness))
        for track in other.tracks.tracks:
            where = np.flatnonzero(track.frames == frame)
            if len(where):
                x1, y1 = track.boxes[int(where[0])][:2].round().astype(int)
                cv2.putText(out, other.tree, (int(x1), int(y1) - 3), cv2.FONT_HERSHEY_SIMPLEX,
                            0.35 * thickness, other.bgr, 1, cv2.LINE_AA)

    def by_fate(track, i: int):
        fate = fates.get(int(track.track_id))
        return None if fate is None or fate.fate not in shown else (bgr(fate.fate), 2 * thickness)

    draw_tracks(out, tracks, frame, by_fate)
    if bridged is not None:
        for i in np.flatnonzero(bridged.bridged_frames == frame).tolist():
            fate = fates.get(int(bridged.bridged_ids[i]))
            if fate is not None and fate.fate in shown:
                (u, v), radius = bridged.bridged_centers[i].round().astype(int), int(round(bridged.bridged_radii[i]))
                cv2.circle(out, (int(u), int(v)), max(radius, 2), bgr(fate.fate), 1, cv2.LINE_AA)
    marked = next((t for t in tracks.tracks if int(t.track_id) == highlight and frame in t.frames), None)
    if marked is not None:
        x1, y1, x2, y2 = marked.boxes[int(np.flatnonzero(marked.frames == frame)[0])].round().astype(int)
        pad = 4 * thickness
        cv2.rectangle(out, (x1 - pad, y1 - pad), (x2 + pad, y2 + pad), (255, 255, 255), thickness)
    put_label(out, f"frame {frame + 1} of {tracks.num_frames}", 0.8 * image.shape[1] / 1280 + 0.3)
    return out


def best_views(tracks: SequenceTracks) -> dict[int, tuple[int, np.ndarray]]:
    """Each track's best view: the frame where its box is largest (nearest, least hidden), and the box."""
    views = {}
    for track in tracks.tracks:
        if not len(track.frames):
            continue
        sides = np.prod(np.maximum(track.boxes[:, 2:] - track.boxes[:, :2], 1.0), axis=1)
        i = int(np.argmax(sides))
        views[int(track.track_id)] = (int(track.frames[i]), track.boxes[i])
    return views


CROP_PX = 72


def fruit_crops(tracks: SequenceTracks, read_frames: Callable[[list[int]], Iterable[tuple[int, np.ndarray]]],
                size: int = CROP_PX, margin: float = 0.6) -> dict[int, bytes]:
    """A JPEG crop of every track at its best view (the box and ``margin`` of its side around it),
    ``size`` px square. ``read_frames(indices)`` yields (index, image) for those frames in one pass,
    so each frame is decoded once and a long video is not held in memory."""
    by_frame: dict[int, list[tuple[int, np.ndarray]]] = {}
    for track_id, (frame, box) in best_views(tracks).items():
        by_frame.setdefault(frame, []).append((track_id, box))
    crops = {}
    for frame, image in read_frames(sorted(by_frame)):
        h, w = image.shape[:2]
        for track_id, box in by_frame.get(frame, []):
            cx, cy = (box[:2] + box[2:]) / 2
            half = max(float(max(box[2:] - box[:2])) * (0.5 + margin), 6.0)
            x1, y1 = int(max(0, cx - half)), int(max(0, cy - half))
            x2, y2 = int(min(w, cx + half)), int(min(h, cy + half))
            if x2 <= x1 or y2 <= y1:
                continue
            crop = cv2.resize(image[y1:y2, x1:x2], (size, size), interpolation=cv2.INTER_AREA)
            crops[track_id] = cv2.imencode(".jpg", crop, [cv2.IMWRITE_JPEG_QUALITY, 80])[1].tobytes()
    return crops
