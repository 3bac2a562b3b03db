import cv2
import numpy as np
import pytest

from fruitapp.segment.blobs import blobs_from_probability


def disc_map(shape, discs, value=0.9):
    prob = np.zeros(shape, np.float32)
    for x, y, r in discs:
        cv2.circle(prob, (x, y), r, value, -1)
    return prob


def test_one_blob_per_disc_with_centre_box_area_and_score():
    prob = disc_map((60, 80), [(20, 20, 6), (60, 40, 8)])
    d = blobs_from_probability(prob, threshold=0.5, min_area_px=5)
    assert len(d) == 2
    order = np.argsort(d.centers[:, 0])
    assert d.centers[order[0]] == pytest.approx([20.5, 20.5], abs=0.01)
    assert d.boxes[order[1]].tolist() == [52, 32, 69, 49]
    assert d.areas[order[1]] == pytest.approx(np.pi * 8 ** 2, rel=0.05)
    assert d.scores.tolist() == pytest.approx([0.9, 0.9])
    assert all(c.shape[1] == 2 for c in d.contours)
    # contours are in frame coordinates, on the blob's edge
    assert d.contours[order[1]][:, 0].min() == 52


def test_small_blobs_and_low_probability_are_dropped():
    prob = disc_map((40, 40), [(10, 10, 1), (30, 30, 6)])
    prob[0:5, 30:35] = 0.3
    d = blobs_from_probability(prob, threshold=0.5, min_area_px=20)
    assert len(d) == 1 and d.centers[0] == pytest.approx([30.5, 30.5], abs=0.01)


def test_empty_map_gives_empty_detections():
    assert len(blobs_from_probability(np.zeros((10, 10)))) == 0


def test_touching_fruit_are_split_only_when_asked():
    prob = disc_map((60, 90), [(30, 30, 12), (52, 30, 12), (75, 50, 5)])
    merged = blobs_from_probability(prob, min_area_px=10)
    split = blobs_from_probability(prob, min_area_px=10, split_touching=True, min_radius_px=4)
    assert len(merged) == 2
    assert len(split) == 3
    xs = np.sort(split.centers[:, 0])
    assert xs[0] == pytest.approx(30, abs=3) and xs[1] == pytest.approx(52, abs=3)
    assert split.areas.sum() == pytest.approx(merged.areas.sum(), rel=0.05)


def test_bad_shape_is_refused():
    with pytest.raises(ValueError, match=r"probability must be \(H, W\)"):
        blobs_from_probability(np.zeros((4, 4, 3)))
