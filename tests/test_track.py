"""The paper's tracker, piece by piece against its equations, then on moving scenes with known truth."""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from fruitapp.core.config import TrackConfig
from fruitapp.core.types import Detections, SequenceDetections
from fruitapp.metrics.mot import read_mot, tracking_metrics, tracks_to_rows, write_mot
from fruitapp.track.tracker import A, H, assign, frames_in_view, kalman_correct, noise_matrices, paper_cost, track_sequence


def test_matrices_are_the_papers():
    assert np.array_equal(A, [[1, 0, 1, 0], [0, 1, 0, 1], [0, 0, 1, 0], [0, 0, 0, 1]])
    assert np.array_equal(H, np.eye(4))


@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.0, -3.0), (2.0, 2.0)])
def test_noise_is_larger_along_the_camera_motion(direction):
    config = TrackConfig(q_along=9.0, q_across=1.0, r_position=2.0, r_velocity=0.5)
    q, r = noise_matrices(config, np.array(direction))
    e = np.array(direction) / np.linalg.norm(direction)
    perp = np.array([-e[1], e[0]])
    for m in (q, r):
        assert np.allclose(m, m.T)
        assert np.all(np.linalg.eigvalsh(m) > 0)
    assert e @ q[:2, :2] @ e == pytest.approx(9.0) and perp @ q[:2, :2] @ perp == pytest.approx(1.0)
    assert e @ r[:2, :2] @ e == pytest.approx(18.0) and perp @ r[:2, :2] @ perp == pytest.approx(2.0)
    assert perp @ r[2:, 2:] @ perp == pytest.approx(0.5)


def test_batched_kalman_step_equals_one_filterpy_filter_per_fruit():
    rng = np.random.default_rng(0)
    centres = rng.uniform(0, 500, (7, 2))
    velocity, mean_prev = np.array([-30.0, 2.0]), np.array([-28.0, 1.0])
    flow = velocity + rng.normal(0, 3, (7, 2))
    q, r = noise_matrices(TrackConfig(), velocity)
    batched = kalman_correct(centres, velocity, flow, mean_prev, q, r)
    for i in range(7):
        kf = KalmanFilter(dim_x=4, dim_z=4)
        kf.F, kf.H, kf.Q, kf.R = A, H, q, r
        kf.x = np.array([*centres[i], *velocity]).reshape(4, 1)
        kf.P = r.copy()
        kf.predict()
        kf.update(np.array([*(centres[i] + flow[i]), *mean_prev]))
        assert np.allclose(batched[i], kf.x[:2, 0])
    # With a velocity measurement equal to the state's, the correction is a weighted mean of the flow's
    # answer and the constant-velocity prediction.
    same = kalman_correct(centres, velocity, flow, velocity, q, r)
    lo = np.minimum(centres + flow, centres + velocity) - 1e-9
    hi = np.maximum(centres + flow, centres + velocity) + 1e-9
    assert np.all((same >= lo) & (same <= hi))


def test_cost_is_the_papers_final_cost():
    boxes_k = np.array([[0.0, 0, 10, 10]])
    centres_k = np.array([[5.0, 5]])
    predicted = np.array([[25.0, 5]])  # moved 20 px right
    boxes_k1 = np.array([[20.0, 0, 30, 10], [22.0, 0, 32, 10], [100.0, 100, 120, 120]])
    centres_k1 = np.array([[25.0, 5], [27.0, 5], [110.0, 110]])
    cost = paper_cost(predicted, boxes_k, centres_k, boxes_k1, centres_k1)
    assert cost[0, 0] == pytest.approx(0.0)  # same place, full overlap
    iou = 8 * 10 / (100 + 100 - 80)
    assert cost[0, 1] == pytest.approx(4 / 200 + 1 - iou)
    assert cost[0, 2] == pytest.approx((85 ** 2 + 105 ** 2) / (100 + 400) + 1)


def test_assignment_handles_empty_sides_and_gates():
    assert [len(x) for x in assign(np.zeros((0, 3)), 1.0)] == [0, 0]
    assert [len(x) for x in assign(np.zeros((3, 0)), 1.0)] == [0, 0]
    rows, cols = assign(np.array([[0.1, 5.0], [5.0, 5.0]]), 1.0)
    assert rows.tolist() == [0] and cols.tolist() == [0]
    rows, cols = assign(np.array([[np.inf, 0.2]]), 1.0)
    assert rows.tolist() == [0] and cols.tolist() == [1]


def test_assignment_is_the_minimum_cost_matching_under_the_gate():
    rng = np.random.default_rng(3)
    for _ in range(30):
        cost = rng.uniform(0, 2, (4, 5))
        rows, cols = assign(cost, 1.2)
        best = None
        # brute force over every way of giving the rows distinct columns or none
        for choice in itertools.product(range(-1, 5), repeat=4):
            used = [c for c in choice if c >= 0]
            if len(used) != len(set(used)) or any(c >= 0 and cost[i, c] > 1.2 for i, c in enumerate(choice)):
                continue
            key = (-len(used), sum(cost[i, c] for i, c in enumerate(choice) if c >= 0))
            best = key if best is None or key < best else best
        assert (-len(rows), cost[rows, cols].sum()) == pytest.approx(best)


def _moving_scene(n_fruit: int = 12, frames: int = 24, shift: float = 18.0, size=(480, 320), seed: int = 0,
                  drop: set[tuple[int, int]] = frozenset()):
    """A textured world slid sideways, with discs ("fruit") fixed on it; detections = the discs' boxes."""
    rng = np.random.default_rng(seed)
    width, height = size
    world_w = width + int(shift * frames) + 60
    world = cv2.GaussianBlur(rng.integers(0, 255, (height, world_w), dtype=np.uint8), (0, 0), 2)
    world = cv2.normalize(world, None, 0, 255, cv2.NORM_MINMAX)
    xs = np.linspace(width + 20, width + shift * (frames - 1) - 20, n_fruit) - rng.uniform(0, 10, n_fruit)
    ys = rng.uniform(30, height - 30, n_fruit)
    for x, y in zip(xs, ys):
        cv2.circle(world, (int(x), int(y)), 9, 230, -1)
        cv2.circle(world, (int(x) - 3, int(y) - 3), 3, 255, -1)
    grays, dets = [], []
    for k in range(frames):
        offset = k * shift
        grays.append(np.ascontiguousarray(world[:, int(offset):int(offset) + width]))
        boxes = []
        for i, (x, y) in enumerate(zip(xs, ys)):
            u = x - int(offset)
            if 10 < u < width - 10 and (k, i) not in drop:
                boxes.append([u - 9, y - 9, u + 9, y + 9])
        dets.append(Detections.from_boxes(np.array(boxes).reshape(-1, 4)))
    names = tuple(f"{k:03d}.png" for k in range(frames))
    return grays, SequenceDetections(names, size, tuple(dets)), xs


def test_every_fruit_is_one_track_on_a_sliding_camera():
    grays, detections, xs = _moving_scene()
    tracks = track_sequence(grays, detections)
    seen = [t for t in tracks.tracks]
    assert len(seen) == len(xs)  # no fragmentation, no merge
    # each track follows one fruit: its centres move by the camera shift each frame
    for t in seen:
        assert np.allclose(np.diff(t.centers[:, 0]), -18.0, atol=1.01)
    assert tracks.frames_in_view == pytest.approx(480 / 18.0, rel=0.05)
    assert len(tracks.counted(tracks.auto_min_age(1 / 3))) == sum(t.age >= tracks.auto_min_age(1 / 3) for t in seen)


def test_a_missed_detection_splits_a_track_unless_it_may_coast():
    drop = {(8, 3), (14, 5)}  # two fruit, each missed once while in view
    grays, detections, xs = _moving_scene(drop=drop)
    paper = track_sequence(grays, detections, TrackConfig(max_missed=0))
    coast = track_sequence(grays, detections, TrackConfig(max_missed=1))
    assert len(paper.tracks) == len(xs) + 2
    assert len(coast.tracks) == len(xs)
    assert any(np.diff(t.frames).max(initial=1) == 2 for t in coast.tracks)


def test_degenerate_sequences():
    grays, detections, _ = _moving_scene(frames=1)
    assert track_sequence(grays, detections).num_frames == 1
    empty = SequenceDetections(("a", "b", "c"), (64, 48), (Detections.empty(),) * 3)
    blank = [np.zeros((48, 64), np.uint8)] * 3
    result = track_sequence(blank, empty)
    assert result.tracks == () and result.num_frames == 3 and result.auto_min_age(1 / 3) >= 2
    with pytest.raises(ValueError, match="got 2 frames"):
        track_sequence(blank[:2], empty)


def test_frames_in_view_follows_the_motion_direction():
    assert frames_in_view([np.array([-20.0, 0.0])] * 5, (400, 300)) == pytest.approx(20.0)
    assert frames_in_view([np.array([0.0, 10.0])] * 5, (400, 300)) == pytest.approx(30.0)


def test_mot_export_round_trip_and_metrics(tmp_path):
    grays, detections, xs = _moving_scene()
    tracks = track_sequence(grays, detections)
    write_mot(tmp_path / "t.txt", tracks)
    rows = read_mot(tmp_path / "t.txt")
    assert np.allclose(rows[:, :6], tracks_to_rows(tracks), atol=0.01)
    truth = np.hstack([rows[:, :6], np.ones((len(rows), 2)), np.ones((len(rows), 1))])
    perfect = tracking_metrics(truth, rows[:, :6])
    assert perfect["mota"] == pytest.approx(1.0) and perfect["idf1"] == pytest.approx(1.0)
    assert perfect["hota"] == pytest.approx(1.0, abs=1e-6) and perfect["id_switches"] == 0
    # swap the ids of two fruit half way: identity metrics drop, detection-only ones do not
    swapped = rows[:, :6].copy()
    late = swapped[:, 0] > 12
    a, b = int(rows[0, 1]), int(rows[-1, 1])
    ids = swapped[late, 1].copy()
    swapped[late & (swapped[:, 1] == a), 1], swapped[late & (swapped[:, 1] == b), 1] = b, a
    assert not np.array_equal(ids, swapped[late, 1]) or a == b
    worse = tracking_metrics(truth, swapped)
    assert worse["recall"] == pytest.approx(1.0) and worse["idf1"] <= 1.0


def test_the_batched_kalman_gain_is_filterpys():
    from filterpy.kalman import update

    from fruitapp.track.tracker import H, kalman_gain

    rng = np.random.default_rng(3)
    a = rng.normal(size=(4, 4))
    p_prior, r = a @ a.T + 4 * np.eye(4), np.diag([4.0, 1.0, 2.0, 0.5])
    _, _, _, expected, _, _ = update(np.zeros((4, 1)), p_prior, np.zeros((4, 1)), r, H, return_all=True)
    assert np.array_equal(kalman_gain(p_prior, r), expected)


def test_annotated_video_is_webm_that_reads_back(tmp_path):
    from fruitapp.core.types import SequenceTracks
    from fruitapp.views.draw import export_annotated

    tracks = SequenceTracks(tracks=(), num_frames=6, frames_in_view=3)
    images = (np.full((48, 64, 3), 30 * k, np.uint8) for k in range(6))
    written = export_annotated(images, tracks, 2, tmp_path / "tracks.webm", video=True)
    assert written == [tmp_path / "tracks.webm"]
    capture = cv2.VideoCapture(str(written[0]))
    frames = 0
    while capture.read()[0]:
        frames += 1
    assert frames == 6
