"""The count correction rules, landmark placement and fruit-focused images, on hand-made inputs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fruitapp.core.config import CorrectConfig, SfmConfig
from fruitapp.core.types import CameraIntrinsics, Landmarks, SequenceTracks, Track
from fruitapp.count.correct import correct, reference_depth
from fruitapp.sfm.colmap import SfmResult
from fruitapp.sfm.fruitfocus import fruit_focused
from fruitapp.sfm.landmarks import localize, robust_mean, triangulate


def _landmarks(depths, sizes, positions=None, radii=None, spans=None) -> Landmarks:
    n = len(depths)
    positions = np.column_stack([np.arange(n) * 1.0, np.zeros(n), depths]) if positions is None else positions
    spans = [(i * 10, i * 10 + 5) for i in range(n)] if spans is None else spans
    return Landmarks(track_ids=np.arange(n) + 100, positions_world=positions, depths=depths,
                     radii=np.full(n, 0.05) if radii is None else radii, sizes=sizes,
                     first_frames=[a for a, _ in spans], last_frames=[b for _, b in spans],
                     rejoin_pairs=np.zeros((0, 2)), rejoin_scores=np.zeros(0))


def test_size_rule_rejects_outside_half_to_four_times_the_mean():
    sizes = np.array([1.0] * 8 + [0.2, 9.0])
    out = correct(_landmarks(np.full(10, 2.0), sizes), CorrectConfig())
    mean = sizes.mean()
    assert out.relative_sizes == pytest.approx(sizes / mean)
    assert out.reason_labels()[-2:] == ["size_small", "size_large"]
    assert out.rejected_counts() == {"size_small": 1, "size_large": 1, "depth": 0, "duplicate": 0, "merged": 0}
    assert out.kept.sum() == 8


def test_paper_depth_rule_uses_the_mean_and_fails_when_the_row_behind_is_as_big():
    few_behind = np.array([2.0] * 9 + [5.0])
    out = correct(_landmarks(few_behind, np.ones(10)), CorrectConfig(depth_rule="paper"))
    assert out.reason_labels()[-1] == "depth" and out.kept.sum() == 9
    # half the fruit from the row behind: the mean (3.5) moves back, 1.5 x mean = 5.25 keeps them all
    half_behind = np.array([2.0] * 5 + [5.0] * 5)
    paper = correct(_landmarks(half_behind, np.ones(10)), CorrectConfig(depth_rule="paper"))
    assert paper.kept.sum() == 10
    robust = correct(_landmarks(half_behind, np.ones(10)), CorrectConfig(depth_rule="near_cluster"))
    assert robust.kept.sum() == 5 and set(robust.reason_labels()[5:]) == {"depth"}


def test_near_cluster_reference():
    rng = np.random.default_rng(0)
    near, far = rng.normal(2.0, 0.15, 30), rng.normal(5.0, 0.3, 40)
    assert reference_depth(np.concatenate([near, far]), "near_cluster") == pytest.approx(2.0, rel=0.08)
    # one row only: no split, the median
    assert reference_depth(near, "near_cluster") == pytest.approx(np.median(near), rel=0.02)
    assert np.isnan(reference_depth(np.array([np.nan]), "paper"))
    with pytest.raises(ValueError, match="depth_rule"):
        reference_depth(near, "bogus")


def test_size_is_judged_among_the_near_row_only():
    # blobs of the far row are bloated: their sizes would double the mean and make near fruit look small
    depths = np.array([2.0] * 6 + [5.0] * 6)
    sizes = np.array([1.0, 0.9, 1.1, 1.0, 0.95, 1.05] + [4.0] * 6)
    out = correct(_landmarks(depths, sizes), CorrectConfig(depth_rule="near_cluster"))
    assert out.reason_labels() == ["kept"] * 6 + ["depth"] * 6


def test_duplicates_are_close_in_3d_and_apart_in_time():
    positions = np.array([[0.0, 0, 2], [0.03, 0, 2], [0.0, 0.5, 2], [0.02, 0.5, 2]])
    spans = [(0, 5), (9, 14), (0, 5), (3, 8)]  # the last pair was seen together: two fruit
    out = correct(_landmarks(np.full(4, 2.0), np.ones(4), positions=positions, spans=spans), CorrectConfig())
    assert out.reason_labels() == ["kept", "duplicate_of 100", "kept", "kept"]
    none = correct(_landmarks(np.full(4, 2.0), np.ones(4), positions=positions, spans=spans),
                   CorrectConfig(duplicate_distance=0))
    assert none.kept.sum() == 4


def test_unlocalized_fruit_are_kept():
    lm = _landmarks(np.array([2.0, np.nan, 2.0]), np.array([1.0, np.nan, 1.0]))
    out = correct(lm, CorrectConfig())
    assert out.reason_labels()[1] == "unlocalized" and out.kept.tolist() == [True, True, True]
    empty = correct(_landmarks(np.zeros(0), np.zeros(0)), CorrectConfig())
    assert len(empty) == 0


def _sfm_two_views():
    camera = CameraIntrinsics(width=640, height=480, fx=500, fy=500, cx=320, cy=240)
    poses = np.array([np.hstack([np.eye(3), [[-x], [0], [0]]]) for x in (0.0, 0.2, 0.4)])
    return camera, poses


def test_landmark_from_points_on_the_fruit_and_from_triangulation():
    camera, poses = _sfm_two_views()
    fruit = np.array([0.2, 0.1, 2.0])
    rng = np.random.default_rng(1)
    surface = fruit + rng.normal(0, 0.01, (20, 3))
    behind = np.array([[0.2, 0.1, 6.0]])  # a leaf far behind, seen through the box
    points = np.vstack([surface, behind])
    names = ["a.png", "b.png", "c.png"]
    observations, centres, boxes = {}, [], []
    for name, pose in zip(names, poses):
        cam = points @ pose[:, :3].T + pose[:, 3]
        xy = cam[:, :2] / cam[:, 2:] * 500 + [320, 240]
        observations[name] = (xy, np.arange(len(points)))
        c = (pose[:, :3] @ fruit + pose[:, 3])
        centre = c[:2] / c[2] * 500 + [320, 240]
        centres.append(centre)
        boxes.append([*(centre - 10), *(centre + 10)])
    sfm = SfmResult(names, np.ones(3, bool), poses, points, np.zeros(len(points)), observations, 1, 0.2, "fruit")
    track = Track(0, frames=[0, 1, 2], detection_indices=[0, 0, 0], centers=np.array(centres),
                  boxes=np.array(boxes), areas=np.full(3, 314.0))
    tracks = SequenceTracks((track,), num_frames=3, frames_in_view=9)
    lm = localize(tracks, sfm, camera)
    assert np.allclose(lm.positions_world[0], fruit, atol=0.01)
    assert lm.depths[0] == pytest.approx(2.0, abs=0.01)
    assert lm.sizes[0] == pytest.approx(314.0 * 4.0, rel=0.02)
    assert lm.radii[0] == pytest.approx(np.sqrt(314 / np.pi) * 2 / 500, rel=0.02)
    # half hidden by a leaf in two of its three frames: the size is its unhidden view's, not the mean's
    hidden = dataclasses.replace(track, areas=np.array([157.0, 314.0, 157.0]))
    lm = localize(SequenceTracks((hidden,), num_frames=3, frames_in_view=9), sfm, camera)
    assert lm.sizes[0] == pytest.approx(np.percentile([157, 314, 157], 90) * 4.0, rel=0.02)
    assert lm.sizes[0] > 0.9 * 314.0 * 4.0
    # no SfM points on it: triangulated from the centres
    bare = SfmResult(names, np.ones(3, bool), poses, np.zeros((0, 3)), np.zeros(0), {}, 1, 0.2, "fruit")
    assert np.allclose(localize(tracks, bare, camera).positions_world[0], fruit, atol=1e-6)
    # seen from one registered frame only: unlocalized
    one = SfmResult(names, np.array([True, False, False]), poses, np.zeros((0, 3)), np.zeros(0), {}, 1, 0.2, "fruit")
    assert not localize(tracks, one, camera).localized[0]
    assert triangulate(np.array(centres[:1]), poses[:1], camera) is None
    assert np.allclose(robust_mean(points), fruit, atol=0.01)


def test_fruit_focused_image_keeps_boxes_with_margin_and_fills_the_rest():
    rng = np.random.default_rng(2)
    image = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    background = np.array([40.0, 90.0, 60.0])
    out = fruit_focused(image, np.array([[50.0, 40, 70, 60]]), background, SfmConfig(margin_px=10, blur_px=5))
    assert np.array_equal(out[35:65, 45:75], image[35:65, 45:75])          # box + margin, well inside
    assert np.all(out[:20] == background.astype(np.uint8))                  # far from any fruit
    edge = out[50, 38:42].astype(float)                                      # blended across the edge
    assert edge.std() > 0


def _track_of(track_id: int, point: np.ndarray, frames, camera, poses, radius_px: float = 10.0) -> Track:
    cam = np.einsum("kij,j->ki", poses[frames, :, :3], point) + poses[frames, :, 3]
    centres = np.stack([camera.fx * cam[:, 0] / cam[:, 2] + camera.cx, camera.fy * cam[:, 1] / cam[:, 2] + camera.cy], 1)
    boxes = np.hstack([centres - radius_px, centres + radius_px])
    return Track(track_id, np.array(frames), np.zeros(len(frames), np.int64), centres, boxes,
                 np.full(len(frames), np.pi * radius_px ** 2))


def test_two_tracks_of_one_fruit_are_rejoin_candidates_and_two_neighbours_are_not():
    from fruitapp.sfm.landmarks import joint_fit, rejoin_candidates

    camera = CameraIntrinsics(width=640, height=480, fx=500, fy=500, cx=320, cy=240)
    poses = np.array([np.hstack([np.eye(3), [[-0.05 * k], [0], [0]]]) for k in range(12)])
    sfm = SfmResult([f"{k}.png" for k in range(12)], np.ones(12, bool), poses, np.zeros((0, 3)), np.zeros(0), {},
                    1, 0.2, "fruit")
    fruit, neighbour = np.array([0.2, 0.1, 2.0]), np.array([0.3, 0.1, 2.0])  # the next fruit, 10 cm along the row
    before = _track_of(0, fruit, [0, 1, 2, 3], camera, poses)
    again = _track_of(1, fruit, [7, 8, 9], camera, poses)
    other = _track_of(2, neighbour, [7, 8, 9], camera, poses)
    score, point = joint_fit(before, again, sfm, camera)
    assert score < 0.05 and np.linalg.norm(point - fruit) < 0.01
    # On a straight pass at constant speed a point far deeper explains both neighbours' centres...
    score, point = joint_fit(before, other, sfm, camera)
    assert point[2] > 2.5
    # ...so candidates must also lie near both landmarks: the neighbour is not one.
    tracks = SequenceTracks((before, again, other), num_frames=12, frames_in_view=6.0)
    pairs, scores = rejoin_candidates(tracks, sfm, camera, np.array([fruit, fruit + [0, 0, 0.05], neighbour]),
                                      np.full(3, 0.04))
    assert pairs.tolist() == [[0, 1]] and scores[0] < 0.05


def test_a_fruit_found_again_is_a_rejoin_candidate_where_the_image_says_though_its_landmarks_scatter():
    from fruitapp.sfm.landmarks import rejoin_candidates

    camera = CameraIntrinsics(width=640, height=480, fx=500, fy=500, cx=320, cy=240)
    poses = np.array([np.hstack([np.eye(3), [[-0.05 * k], [0], [0]]]) for k in range(12)])
    sfm = SfmResult([f"{k}.png" for k in range(12)], np.ones(12, bool), poses, np.zeros((0, 3)), np.zeros(0), {},
                    1, 0.2, "fruit")
    fruit, neighbour = np.array([0.2, 0.1, 2.0]), np.array([0.3, 0.1, 2.0])
    tracks = SequenceTracks((_track_of(0, fruit, [0, 1, 2, 3], camera, poses), _track_of(1, fruit, [7, 8, 9], camera, poses),
                             _track_of(2, neighbour, [7, 8, 9], camera, poses)), num_frames=12, frames_in_view=6.0)
    # the second track's landmark 10 radii too deep: too far to be tried in 3D, but it starts where
    # the first one's fruit would be, and its blob centres meet the first one's in one point
    scattered = np.array([fruit, fruit + [0, 0, 0.4], neighbour])
    pairs, scores = rejoin_candidates(tracks, sfm, camera, scattered, np.full(3, 0.04))
    assert pairs.tolist() == [[0, 1]] and scores[0] < 0.05
    # without the image's word (the fruit found again far from where it was going) it is not tried
    far = SequenceTracks((tracks.tracks[0], _track_of(1, fruit + [0, 0.3, 0], [7, 8, 9], camera, poses)), 12, 6.0)
    assert rejoin_candidates(far, sfm, camera, scattered[:2], np.full(2, 0.04))[0].tolist() == []


def test_rejoined_tracks_are_duplicates_even_when_their_3d_centres_scatter():
    lm = _landmarks([2.0, 2.1, 2.0], [1.0, 1.0, 1.0], positions=[[0, 0, 2], [0, 0, 2.5], [1, 0, 2]],
                    radii=[0.04] * 3, spans=[(0, 3), (6, 9), (10, 12)])
    lm = Landmarks(**{name: getattr(lm, name) for name in Landmarks.FIELDS},
                   rejoin_pairs=[[lm.track_ids[0], lm.track_ids[1]], [lm.track_ids[0], lm.track_ids[2]]],
                   rejoin_scores=[0.1, 0.6])
    merged = correct(lm, CorrectConfig(duplicate_reprojection=0.25))
    assert merged.reason_labels() == ["kept", f"duplicate_of {lm.track_ids[0]}", "kept"]
    assert correct(lm, CorrectConfig(duplicate_reprojection=0)).reason_labels() == ["kept"] * 3
    subset = lm[np.array([0, 1])]   # pairs are named by track id: a subset keeps them
    assert correct(subset, CorrectConfig()).reason_labels() == ["kept", f"duplicate_of {lm.track_ids[0]}"]
    again = Landmarks.from_arrays(lm.to_arrays())
    assert np.array_equal(again.rejoin_pairs, lm.rejoin_pairs) and np.allclose(again.rejoin_scores, [0.1, 0.6])
