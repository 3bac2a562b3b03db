"""The landmark-aided pass (sfm/aided.py) on a scene built by hand: a camera sliding along x past
fruit at known 3D places, detections their exact projections, and 2D tracks broken or switched the
ways the 2D tracker breaks them."""

from __future__ import annotations

import numpy as np
import pytest

from fruitapp.core.config import CorrectConfig, FruitConfig
from fruitapp.core.types import CameraIntrinsics, Detections, FruitTracks, SequenceDetections, SequenceTracks, Track
from fruitapp.count.counting import correct_counted, fruit_tracks
from fruitapp.sfm.aided import aided_tracks, carriers, project
from fruitapp.sfm.colmap import SfmResult
from fruitapp.sfm.landmarks import localize

CAMERA = CameraIntrinsics(width=640, height=480, fx=500.0, fy=500.0, cx=320.0, cy=240.0)
FRAMES = 16
RADIUS = 0.04  # m


def poses() -> np.ndarray:
    """A camera moving 5 cm a frame along x, looking along z."""
    out = np.zeros((FRAMES, 3, 4))
    for k in range(FRAMES):
        out[k, :, :3] = np.eye(3)
        out[k, :, 3] = [-0.05 * k, 0.0, 0.0]
    return out


def scene(fruit: np.ndarray, missing: set[tuple[int, int]] = frozenset()):
    """Detections of ``fruit`` (n, 3) in every frame where they project inside the image, but for
    ``missing`` (frame, fruit) pairs; returns the detections and, per frame, which fruit each row is."""
    cam_from_world = poses()
    frames, which = [], []
    for k in range(FRAMES):
        uv, z = project(fruit, cam_from_world[k], CAMERA)
        rows = [i for i in range(len(fruit)) if (k, i) not in missing and 0 <= uv[i, 0] < CAMERA.width]
        r = RADIUS * CAMERA.fx / z[rows]
        centres = uv[rows]
        boxes = np.c_[centres - r[:, None], centres + r[:, None]]
        frames.append(Detections(boxes=boxes.reshape(-1, 4), centers=centres.reshape(-1, 2),
                                 areas=np.pi * r ** 2, scores=np.full(len(rows), 0.9, np.float32)))
        which.append(rows)
    detections = SequenceDetections(frame_names=tuple(f"f{k:03d}.png" for k in range(FRAMES)),
                                    image_size=(CAMERA.width, CAMERA.height), frames=tuple(frames))
    sfm = SfmResult([f"f{k:03d}.png" for k in range(FRAMES)], np.ones(FRAMES, bool), cam_from_world,
                    np.zeros((0, 3)), np.zeros(0), {}, 1, 0.2, "fruit")
    return detections, which, sfm


def track_of(track_id: int, detections: SequenceDetections, which: list[list[int]], fruit: int,
             frames: range) -> Track:
    """The 2D track following ``fruit`` over ``frames`` (the frames it is detected in)."""
    picked = [(k, which[k].index(fruit)) for k in frames if fruit in which[k]]
    d = detections.frames
    return Track(track_id, [k for k, _ in picked], [j for _, j in picked],
                 np.array([d[k].centers[j] for k, j in picked]), np.array([d[k].boxes[j] for k, j in picked]),
                 np.array([d[k].areas[j] for k, j in picked]))


def tracks_of(*tracks: Track) -> SequenceTracks:
    return SequenceTracks(tracks=tuple(tracks), num_frames=FRAMES, frames_in_view=10.0)


def test_a_fruit_lost_and_found_again_is_one_track_and_the_missed_frame_is_bridged():
    fruit = np.array([[0.3, 0.0, 2.0]])
    detections, which, sfm = scene(fruit, missing={(6, 0), (7, 0)})
    tracks = tracks_of(track_of(0, detections, which, 0, range(0, 6)), track_of(1, detections, which, 0, range(8, 9)))
    aided = aided_tracks(tracks, localize(tracks, sfm, CAMERA), detections, sfm, CAMERA, FruitConfig())
    assert aided.aided and len(aided.tracks.tracks) == 1
    (track,) = aided.tracks.tracks
    assert track.track_id == 0 and 8 in track.frames.tolist()
    assert aided.bridged_of(0).tolist() == [6, 7]  # predicted, never seen
    assert aided.carried.tolist() == [True]
    # the bridged frames count towards the age only when the setting says so
    correct = CorrectConfig(track_age=track.age + 1)
    assert correct_counted(aided.tracks, aided.landmarks, correct, aided)[1].fruit.sum() == 0
    counting = FruitTracks(aided.tracks, aided.landmarks, aided.bridged_ids, aided.bridged_frames,
                           aided.bridged_centers, aided.bridged_radii, True, True, aided.carried)
    assert correct_counted(counting.tracks, counting.landmarks, correct, counting)[1].fruit.sum() == 1


def test_a_2d_track_that_jumped_to_the_neighbour_is_cut_where_the_landmarks_disagree():
    fruit = np.array([[0.3, 0.0, 2.0], [0.3, 0.2, 2.0]])  # one above the other, 5 radii apart
    detections, which, sfm = scene(fruit)
    first = track_of(0, detections, which, 0, range(0, 8))
    second = track_of(1, detections, which, 1, range(0, 8))
    # the 2D tracker swapped them from frame 8 on
    a = track_of(2, detections, which, 1, range(8, FRAMES))
    b = track_of(3, detections, which, 0, range(8, FRAMES))
    joined_wrong = [Track(10, np.r_[first.frames, a.frames], np.r_[first.detection_indices, a.detection_indices],
                          np.r_[first.centers, a.centers], np.r_[first.boxes, a.boxes], np.r_[first.areas, a.areas]),
                    Track(11, np.r_[second.frames, b.frames], np.r_[second.detection_indices, b.detection_indices],
                          np.r_[second.centers, b.centers], np.r_[second.boxes, b.boxes], np.r_[second.areas, b.areas])]
    right = tracks_of(first, second, a, b)
    aided = aided_tracks(right, localize(right, sfm, CAMERA), detections, sfm, CAMERA, FruitConfig())
    # the right pieces, each long enough to carry its landmark: joined into one track per fruit
    assert sorted(len(t.frames) for t in aided.tracks.tracks) == [len(first.frames) + len(b.frames)] * 2
    wrong = tracks_of(*joined_wrong)
    landmarks = localize(wrong, sfm, CAMERA)
    # a switched track has no single point: it carries nothing and is left as it was
    assert carriers(wrong, landmarks, sfm, CAMERA, FruitConfig()) == []


def test_pieces_that_share_a_landmark_carry_it_together():
    fruit = np.array([[0.3, 0.0, 2.0]])
    detections, which, sfm = scene(fruit, missing={(7, 0)})
    tracks = tracks_of(track_of(0, detections, which, 0, range(0, 7)), track_of(1, detections, which, 0, range(8, FRAMES)))
    found = carriers(tracks, localize(tracks, sfm, CAMERA), sfm, CAMERA, FruitConfig())
    assert len(found) == 1 and found[0].members == [0, 1]


def test_off_or_without_poses_the_2d_tracks_are_counted_as_they_are():
    fruit = np.array([[0.3, 0.0, 2.0]])
    detections, which, sfm = scene(fruit)
    tracks = tracks_of(track_of(0, detections, which, 0, range(0, FRAMES)))
    landmarks = localize(tracks, sfm, CAMERA)
    assert fruit_tracks({"tracks": tracks, "landmarks": landmarks}).tracks is tracks
    nowhere = SfmResult(sfm.image_names, np.zeros(FRAMES, bool), np.full((FRAMES, 3, 4), np.nan), np.zeros((0, 3)),
                        np.zeros(0), {}, 0, 0.0, "failed")
    unplaced = localize(tracks, nowhere, CAMERA)
    aided = aided_tracks(tracks, unplaced, detections, nowhere, CAMERA, FruitConfig())
    assert aided.tracks is tracks and not aided.carried.any()


def test_fruit_tracks_round_trip_through_their_arrays():
    fruit = np.array([[0.3, 0.0, 2.0]])
    detections, which, sfm = scene(fruit, missing={(6, 0)})
    tracks = tracks_of(track_of(0, detections, which, 0, range(0, 6)), track_of(1, detections, which, 0, range(7, 12)))
    aided = aided_tracks(tracks, localize(tracks, sfm, CAMERA), detections, sfm, CAMERA, FruitConfig())
    back = FruitTracks.from_arrays(aided.to_arrays())
    assert [t.frames.tolist() for t in back.tracks.tracks] == [t.frames.tolist() for t in aided.tracks.tracks]
    assert back.bridged_frames.tolist() == aided.bridged_frames.tolist() == [6]
    assert back.carried.tolist() == aided.carried.tolist() and back.aided


@pytest.mark.parametrize("field, value", [("reach", 0), ("max_error", -1), ("gap", -1), ("min_seen", -2)])
def test_bad_fruit_settings_are_refused(field, value):
    with pytest.raises(Exception, match=f"fruit.{field}"):
        FruitConfig(**{field: value})


def test_the_tree_view_circles_a_bridged_frame_thinly_in_its_fruits_colour():
    from fruitapp.core.types import Fate, TrackFate
    from fruitapp.views.review import draw_fates

    fruit = np.array([[0.3, 0.0, 2.0]])
    detections, which, sfm = scene(fruit, missing={(6, 0)})
    tracks = tracks_of(track_of(0, detections, which, 0, range(0, 6)), track_of(1, detections, which, 0, range(7, 12)))
    aided = aided_tracks(tracks, localize(tracks, sfm, CAMERA), detections, sfm, CAMERA, FruitConfig())
    fates = {0: TrackFate(0, Fate.COUNTED, 0, 11, 11, -1, 1.0, 1.0)}
    image = np.zeros((CAMERA.height, CAMERA.width, 3), np.uint8)
    drawn = draw_fates(image, aided.tracks, 6, fates, bridged=aided).astype(int)
    plain = draw_fates(image, aided.tracks, 6, fates).astype(int)  # no observation in frame 6: no box
    ys, xs = np.nonzero(np.abs(drawn - plain).sum(axis=2))
    (u, v), r = aided.bridged_centers[0], aided.bridged_radii[0]
    assert len(xs) > 20 and np.allclose(np.hypot(xs - u, ys - v), r, atol=1.5)  # a ring: no box, no fill
    assert (drawn[ys, xs, 1] > drawn[ys, xs, 0]).all() and (drawn[ys, xs, 1] > drawn[ys, xs, 2]).all()  # counted green


def test_a_blob_far_outside_a_carried_fruits_disc_is_never_joined_to_it():
    from fruitapp.count.fruits import associate

    fruit = np.array([[0.3, 0.0, 2.0], [0.3, 0.14, 2.0]])  # 3.5 radii apart, one above the other
    detections, which, sfm = scene(fruit)
    tracks = tracks_of(track_of(0, detections, which, 0, range(0, FRAMES)), track_of(1, detections, which, 1, range(3, 5)))
    aided = aided_tracks(tracks, localize(tracks, sfm, CAMERA), detections, sfm, CAMERA, FruitConfig(min_seen=6))
    assert aided.apart_pairs.tolist() == [[0, 1]]  # the short track of the neighbour, beside the carried fruit
    assert aided_tracks(tracks, localize(tracks, sfm, CAMERA), detections, sfm, CAMERA,
                        FruitConfig(min_seen=6, outside=0)).apart_pairs.size == 0
    loose = CorrectConfig(together_extent=10.0)  # the image rule alone would call them one fruit
    assert len(set(associate(aided.tracks, aided.landmarks, loose).fruit_of.tolist())) == 1
    assert len(set(associate(aided.tracks, aided.landmarks, loose, fruit=aided).fruit_of.tolist())) == 2
