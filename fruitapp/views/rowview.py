"""A row in the dashboard: a tree's neighbours in its frames, and the whole row in the 3D map.

A row's trees are counted apart (``count/rows.py``), but a user looks at them together: in the tree view,
the counted fruit of the trees beside the picked one are drawn thinly in their tree's colour, so a
fruit at the boundary shows whose it is; the 3D map shows every tree of the row, their counted
fruit in the tree's colour and the cuts between the sections.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from ..core.types import Correction, Fate, Landmarks, SequenceTracks, TrackFate
from ..count.counting import TreeView, fruit_tracks
from ..count.rows import RowSections
from ..run.session import LoadedRun
from .review import Neighbour, tree_rgb


def row_trees(loaded: LoadedRun, tree: str) -> list[str]:
    """The trees of ``tree``'s row in the camera's order (just ``tree`` when it was filmed alone)."""
    row = loaded.row_of(tree)
    return [s[0] for s in loaded.info.rows[row]] if row is not None else [tree]


def middle_frame(loaded: LoadedRun, tree: str) -> int:
    """The frame that shows ``tree`` best: the middle of its own frames (of its row's, for a row's tree)."""
    span = loaded.span(tree)
    if span is not None:
        return (span[0] + span[1]) // 2
    frames = loaded.outputs[tree]["tracks"].num_frames if tree in loaded.outputs else 0
    return max((frames + 1) // 2 - 1, 0)


def neighbours(loaded: LoadedRun, views: Mapping[str, TreeView], tree: str,
               fates_of: Callable[[str], Mapping[int, TrackFate]]) -> list[Neighbour]:
    """The counted fruit of the trees on either side of ``tree`` in its row."""
    trees = row_trees(loaded, tree)
    if len(trees) < 2:
        return []
    index = trees.index(tree)
    found = []
    for i in (index - 1, index + 1):
        if not 0 <= i < len(trees) or trees[i] not in views:
            continue
        counted = {tid for tid, fate in fates_of(trees[i]).items() if fate.fate is Fate.COUNTED}
        tracks = fruit_tracks(loaded.outputs[trees[i]]).tracks
        own = SequenceTracks(tuple(t for t in tracks.tracks if int(t.track_id) in counted), tracks.num_frames,
                             tracks.frames_in_view)
        found.append(Neighbour(trees[i], own, tree_rgb(i)[::-1]))
    return found


@dataclass(frozen=True)
class RowMap:
    """What the 3D map shows of a row: every tree's counted landmarks, whose they are, the cuts."""

    row: str
    trees: tuple[str, ...]
    correction: Correction
    """The trees' corrections one after the other (track ids are the row's: unique along it)."""
    tree_of: np.ndarray
    """``(landmarks,)`` index into ``trees``."""
    sections: RowSections


def join_corrections(corrections: list[Correction]) -> Correction:
    landmarks = Landmarks(**{name: np.concatenate([getattr(c.landmarks, name) for c in corrections])
                             for name in Landmarks.FIELDS + Landmarks.PAIR_FIELDS})
    return Correction(landmarks, *(np.concatenate([getattr(c, name) for c in corrections])
                                   for name in ("reasons", "duplicate_of", "relative_depths", "relative_sizes")))


def row_map(loaded: LoadedRun, views: Mapping[str, TreeView], tree: str) -> RowMap | None:
    """The row of ``tree`` for the 3D map, or None when it was filmed alone (or not corrected)."""
    row = loaded.row_of(tree)
    if row is None:
        return None
    trees = tuple(t for t in row_trees(loaded, tree) if t in views and views[t].correction is not None)
    if not trees:
        return None
    corrections = [views[t].correction for t in trees]
    tree_of = np.concatenate([np.full(len(c), i) for i, c in enumerate(corrections)]).astype(np.int64)
    return RowMap(row, trees, join_corrections(corrections), tree_of, loaded.sections[row])
