"""SfM from points followed by KLT (``sfm.features = "klt"``): the points follow the image, outliers
are found, and the model of a rendered tree agrees with the SIFT model's."""

from __future__ import annotations

import csv
import dataclasses

import cv2
import numpy as np

from fruitapp.core.atomic import load_npz
from fruitapp.core.config import PipelineConfig, SfmConfig
from fruitapp.core.types import CameraIntrinsics, Detections, SequenceDetections
from fruitapp.run.pipeline import count_dataset
from fruitapp.sfm.colmap import SfmResult
from fruitapp.sfm.klt import PointTracks, outlier_points, track_points
from fruitapp.sfm.merge import centres, similarity_between


def _texture(seed: int = 0, size: tuple[int, int] = (240, 320)) -> np.ndarray:
    noise = np.random.default_rng(seed).integers(0, 255, (size[0] // 8, size[1] // 8), dtype=np.uint8)
    return cv2.GaussianBlur(cv2.resize(noise, size[::-1], interpolation=cv2.INTER_NEAREST), (5, 5), 0)


def _detections(names, boxes) -> SequenceDetections:
    frames = tuple(Detections(boxes=np.array(b, np.float64).reshape(-1, 4), centers=np.zeros((len(b), 2)),
                              areas=np.ones(len(b)), scores=np.ones(len(b))) for b in boxes)
    return SequenceDetections(frame_names=tuple(names), image_size=(280, 200), frames=frames)


def test_points_follow_the_image_and_stay_near_the_fruit():
    scene = _texture()
    names = [f"{k:03d}.png" for k in range(6)]
    frames = [(name, cv2.cvtColor(scene[20:220, 4 * k:4 * k + 280], cv2.COLOR_GRAY2BGR)) for k, name in enumerate(names)]
    box = [[100, 60, 180, 140]]  # a fruit box that stays put in the frame while the image slides 4 px a frame
    tracks = track_points(frames, _detections(names, [box] * 6), SfmConfig(margin_px=10, klt_points=100), near_fruit=True)
    first, last = tracks.xy[0], tracks.xy[5]
    assert 30 <= len(first) <= 100
    assert ((first >= [90, 50]) & (first <= [190, 150])).all()      # found inside the box plus its margin
    common, a, b = np.intersect1d(tracks.ids[0], tracks.ids[5], return_indices=True)
    assert len(common) >= 10
    assert np.allclose(last[b] - first[a], [-20, 0], atol=0.3)       # followed the image: 5 frames x 4 px
    # a frame the detections do not name is skipped, not followed
    assert len(track_points(frames[:1] + [("other.png", frames[1][1])], _detections(names[:1], [box]),
                            SfmConfig(), near_fruit=True).ids) == 1


def test_a_point_that_breaks_the_two_views_geometry_is_an_outlier():
    rng = np.random.default_rng(1)
    camera = CameraIntrinsics(width=640, height=480, fx=500, fy=500, cx=320, cy=240)
    world = np.column_stack([rng.uniform(-1, 1, 200), rng.uniform(-0.7, 0.7, 200), rng.uniform(3, 6, 200)])

    def seen(shift: float) -> np.ndarray:
        moved = world - [shift, 0, 0]
        return (500 * moved[:, :2] / moved[:, 2:] + [319.5, 239.5]).astype(np.float32)

    a, b = seen(0.0), seen(0.3)
    b[7] += [0, 25]                                                 # one point slipped off its corner
    tracks = PointTracks([np.arange(200), np.arange(200)], [a, b])
    assert outlier_points(tracks, np.array([0, 1]), camera).tolist() == [7]


def test_a_rendered_tree_from_klt_points_agrees_with_the_sift_model(rendered_orchard, counted_orchard, tmp_path):
    config = dataclasses.replace(PipelineConfig(), sfm=SfmConfig(features="klt"))
    results = count_dataset(rendered_orchard, tmp_path / "run", config)
    with open(counted_orchard / "counts.csv", newline="") as f:
        sift = {row["tree"]: int(row["corrected"]) for row in csv.DictReader(f)}
    for result in results:
        klt = SfmResult.from_arrays(load_npz(tmp_path / "run" / "trees" / result.tree / "sfm.npz"))
        base = SfmResult.from_arrays(load_npz(counted_orchard / "trees" / result.tree / "sfm.npz"))
        assert klt.mode == "fruit" and klt.registered_fraction >= 0.8, klt.message
        assert "KLT" in klt.message or klt.registered.all()
        both = klt.registered & base.registered
        transform = similarity_between(base.cam_from_world[both], klt.cam_from_world[both])
        assert transform is not None                                # the same camera path, up to a similarity
        path = np.linalg.norm(np.ptp(centres(base.cam_from_world[both]), axis=0))
        apart = np.linalg.norm(centres(transform.poses(klt.cam_from_world[both])) - centres(base.cam_from_world[both]),
                               axis=1)
        assert apart.max() < 0.05 * path, (result.tree, apart.max() / path)
        assert abs(result.corrected - sift[result.tree]) <= max(2, 0.1 * sift[result.tree])
