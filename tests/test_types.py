import numpy as np
import pytest

from fruitapp.core.types import (
    CameraIntrinsics,
    Correction,
    Detections,
    Landmarks,
    Reason,
    SequenceDetections,
    SequenceTracks,
    Track,
    TrackState,
    TreeResult,
)


def two_detections() -> Detections:
    return Detections(
        boxes=[[0, 0, 10, 10], [20, 5, 30, 25]],
        centers=[[5, 5], [25, 15]],
        areas=[78.5, 157.0],
        scores=[0.9, 0.6],
        contours=(np.array([[0, 5], [5, 0], [10, 5]]), np.array([[20, 15], [30, 15]])),
    )


def test_detections_select_with_mask_and_keep_parallel_rows():
    d = two_detections()
    strong = d[d.scores > 0.7]
    assert len(strong) == 1
    assert strong.centers.tolist() == [[5.0, 5.0]]
    assert strong.contours[0].shape == (3, 2)
    assert d.box_areas.tolist() == [100.0, 200.0]


def test_empty_and_from_boxes():
    assert len(Detections.empty()) == 0
    d = Detections.from_boxes([[0, 0, 4, 2]])
    assert d.centers.tolist() == [[2.0, 1.0]]
    assert d.areas[0] == pytest.approx(np.pi * 2 * 1)
    assert d.scores.tolist() == [1.0]


@pytest.mark.parametrize("change, message", [
    ({"centers": [[5, 5]]}, r"centers must have shape \(2, 2\)"),
    ({"boxes": [[0, 0, 10], [1, 1, 2]]}, r"boxes must have shape \(n, 4\)"),
    ({"boxes": [[10, 0, 0, 10], [20, 5, 30, 25]]}, "x1 <= x2"),
    ({"areas": [0, 1]}, "areas must be > 0"),
    ({"scores": [1.5, 0.1]}, r"scores must lie in \[0, 1\]"),
    ({"areas": [np.nan, 1]}, "areas must be finite"),
    ({"contours": (np.zeros((3, 2)),)}, "contours must hold 2 outlines"),
])
def test_detections_validation_names_the_array(change, message):
    d = two_detections()
    fields = dict(boxes=d.boxes, centers=d.centers, areas=d.areas, scores=d.scores, contours=d.contours)
    fields.update(change)
    with pytest.raises(ValueError, match=message):
        Detections(**fields)


def test_sequence_detections_round_trip_through_arrays():
    seq = SequenceDetections(frame_names=("a.png", "b.png", "c.png"), image_size=(64, 48),
                             frames=(two_detections(), Detections.empty(), two_detections()[[1]]))
    back = SequenceDetections.from_arrays(seq.to_arrays())
    assert back.frame_names == seq.frame_names and back.image_size == (64, 48)
    assert [len(f) for f in back.frames] == [2, 0, 1]
    assert back.frames[2].boxes.tolist() == [[20, 5, 30, 25]]
    assert back.frames[0].contours[0].tolist() == [[0, 5], [5, 0], [10, 5]]


def test_sequence_detections_without_contours_round_trip():
    seq = SequenceDetections(frame_names=("a",), image_size=(8, 8), frames=(Detections.from_boxes([[0, 0, 2, 2]]),))
    back = SequenceDetections.from_arrays(seq.to_arrays())
    assert back.frames[0].contours == ()


def make_track(track_id: int, frames: list[int]) -> Track:
    k = len(frames)
    return Track(track_id=track_id, frames=frames, detection_indices=np.zeros(k), centers=np.zeros((k, 2)),
                 boxes=np.tile([0, 0, 1, 1], (k, 1)), areas=np.ones(k))


def test_track_age_and_state():
    t = make_track(3, [4, 5, 7])
    assert t.age == 3 and t.first_frame == 4 and t.last_frame == 7
    assert t.state(min_age=3) is TrackState.COUNTED
    assert t.state(min_age=4) is TrackState.TRACKED
    assert make_track(1, [2]).state(min_age=3) is TrackState.NEW


def test_track_rejects_unordered_frames():
    with pytest.raises(ValueError, match="strictly increasing"):
        make_track(1, [3, 2])


def test_sequence_tracks_count_by_age_and_round_trip():
    tracks = SequenceTracks(tracks=(make_track(0, [0, 1, 2, 3]), make_track(1, [1]), make_track(2, [2, 3])),
                            num_frames=4, frames_in_view=9.0)
    assert tracks.auto_min_age(1 / 3) == 3  # one third of 9 frames in view
    assert tracks.auto_min_age(0.1) == 2  # never below 2
    assert [t.track_id for t in tracks.counted(3)] == [0]
    assert [t.track_id for t in tracks.counted(2)] == [0, 2]
    back = SequenceTracks.from_arrays(tracks.to_arrays())
    assert [t.frames.tolist() for t in back.tracks] == [[0, 1, 2, 3], [1], [2, 3]]
    assert back.frames_in_view == 9.0


def test_duplicate_track_ids_are_refused():
    with pytest.raises(ValueError, match="unique"):
        SequenceTracks(tracks=(make_track(0, [0]), make_track(0, [1])), num_frames=2, frames_in_view=1)


def _three_landmarks() -> Landmarks:
    return Landmarks(track_ids=[4, 7, 9], positions_world=np.zeros((3, 3)), depths=[1, 1, 3], radii=[0.04] * 3,
                     sizes=[1, 1, 1], first_frames=[0, 5, 0], last_frames=[3, 8, 2], rejoin_pairs=[[4, 7]],
                     rejoin_scores=[0.1])


def test_landmarks_round_trip_and_subset():
    lm = _three_landmarks()
    back = Landmarks.from_arrays(lm.to_arrays())
    assert back.track_ids.tolist() == [4, 7, 9] and back.last_frames.tolist() == [3, 8, 2]
    assert lm[np.array([2])].track_ids.tolist() == [9] and lm[np.array([2])].rejoin_pairs.tolist() == [[4, 7]]
    with pytest.raises(ValueError, match="sizes"):
        Landmarks(**{**{k: getattr(lm, k) for k in Landmarks.FIELDS + Landmarks.PAIR_FIELDS}, "sizes": [1, 1]})


def test_correction_reasons_and_labels():
    fix = Correction(landmarks=_three_landmarks(), reasons=[Reason.KEPT, Reason.DUPLICATE, Reason.DEPTH],
                     duplicate_of=[-1, 4, -1], relative_depths=[0.8, 0.8, 2.4], relative_sizes=[1, 1, 1])
    assert fix.kept.tolist() == [True, False, False]
    assert fix.reason_labels() == ["kept", "duplicate_of 4", "depth"]
    assert fix.rejected_counts() == {"size_small": 0, "size_large": 0, "depth": 1, "duplicate": 1, "merged": 0}


def test_correction_duplicate_must_name_its_original():
    with pytest.raises(ValueError, match="duplicate_of"):
        Correction(landmarks=_three_landmarks(), reasons=[Reason.DUPLICATE, 0, 0], duplicate_of=[-1, -1, -1],
                   relative_depths=[1, 1, 1], relative_sizes=[1, 1, 1])


def test_camera_validation_and_guess():
    with pytest.raises(ValueError, match="fx must be a positive number"):
        CameraIntrinsics(width=10, height=10, fx=0, fy=1, cx=5, cy=5)
    with pytest.raises(ValueError, match=r"cx must lie in \[0, 10\]"):
        CameraIntrinsics(width=10, height=10, fx=1, fy=1, cx=50, cy=5)
    guess = CameraIntrinsics.guess(1280, 960)
    assert guess.fx == pytest.approx(1536) and (guess.cx, guess.cy) == (640, 480)
    assert guess.matrix[0, 2] == 640


def test_tree_result_validation():
    with pytest.raises(ValueError, match="tree must be"):
        TreeResult(tree="", uncorrected=1, corrected=1)


def test_tracks_from_arrays_are_checked_like_tracks_built_one_by_one():
    a = Track(3, [5, 6, 7], [0, 1, 0], np.zeros((3, 2)), np.zeros((3, 4)), np.ones(3))
    b = Track(4, [0, 2], [1, 1], np.ones((2, 2)), np.ones((2, 4)), np.ones(2))  # starts before a ends: fine
    arrays = SequenceTracks((a, b), num_frames=8, frames_in_view=4.0).to_arrays()
    again = SequenceTracks.from_arrays(arrays)
    assert [t.track_id for t in again.tracks] == [3, 4] and again.tracks[1].frames.tolist() == [0, 2]
    assert SequenceTracks.from_arrays(SequenceTracks((), 0, 0.0).to_arrays()).tracks == ()
    for change, message in [({"frames": np.array([5, 7, 6, 0, 2])}, "strictly increasing"),
                            ({"track_ids": np.array([-1, 4])}, "must be >= 0"),
                            ({"lengths": np.array([3, 1])}, "shape"),
                            ({"centers": np.zeros((5, 3))}, "centers must have shape")]:
        with pytest.raises(ValueError, match=message):
            SequenceTracks.from_arrays({**arrays, **change})
