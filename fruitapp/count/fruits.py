"""Fruit, not tracks: the tracklets of one fruit associated into one, so that a fruit is counted once.

A fruit's observations split over several tracks in two ways, and both are joined here:

- **Together**: a leaf cuts the fruit in two and the tracker follows both pieces. Two tracks seen in
  the same frames are one fruit when, in every frame they share, the box around both is no larger
  than ``together_extent`` x the fruit's size (the larger of the two tracks' typical full view: the
  upper quartile of their boxes' longer sides). Two fruit side by side fill twice that.
- **Apart**: the fruit is lost behind a leaf and found again as a new track. Two tracks never seen in
  one frame are one fruit when their 3D centres lie within ``duplicate_distance`` x their mean radius,
  or their blob centres triangulate together within ``duplicate_reprojection`` blob radii (the
  landmarks' rejoin pairs), as the paper's duplicate rule asks of counted tracks, here of every track
  placed in 3D, however short; or, in the image, when the later one starts within ``refind_gap``
  frames where the first one's fruit would be by then (moved on at its own image speed), within
  ``refind_reach`` x its radius, with a blob of its size: tracks too short to place in 3D too.

Joins are made strongest first (together, then apart by score), and never between two groups that
hold two tracks seen in one frame as two things: a chain of near pairs cannot make two fruit one;
nor, with ``separate_distance``, between two groups placed in 3D farther apart than that many
times their two radii: neighbours the image rules would join stay two fruit where 3D can tell.

A fruit is counted when its tracks together were seen in at least the age threshold's frames: a
fruit seen for 4 frames, lost for 2 and found for 5 more counts as 9, where each track alone was too
short to count. Its landmark for the correction joins its tracks': the centre and depth their
frames' weighted mean, the size and radius the largest (the least hidden view, as for one track).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.config import CorrectConfig
from ..core.types import FruitTracks, Landmarks, SequenceTracks
from ..track.refind import RefindCandidates, refind_candidates

SIZE_QUANTILE = 0.75
"""A track's typical full view: this quantile of its boxes' longer sides (pieces and partly hidden
views are the smaller ones)."""


@dataclass(frozen=True)
class FruitGroups:
    """Which fruit each track belongs to.

    Attributes:
        fruit_of: ``(n,)`` int64, per track (in ``tracks.tracks`` order) the track id that stands for
            its fruit (its longest track; itself when alone).
        ages: ``(n,)`` int64, per track the frames its whole fruit was seen in.
    """

    fruit_of: np.ndarray
    ages: np.ndarray

    def members(self) -> dict[int, np.ndarray]:
        """Representative track id -> the indices of its fruit's tracks."""
        order = np.argsort(self.fruit_of, kind="stable")
        ids, starts = np.unique(self.fruit_of[order], return_index=True)
        return {int(i): group for i, group in zip(ids, np.split(order, starts[1:]))}


def _typical_sides(tracks: SequenceTracks) -> np.ndarray:
    sides = []
    for track in tracks.tracks:
        longer = np.maximum(track.boxes[:, 2] - track.boxes[:, 0], track.boxes[:, 3] - track.boxes[:, 1])
        sides.append(float(np.quantile(longer, SIZE_QUANTILE)))
    return np.array(sides, dtype=np.float64)


def _together_ratios(tracks: SequenceTracks) -> tuple[np.ndarray, np.ndarray]:
    """``(m, 2)`` track index pairs seen in one frame, and for each the largest over their shared frames
    of the box around both over the fruit's size (the larger typical side): at most ``together_extent``,
    they fit one fruit in every frame they share; above it, they are two things."""
    sides = _typical_sides(tracks)
    n = len(tracks.tracks)
    index = np.concatenate([np.full(len(t.frames), i) for i, t in enumerate(tracks.tracks)]) if n else np.zeros(0, int)
    frames = np.concatenate([t.frames for t in tracks.tracks]) if n else np.zeros(0, int)
    boxes = np.concatenate([t.boxes for t in tracks.tracks]) if n else np.zeros((0, 4))
    order = np.argsort(frames, kind="stable")
    index, frames, boxes = index[order], frames[order], boxes[order]
    keys, ratios = [], []
    for part in np.split(np.arange(len(frames)), np.flatnonzero(np.diff(frames)) + 1):
        if len(part) < 2:
            continue
        a, b = np.triu_indices(len(part), k=1)
        a, b = part[a], part[b]
        width = np.maximum(boxes[a, 2], boxes[b, 2]) - np.minimum(boxes[a, 0], boxes[b, 0])
        height = np.maximum(boxes[a, 3], boxes[b, 3]) - np.minimum(boxes[a, 1], boxes[b, 1])
        size = np.maximum(np.maximum(sides[index[a]], sides[index[b]]), 1e-9)
        keys.append(np.minimum(index[a], index[b]).astype(np.int64) * n + np.maximum(index[a], index[b]))
        ratios.append(np.maximum(width, height) / size)
    if not keys:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    pairs, inverse = np.unique(np.concatenate(keys), return_inverse=True)
    worst = np.zeros(len(pairs))
    np.maximum.at(worst, inverse, np.concatenate(ratios))
    return np.c_[pairs // n, pairs % n], worst


def _apart(landmarks: Landmarks, config: CorrectConfig) -> list[tuple[float, int, int]]:
    """(score, i, j) of track pairs never seen together that the duplicate rules call one fruit; lower
    scores are surer (the rejoin score in blob radii, the 3D distance in radii)."""
    found: dict[tuple[int, int], float] = {}
    row_of = {int(t): i for i, t in enumerate(landmarks.track_ids)}
    if config.duplicate_reprojection > 0:
        for (a, b), score in zip(landmarks.rejoin_pairs.tolist(), landmarks.rejoin_scores.tolist()):
            if score < config.duplicate_reprojection and a in row_of and b in row_of:
                pair = tuple(sorted((row_of[a], row_of[b])))
                found[pair] = min(found.get(pair, np.inf), score / config.duplicate_reprojection)
    placed = np.flatnonzero(landmarks.localized & np.isfinite(landmarks.radii))
    if config.duplicate_distance > 0 and len(placed) > 1:
        from scipy.spatial import cKDTree  # lazy: scipy is slow to import

        positions, radii = landmarks.positions_world[placed], landmarks.radii[placed]
        first, last = landmarks.first_frames[placed], landmarks.last_frames[placed]
        reach = config.duplicate_distance * float(radii.max())
        for a, b in cKDTree(positions).query_pairs(reach, output_type="ndarray").tolist():
            if not (last[a] < first[b] or last[b] < first[a]):
                continue
            limit = config.duplicate_distance * (radii[a] + radii[b]) / 2
            distance = float(np.linalg.norm(positions[a] - positions[b]))
            if distance < limit:
                pair = tuple(sorted((int(placed[a]), int(placed[b]))))
                found[pair] = min(found.get(pair, np.inf), distance / limit)
    return sorted((score, i, j) for (i, j), score in found.items())


REFIND_GAP_LIMIT = 12
"""The longest gap (frames) whose re-found candidates are measured once per tree; a longer
``refind_gap`` measures again."""


def _refound(candidates: RefindCandidates, max_gap: int, reach: float) -> list[tuple[float, int, int]]:
    """(score, i, j): the candidates within ``max_gap`` frames and ``reach`` radii, with blobs of one size
    (half to twice the area); the score is the distance over the reach."""
    if max_gap <= 0 or reach <= 0 or not len(candidates.pairs):
        return []
    ok = candidates.within(max_gap, reach) & (candidates.area_ratios >= 0.5) & (candidates.area_ratios <= 2.0)
    return [(float(d / reach), int(i), int(j)) for d, (i, j) in zip(candidates.reaches[ok], candidates.pairs[ok])]


class _Evidence:
    """What joins a tree's tracks, measured once per tree: the threshold changes only filter it."""

    def __init__(self, tracks: SequenceTracks):
        self.tracks = tracks
        self.together = _together_ratios(tracks)
        self.refind = refind_candidates(tracks, REFIND_GAP_LIMIT)

    def refind_within(self, gap: int) -> RefindCandidates:
        if gap > self.refind.max_gap:
            self.refind = refind_candidates(self.tracks, gap)
        return self.refind


_EVIDENCE: dict[int, _Evidence] = {}


def _evidence(tracks: SequenceTracks) -> _Evidence:
    held = _EVIDENCE.get(id(tracks))
    if held is None or held.tracks is not tracks:
        if len(_EVIDENCE) >= 64:
            _EVIDENCE.pop(next(iter(_EVIDENCE)))
        held = _EVIDENCE[id(tracks)] = _Evidence(tracks)
    return held


_MEMO: dict[tuple, tuple[SequenceTracks, Landmarks, FruitGroups]] = {}
MEMO_SIZE = 64
"""Groups kept for the last trees and settings seen: a threshold change that leaves the association's
own settings alone (track age, size, depth) re-counts without joining the tracks again."""


def associate(tracks: SequenceTracks, landmarks: Landmarks, config: CorrectConfig,
              source: Landmarks | None = None, fruit: FruitTracks | None = None) -> FruitGroups:
    """Group every track with the other tracks of its fruit (see the module docstring). ``landmarks``:
    one per track, in ``tracks.tracks`` order; ``source``: the cached landmarks they were taken from
    (what the memo knows a tree by), when they were reordered for the call; ``fruit``: the landmark-aided
    pass's tracks these are, whose bridged frames count towards a fruit's age with ``count_bridged``,
    and whose carried landmarks alone tell two fruit apart in 3D."""
    source = landmarks if source is None else source
    key = (id(tracks), id(source), config.duplicate_distance, config.duplicate_reprojection,
           config.together_extent, config.refind_gap, config.refind_reach, config.separate_distance, id(fruit))
    held = _MEMO.get(key)
    if held is not None and held[0] is tracks and held[1] is source:
        return held[2]
    groups = _associate(tracks, landmarks, config, fruit)
    if len(_MEMO) >= MEMO_SIZE:
        _MEMO.pop(next(iter(_MEMO)))
    _MEMO[key] = (tracks, source, groups)
    return groups


class _ApartIn3D:
    """Each group's place in 3D (its placed tracks' centres weighted by their frames, its largest
    radius), and the rule that two groups placed farther apart than ``factor`` x their two radii are
    two fruit (``separate_distance``; 0 = never)."""

    def __init__(self, landmarks: Landmarks, factor: float, trusted: np.ndarray | None = None):
        self.factor = factor
        placed = landmarks.localized & np.isfinite(landmarks.radii)
        if trusted is not None:  # the landmark-aided pass's carried landmarks: short tracks scatter in depth
            placed &= trusted
        frames = (landmarks.last_frames - landmarks.first_frames + 1).astype(np.float64)
        self.weight = np.where(placed, frames, 0.0)
        self.sum = np.where(placed[:, None], landmarks.positions_world * frames[:, None], 0.0)
        self.radius = np.where(placed, landmarks.radii, 0.0)

    def apart(self, a: int, b: int) -> bool:
        if self.factor <= 0 or self.weight[a] <= 0 or self.weight[b] <= 0:
            return False
        distance = float(np.linalg.norm(self.sum[a] / self.weight[a] - self.sum[b] / self.weight[b]))
        return distance > self.factor * (self.radius[a] + self.radius[b])

    def merge(self, into: int, other: int) -> None:
        self.weight[into] += self.weight[other]
        self.sum[into] += self.sum[other]
        self.radius[into] = max(self.radius[into], self.radius[other])


def _associate(tracks: SequenceTracks, landmarks: Landmarks, config: CorrectConfig,
               fruit: FruitTracks | None = None) -> FruitGroups:
    n = len(tracks.tracks)
    parent = np.arange(n)
    members: dict[int, list[int]] = {i: [i] for i in range(n)}
    evidence = _evidence(tracks)
    pairs, worst = evidence.together
    fits = worst <= config.together_extent if config.together_extent > 0 else np.zeros(len(pairs), bool)
    conflicts: dict[int, set[int]] = {}
    outside = np.zeros((0, 2), np.int64)  # blobs beside a carried fruit, outside its projected disc
    if fruit is not None and fruit.aided and len(fruit.apart_pairs):
        row_of = {t.track_id: i for i, t in enumerate(tracks.tracks)}
        outside = np.array([(row_of[a], row_of[b]) for a, b in fruit.apart_pairs.tolist()
                            if a in row_of and b in row_of], np.int64).reshape(-1, 2)
    for a, b in np.concatenate([pairs[~fits], outside]).tolist():
        conflicts.setdefault(a, set()).add(b)
        conflicts.setdefault(b, set()).add(a)

    trusted = fruit.carried if fruit is not None and fruit.aided and len(fruit.carried) == n else None
    apart_in_3d = _ApartIn3D(landmarks, config.separate_distance, trusted) if len(landmarks) == n else None

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = int(parent[i])
        return i

    def join(a: int, b: int) -> None:
        ra, rb = root(a), root(b)
        if ra == rb:
            return
        group_b = set(members[rb])
        if any(conflicts.get(m, set()) & group_b for m in members[ra]):
            return  # the two groups hold two things seen at once: they are two fruit
        if apart_in_3d is not None and apart_in_3d.apart(ra, rb):
            return
        if len(members[ra]) < len(members[rb]):
            ra, rb = rb, ra
        parent[rb] = ra
        members[ra].extend(members.pop(rb))
        if apart_in_3d is not None:
            apart_in_3d.merge(ra, rb)

    for k in np.argsort(worst[fits], kind="stable"):  # the tightest pieces first
        join(*pairs[fits][k].tolist())
    apart = _apart(landmarks, config) if len(landmarks) == n else []
    refound = _refound(evidence.refind_within(config.refind_gap), config.refind_gap, config.refind_reach)
    for _, a, b in sorted(apart + refound):
        join(a, b)
    frames = [track.frames for track in tracks.tracks]
    if fruit is not None and fruit.count_bridged and len(fruit.bridged_ids):
        frames = [np.concatenate([track.frames, fruit.bridged_of(track.track_id)]) for track in tracks.tracks]
    lengths = np.array([len(track.frames) for track in tracks.tracks], dtype=np.int64)
    fruit_of = np.zeros(n, dtype=np.int64)
    ages = np.zeros(n, dtype=np.int64)
    for group in members.values():
        representative = tracks.tracks[max(group, key=lambda i: (lengths[i], -i))].track_id
        age = len(np.unique(np.concatenate([frames[i] for i in group])))
        fruit_of[group] = representative
        ages[group] = age
    return FruitGroups(fruit_of=fruit_of, ages=ages)


def fruit_landmarks(landmarks: Landmarks, groups: FruitGroups, rows: np.ndarray) -> Landmarks:
    """``landmarks[rows]`` with each fruit's representative row standing for its whole fruit (centre and
    depth the frames-weighted mean of its placed tracks, size and radius the largest, its span the
    fruit's); the other rows as they are. Per fruit at once (it runs on every threshold change)."""
    picked = landmarks[rows]
    positions, depths = picked.positions_world.copy(), picked.depths.copy()
    sizes, radii = picked.sizes.copy(), picked.radii.copy()
    first, last = picked.first_frames.copy(), picked.last_frames.copy()
    fruit_ids, fruit = np.unique(groups.fruit_of, return_inverse=True)
    n_fruit = len(fruit_ids)
    members = np.bincount(fruit, minlength=n_fruit)
    span_first = np.full(n_fruit, np.iinfo(np.int64).max)
    span_last = np.full(n_fruit, np.iinfo(np.int64).min)
    np.minimum.at(span_first, fruit, landmarks.first_frames)
    np.maximum.at(span_last, fruit, landmarks.last_frames)
    placed = landmarks.localized & np.isfinite(landmarks.sizes)
    weights = np.where(placed, landmarks.last_frames - landmarks.first_frames + 1, 0).astype(np.float64)
    total = np.bincount(fruit, weights=weights, minlength=n_fruit)
    centre = np.stack([np.bincount(fruit[placed], weights=weights[placed] * landmarks.positions_world[placed, k],
                                   minlength=n_fruit) for k in range(3)], axis=1)
    depth = np.bincount(fruit[placed], weights=weights[placed] * landmarks.depths[placed], minlength=n_fruit)
    largest = np.full(n_fruit, -np.inf)
    np.maximum.at(largest, fruit[placed], landmarks.sizes[placed])
    widest = np.full(n_fruit, np.nan)
    np.fmax.at(widest, fruit[placed], landmarks.radii[placed])
    # the picked rows that stand for a fruit of two or more tracks
    at = np.flatnonzero(np.isin(picked.track_ids, fruit_ids))
    own = np.searchsorted(fruit_ids, picked.track_ids[at])
    keep = members[own] >= 2
    at, own = at[keep], own[keep]
    first[at], last[at] = span_first[own], span_last[own]
    with_place = total[own] > 0
    at, own = at[with_place], own[with_place]
    positions[at] = centre[own] / total[own, None]
    depths[at] = depth[own] / total[own]
    sizes[at] = largest[own]
    radii[at] = widest[own]
    return Landmarks(track_ids=picked.track_ids, positions_world=positions, depths=depths, radii=radii, sizes=sizes,
                     first_frames=first, last_frames=last, rejoin_pairs=picked.rejoin_pairs,
                     rejoin_scores=picked.rejoin_scores)
