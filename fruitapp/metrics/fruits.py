"""A count judged fruit by fruit against a renderer's truth: which true fruit were counted once,
which twice (and whether the second count was seen beside the first, a fruit cut in two, or later,
a fruit lost and found again), which counted things are no fruit of the truth, and why each missed
fruit was missed.

Every observation of a track is matched to the truth box (``gt/mot_gt.txt``) it fits best in its
frame: IoU of at least ``MIN_IOU``, or the observation's box lying mostly inside the truth box (a
fruit cut by a leaf shows as a piece of its box). A track, and a counted fruit made of several
tracks, is the true fruit most of its observations match. This module knows nothing of how the
count was made: it reads, per track, its observations and its fate (counted as fruit N, merged into
N, rejected by a rule, too short).

Given the truth's visibility column, the true fruit are also classed by the most of them ever seen
(``SEEN_CLASSES``): whether the misses are fruit a person sees at a glance or fruit always mostly
behind leaves tells a counting fault from a detector's limit.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field

import numpy as np

from ..core.types import Fate, SequenceTracks, TrackFate, TruthFruit, fruit_fate

MIN_IOU = 0.3
MIN_INSIDE = 0.6
"""An observation whose box lies this much inside a truth box matches it, whatever the IoU."""

SEEN_CLASSES = (("under 50%", 0.5), ("50-70%", 0.7), ("70-90%", 0.9), ("90% or more", np.inf))
"""(label, upper bound) of the classes of a true fruit's largest visible share over its frames."""

@dataclass
class FruitErrors:
    """The breakdown of one count (or a sum of several, with ``+``)."""

    truth: int = 0
    counted: int = 0
    distinct: int = 0
    """True fruit counted at least once."""
    extra_together: int = 0
    """Second counts of a fruit seen in the same frames as its first (a fruit cut in two)."""
    extra_apart: int = 0
    """Second counts of a fruit seen only before or after its first (lost and found again)."""
    not_in_truth: int = 0
    """Counted target-row fruit that never show enough to be in the truth."""
    not_a_fruit: int = 0
    """Counted things that match no target-row fruit (the row behind, a decoy, a false blob)."""
    other_tree: int = 0
    """In a row: counted fruit of another tree of the row (or of one beyond its filmed ends)."""
    missed: dict[str, int] = field(default_factory=dict)
    """True fruit not counted, by cause: too_short, a rule's label, merged (into another fruit's count),
    never_tracked."""
    seen_truth: dict[str, int] = field(default_factory=dict)
    """True fruit per ``SEEN_CLASSES`` label (when the truth has visibilities)."""
    seen_counted: dict[str, int] = field(default_factory=dict)
    """Of them, the ones counted (at least once)."""

    @property
    def extra(self) -> int:
        return self.extra_together + self.extra_apart

    @property
    def missed_total(self) -> int:
        return sum(self.missed.values())

    def __add__(self, other: FruitErrors) -> FruitErrors:
        def summed(name: str) -> dict[str, int]:
            total = Counter(getattr(self, name))
            total.update(getattr(other, name))
            return dict(total)

        return FruitErrors(*(getattr(self, f) + getattr(other, f) for f in (
            "truth", "counted", "distinct", "extra_together", "extra_apart", "not_in_truth", "not_a_fruit", "other_tree")),
            missed=summed("missed"), seen_truth=summed("seen_truth"), seen_counted=summed("seen_counted"))

    def to_dict(self) -> dict:
        return {**asdict(self), "extra": self.extra, "missed_total": self.missed_total}


def _iou_and_inside(box: np.ndarray, truths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x1 = np.maximum(box[0], truths[:, 0])
    y1 = np.maximum(box[1], truths[:, 1])
    x2 = np.minimum(box[2], truths[:, 2])
    y2 = np.minimum(box[3], truths[:, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    own = max((box[2] - box[0]) * (box[3] - box[1]), 1e-9)
    theirs = (truths[:, 2] - truths[:, 0]) * (truths[:, 3] - truths[:, 1])
    return inter / np.maximum(own + theirs - inter, 1e-9), inter / own


def match_observations(tracks: SequenceTracks, mot: np.ndarray, frame_step: int = 1) -> dict[int, list[int]]:
    """Track id -> the truth id each of its observations matches (-1: none). ``mot``: MOTChallenge rows
    (1-based frame, id, left, top, width, height, ...); frame ``f`` of the tracks is MOT frame
    ``f * frame_step + 1``."""
    by_frame: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    if len(mot):
        for frame in np.unique(mot[:, 0]).astype(int):
            rows = mot[mot[:, 0] == frame]
            boxes = np.c_[rows[:, 2], rows[:, 3], rows[:, 2] + rows[:, 4], rows[:, 3] + rows[:, 5]]
            by_frame[frame] = (rows[:, 1].astype(int), boxes)
    found: dict[int, list[int]] = {}
    for track in tracks.tracks:
        ids = []
        for frame, box in zip(track.frames.tolist(), track.boxes):
            truth = by_frame.get(frame * frame_step + 1)
            if truth is None:
                ids.append(-1)
                continue
            iou, inside = _iou_and_inside(box, truth[1])
            score = np.where((iou >= MIN_IOU) | (inside >= MIN_INSIDE), iou + inside, 0.0)
            ids.append(int(truth[0][int(np.argmax(score))]) if score.max() > 0 else -1)
        found[track.track_id] = ids
    return found


def peak_visibility(mot: np.ndarray) -> dict[int, float]:
    """Truth id -> its largest visible share over its frames: the visibility column (the 9th) of the
    renderer's MOT truth; empty when the truth has none."""
    if mot.shape[1] < 9 or not len(mot):
        return {}
    peaks: dict[int, float] = {}
    for truth_id, visible in zip(mot[:, 1].astype(int).tolist(), mot[:, 8].tolist()):
        peaks[truth_id] = max(peaks.get(truth_id, 0.0), visible)
    return peaks


def seen_class(visible: float) -> str:
    """The ``SEEN_CLASSES`` label of a fruit whose largest visible share is ``visible``."""
    return next(label for label, upper in SEEN_CLASSES if visible < upper)


def _majority(ids: list[int]) -> int:
    """The truth id most observations match; -1 when most match none."""
    if not ids:
        return -1
    return Counter(ids).most_common(1)[0][0]


def fruit_errors(tracks: SequenceTracks, fates: Mapping[int, TrackFate], observations: Mapping[int, list[int]],
                 truth: Mapping[int, TruthFruit], tree: str | None = None,
                 visibility: Mapping[int, float] | None = None) -> FruitErrors:
    """The breakdown of one tree's count: ``fates`` per track id, ``observations`` from
    :func:`match_observations`, ``truth`` the renderer's objects by id; ``tree``: in a row, the tree
    counted (the others' fruit are ``other_tree``, and only its own are its truth); ``visibility``
    (:func:`peak_visibility`): the true fruit classed by the most of them ever seen as well."""
    truth = {i: f for i, f in truth.items()} if tree is None else \
        {i: (f if f.tree == tree else TruthFruit(f.id, f.row, f.kind, False, f.tree, other=f.in_truth))
         for i, f in truth.items()}
    by_id = {t.track_id: t for t in tracks.tracks}
    members: dict[int, list[int]] = {f.fruit: [] for f in fates.values() if f.fate is Fate.COUNTED}
    for track_id, fate in fates.items():
        if fate.fate in (Fate.COUNTED, Fate.MERGED) and fate.fruit in members:
            members[fate.fruit].append(track_id)
    errors = FruitErrors(truth=sum(1 for f in truth.values() if f.in_truth), counted=len(members))
    counted_as: dict[int, list[tuple[int, int]]] = {}  # truth id -> (first frame, last frame) of each count
    spans: dict[int, list[tuple[int, int]]] = {}
    for tracks_of in members.values():
        ids = [i for t in tracks_of for i in observations.get(t, [])]
        owner = _majority(ids)
        frames = [(by_id[t].first_frame, by_id[t].last_frame) for t in tracks_of]
        target = truth.get(owner)
        if target is None or target.row != "target" or target.kind != "fruit":
            errors.not_a_fruit += 1
        elif target.other:
            errors.other_tree += 1
        elif not target.in_truth:
            errors.not_in_truth += 1
        else:
            counted_as.setdefault(owner, []).append((min(a for a, _ in frames), max(b for _, b in frames)))
            spans.setdefault(owner, []).extend(frames)
    for counts in counted_as.values():
        errors.distinct += 1
        counts.sort()
        first = counts[0]
        for start, end in counts[1:]:
            if start <= first[1] and end >= first[0]:
                errors.extra_together += 1
            else:
                errors.extra_apart += 1
    fate_of_truth: dict[int, list[Fate]] = {}
    for track_id, fate in fates.items():
        owner = _majority(observations.get(track_id, []))
        if owner >= 0:
            status = fruit_fate(fates, fate)
            if status in (Fate.COUNTED, Fate.MERGED):
                status = Fate.MERGED  # its fruit's count belongs to another true fruit (else it was counted)
            fate_of_truth.setdefault(owner, []).append(status)
    missed: Counter = Counter()
    for fruit in truth.values():
        if not fruit.in_truth or fruit.id in counted_as:
            continue
        statuses = fate_of_truth.get(fruit.id, [])
        rules = [s for s in statuses if s not in (Fate.TOO_SHORT, Fate.MERGED)]
        cause = rules[0] if rules else Fate.MERGED if Fate.MERGED in statuses else Fate.TOO_SHORT if statuses else None
        missed[cause.key if cause is not None else "never_tracked"] += 1
    errors.missed = dict(missed)
    if visibility:
        seen_truth, seen_counted = Counter(), Counter()
        for fruit in truth.values():
            if fruit.in_truth:
                label = seen_class(visibility.get(fruit.id, 0.0))
                seen_truth[label] += 1
                seen_counted[label] += fruit.id in counted_as
        errors.seen_truth, errors.seen_counted = dict(seen_truth), dict(seen_counted)
    return errors
