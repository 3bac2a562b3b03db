"""Fruit, not tracks: the tracks of one fruit joined (count.fruits), counted once by their joint age,
and the per-fruit error breakdown (metrics.fruits) that judges a count against a renderer's truth."""

from __future__ import annotations

import numpy as np

from fruitapp.core.config import CorrectConfig
from fruitapp.core.types import Fate, Landmarks, Reason, SequenceTracks, Track, TrackFate, TreeResult, TruthFruit
from fruitapp.count.counting import TreeView, correct_counted, track_fates
from fruitapp.count.fruits import FruitGroups, associate, fruit_landmarks
from fruitapp.metrics.fruits import fruit_errors, match_observations, peak_visibility, seen_class


def _track(track_id: int, frames, boxes) -> Track:
    boxes = np.array(boxes, np.float64).reshape(-1, 4)
    frames = list(frames)
    if len(boxes) == 1:
        boxes = np.repeat(boxes, len(frames), axis=0)
    centres = np.c_[(boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2]
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    return Track(track_id, frames, [0] * len(frames), centres, boxes, areas)


def _landmarks(tracks: list[Track], positions) -> Landmarks:
    n = len(tracks)
    positions = np.array(positions, np.float64)
    return Landmarks(track_ids=[t.track_id for t in tracks], positions_world=positions, depths=positions[:, 2],
                     radii=np.full(n, 0.04), sizes=np.ones(n), first_frames=[t.first_frame for t in tracks],
                     last_frames=[t.last_frame for t in tracks], rejoin_pairs=np.zeros((0, 2), int),
                     rejoin_scores=np.zeros(0))


def test_two_pieces_of_one_fruit_are_one_fruit_and_two_fruit_side_by_side_are_two():
    whole = _track(0, range(0, 10), [100, 100, 120, 120])  # the fruit's full view: 20 px
    left = _track(1, range(10, 16), [100, 100, 109, 120])  # a leaf cuts it in two from frame 10
    right = _track(2, range(10, 16), [112, 100, 120, 120])
    beside = _track(3, range(10, 16), [121, 100, 141, 120])  # another fruit touching it
    tracks = SequenceTracks((whole, left, right, beside), 16, 10.0)
    nowhere = [[np.nan] * 3] * 4
    groups = associate(tracks, _landmarks(list(tracks.tracks), nowhere), CorrectConfig(together_extent=1.25))
    assert groups.fruit_of[1] == groups.fruit_of[2] != groups.fruit_of[3]
    assert groups.ages[1] == 6
    apart = associate(tracks, _landmarks(list(tracks.tracks), nowhere), CorrectConfig(together_extent=0.0))
    assert len(set(apart.fruit_of.tolist())) == 4


def test_a_fruit_lost_and_found_is_counted_once_by_its_joint_age():
    first = _track(0, range(0, 4), [100, 100, 120, 120])
    again = _track(1, range(6, 10), [150, 100, 170, 120])
    other = _track(2, range(6, 10), [300, 100, 320, 120])
    tracks = SequenceTracks((first, again, other), 10, 10.0)
    landmarks = _landmarks(list(tracks.tracks), [[0, 0, 2], [0.01, 0, 2], [0.5, 0, 2]])
    correct = CorrectConfig(track_age=6, duplicate_reprojection=0.0)
    _, correction = correct_counted(tracks, landmarks, correct)
    # each track alone is too short (4 frames); the fruit of the first two was seen in 8
    assert sorted(correction.track_ids.tolist()) == [0, 1]
    assert int(correction.fruit.sum()) == 1
    merged = correction.reasons == Reason.MERGED
    assert merged.sum() == 1 and correction.duplicate_of[merged][0] in (0, 1)
    fates = track_fates(tracks, TreeView(TreeResult("t", 0, 0, sfm_mode="fruit"), correction, 6))
    assert sorted(f.fate.key for f in fates.values()) == ["counted", "merged", "too_short"]
    # the paper's rules count tracks: none of them is old enough
    _, paper = correct_counted(tracks, landmarks, CorrectConfig(track_age=6, merge_tracks=False))
    assert len(paper) == 0


def test_a_chain_of_near_tracks_never_joins_two_fruit_seen_at_once():
    a = _track(0, range(0, 5), [100, 100, 120, 120])
    b = _track(1, range(0, 5), [200, 100, 220, 120])  # seen with a: two fruit
    c = _track(2, range(7, 12), [150, 100, 170, 120])  # found later, near both in 3D
    tracks = SequenceTracks((a, b, c), 12, 10.0)
    landmarks = _landmarks(list(tracks.tracks), [[0, 0, 2], [0.06, 0, 2], [0.03, 0, 2]])
    groups = associate(tracks, landmarks, CorrectConfig(duplicate_distance=2.0, duplicate_reprojection=0.0))
    assert groups.fruit_of[0] != groups.fruit_of[1]
    assert groups.fruit_of[2] in (groups.fruit_of[0], groups.fruit_of[1])


def test_pieces_the_image_would_join_stay_two_fruit_when_3d_places_them_apart():
    whole = _track(0, range(0, 10), [100, 100, 120, 120])
    left = _track(1, range(10, 16), [100, 100, 109, 120])  # in the image: two pieces of one fruit
    right = _track(2, range(10, 16), [112, 100, 120, 120])
    tracks = SequenceTracks((whole, left, right), 16, 10.0)
    # radii 0.04: the right piece's landmark lies 0.2 from the others, 2.5 times their two radii
    landmarks = _landmarks(list(tracks.tracks), [[0, 0, 2], [0.005, 0, 2], [0.2, 0, 2]])
    joined = associate(tracks, landmarks, CorrectConfig(together_extent=1.25, separate_distance=0.0))
    assert joined.fruit_of[1] == joined.fruit_of[2]
    kept = associate(tracks, landmarks, CorrectConfig(together_extent=1.25, separate_distance=2.0))
    assert kept.fruit_of[1] != kept.fruit_of[2]
    assert kept.fruit_of[1] == kept.fruit_of[0]  # the pieces that share a place are still one fruit
    close = associate(tracks, landmarks, CorrectConfig(together_extent=1.25, separate_distance=3.0))
    assert close.fruit_of[1] == close.fruit_of[2]  # within 3 x two radii: the image decides
    # a piece that could not be placed is left to the image rules
    unplaced = _landmarks(list(tracks.tracks), [[0, 0, 2], [0.005, 0, 2], [np.nan] * 3])
    assert associate(tracks, unplaced, CorrectConfig(together_extent=1.25, separate_distance=2.0)).fruit_of[2] \
        == joined.fruit_of[2]


def test_the_breakdown_tells_counted_twice_from_missed():
    # truth: fruit 1 and 2 in the truth, 3 a target fruit never visible enough, 9 of the row behind
    truth = {1: TruthFruit(1, "target", "fruit", True), 2: TruthFruit(2, "target", "fruit", True),
             3: TruthFruit(3, "target", "fruit", False), 4: TruthFruit(4, "target", "fruit", True),
             9: TruthFruit(9, "background", "fruit", False)}
    mot = np.array([[f + 1, 1, 100, 100, 20, 20] for f in range(10)] + [[f + 1, 2, 300, 100, 20, 20] for f in range(10)]
                   + [[f + 1, 3, 500, 100, 20, 20] for f in range(10)] + [[f + 1, 4, 700, 100, 20, 20] for f in range(3)],
                   np.float64)
    tracks = SequenceTracks((
        _track(0, range(0, 4), [100, 100, 120, 120]),   # fruit 1, counted
        _track(1, range(6, 10), [101, 100, 121, 120]),  # fruit 1 again, later: counted twice
        _track(2, range(0, 10), [300, 100, 310, 120]),  # half of fruit 2, counted
        _track(3, range(0, 10), [310, 100, 320, 120]),  # its other half, counted too: cut in two
        _track(4, range(0, 10), [500, 100, 520, 120]),  # fruit 3: not in the truth
        _track(5, range(0, 10), [900, 100, 920, 120]),  # nothing there
        _track(6, range(0, 2), [700, 100, 720, 120]),   # fruit 4, too short
    ), 10, 10.0)
    fates = {0: TrackFate(0, Fate.COUNTED), 1: TrackFate(1, Fate.COUNTED), 2: TrackFate(2, Fate.COUNTED),
             3: TrackFate(3, Fate.COUNTED), 4: TrackFate(4, Fate.COUNTED), 5: TrackFate(5, Fate.COUNTED), 6: TrackFate(6, Fate.TOO_SHORT)}
    found = fruit_errors(tracks, fates, match_observations(tracks, mot), truth)
    assert (found.truth, found.counted, found.distinct) == (3, 6, 2)
    assert (found.extra_together, found.extra_apart, found.not_in_truth, found.not_a_fruit) == (1, 1, 1, 1)
    assert found.missed == {"too_short": 1}
    # the two halves merged into one fruit: counted once
    fates[3] = TrackFate(3, Fate.MERGED, duplicate_of=2)
    assert fruit_errors(tracks, fates, match_observations(tracks, mot), truth).extra_together == 0


def test_the_breakdown_classes_true_fruit_by_the_most_of_them_ever_seen():
    truth = {1: TruthFruit(1, "target", "fruit", True), 2: TruthFruit(2, "target", "fruit", True),
             3: TruthFruit(3, "target", "fruit", True)}
    # visibility (the 9th column): fruit 1 seen whole at its best, 2 at most 40%, 3 at most 60%
    mot = np.array([[f + 1, 1, 100, 100, 20, 20, 1, 1, 0.5 + 0.05 * f] for f in range(10)]
                   + [[f + 1, 2, 300, 100, 20, 20, 1, 1, 0.4] for f in range(10)]
                   + [[f + 1, 3, 500, 100, 20, 20, 1, 1, 0.6 - 0.05 * f] for f in range(10)], np.float64)
    assert peak_visibility(mot) == {1: 0.95, 2: 0.4, 3: 0.6}
    assert peak_visibility(mot[:, :6]) == {}
    assert [seen_class(v) for v in (0.3, 0.5, 0.69, 0.7, 0.95, 1.0)] == [
        "under 50%", "50-70%", "50-70%", "70-90%", "90% or more", "90% or more"]
    tracks = SequenceTracks((_track(0, range(10), [100, 100, 120, 120]), _track(1, range(10), [500, 100, 520, 120])),
                            10, 10.0)
    fates = {0: TrackFate(0, Fate.COUNTED), 1: TrackFate(1, Fate.TOO_SHORT)}
    found = fruit_errors(tracks, fates, match_observations(tracks, mot), truth, visibility=peak_visibility(mot))
    assert found.seen_truth == {"90% or more": 1, "under 50%": 1, "50-70%": 1}
    assert found.seen_counted == {"90% or more": 1, "under 50%": 0, "50-70%": 0}
    both = found + found
    assert both.seen_truth["under 50%"] == 2 and both.seen_counted["90% or more"] == 2
    assert fruit_errors(tracks, fates, match_observations(tracks, mot), truth).seen_truth == {}


def _fruit_landmarks_one_by_one(landmarks: Landmarks, groups: FruitGroups, rows: np.ndarray) -> Landmarks:
    """What ``fruit_landmarks`` computes, fruit by fruit as its docstring says it (the oracle)."""
    picked = landmarks[rows]
    positions, depths = picked.positions_world.copy(), picked.depths.copy()
    sizes, radii = picked.sizes.copy(), picked.radii.copy()
    first, last = picked.first_frames.copy(), picked.last_frames.copy()
    for representative, group in groups.members().items():
        at = np.flatnonzero(picked.track_ids == representative)
        if len(group) < 2 or not len(at):
            continue
        first[at], last[at] = landmarks.first_frames[group].min(), landmarks.last_frames[group].max()
        placed = group[landmarks.localized[group] & np.isfinite(landmarks.sizes[group])]
        if not len(placed):
            continue
        weights = (landmarks.last_frames[placed] - landmarks.first_frames[placed] + 1).astype(np.float64)
        positions[at] = np.average(landmarks.positions_world[placed], axis=0, weights=weights)
        depths[at] = np.average(landmarks.depths[placed], weights=weights)
        sizes[at] = landmarks.sizes[placed].max()
        radii[at] = np.nanmax(landmarks.radii[placed]) if np.isfinite(landmarks.radii[placed]).any() else np.nan
    return Landmarks(track_ids=picked.track_ids, positions_world=positions, depths=depths, radii=radii, sizes=sizes,
                     first_frames=first, last_frames=last, rejoin_pairs=picked.rejoin_pairs,
                     rejoin_scores=picked.rejoin_scores)


def test_a_fruits_landmark_is_the_mean_of_its_placed_tracks_whatever_the_grouping():
    rng = np.random.default_rng(3)
    for trial in range(40):
        n = int(rng.integers(1, 60))
        ids = rng.permutation(1000)[:n] + 1
        first = rng.integers(0, 50, n)
        positions = rng.normal(size=(n, 3))
        unplaced = rng.random(n) < 0.2
        positions[unplaced] = np.nan
        sizes = np.where(unplaced | (rng.random(n) < 0.1), np.nan, rng.random(n))
        radii = np.where(unplaced | (rng.random(n) < 0.1), np.nan, rng.random(n))
        landmarks = Landmarks(track_ids=ids, positions_world=positions, depths=positions[:, 2] + 3, radii=radii,
                              sizes=sizes, first_frames=first, last_frames=first + rng.integers(0, 20, n),
                              rejoin_pairs=np.zeros((0, 2), int), rejoin_scores=np.zeros(0))
        fruit_of = ids[rng.integers(0, max(1, n // 3), n)]  # a few fruit, each of a few tracks
        fruit_of[np.isin(ids, fruit_of)] = ids[np.isin(ids, fruit_of)]  # a representative stands for itself
        groups = FruitGroups(fruit_of=fruit_of, ages=np.zeros(n, int))
        rows = np.flatnonzero(rng.random(n) < 0.7)
        got, expected = fruit_landmarks(landmarks, groups, rows), _fruit_landmarks_one_by_one(landmarks, groups, rows)
        for name in ("track_ids", "positions_world", "depths", "radii", "sizes", "first_frames", "last_frames"):
            np.testing.assert_allclose(getattr(got, name), getattr(expected, name), rtol=1e-12, err_msg=f"{trial} {name}")
