"""The images SfM makes for COLMAP: fruit-focused ones, shrunk once to ``sfm.max_image_side``, the
model brought back to the frames' own pixels, and a fruit-focused try with too few features
stopped before matching."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from fruitapp.core.atomic import load_npz
from fruitapp.core.config import SfmConfig
from fruitapp.core.types import CameraIntrinsics, SequenceDetections
from fruitapp.inputs.datasets import open_dataset
from fruitapp.sfm.colmap import SfmResult, reconstruct, scaled_camera, sift_scale, with_full_size
from fruitapp.sfm.fruitfocus import fruit_focused, fruit_mask
from fruitapp.sfm.sequence import reconstruct_sequence


def test_fruit_focused_blends_the_boxes_into_the_background_as_the_float_formula_does():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (60, 80, 3), dtype=np.uint8)
    boxes = np.array([[10, 10, 30, 25], [50, 30, 70, 55]])
    config = SfmConfig()
    background = np.array([40.0, 120.0, 60.0])
    alpha = cv2.blur(fruit_mask(image.shape[:2], boxes, config.margin_px).astype(np.float32) / 255,
                     (config.blur_px, config.blur_px))[..., None]
    expected = image * alpha + background * (1 - alpha)
    got = fruit_focused(image, boxes, background, config)
    assert got.dtype == np.uint8 and np.abs(got - expected).max() <= 1.0
    far = np.ones(image.shape[:2], bool)
    far[:, :] = fruit_mask(image.shape[:2], boxes, config.margin_px + config.blur_px) == 0
    assert (got[far] == background.astype(np.uint8)).all()


def test_the_shrunk_camera_and_the_model_scaled_back():
    camera = CameraIntrinsics(width=1280, height=960, fx=1000.0, fy=1010.0, cx=640.0, cy=470.0)
    scale = sift_scale((1280, 960), 1024)
    small = scaled_camera(camera, scale)
    assert (small.width, small.height) == (1024, 768) and small.fx == pytest.approx(800.0)
    assert small.cy == pytest.approx(376.0) and sift_scale((800, 600), 1024) == 1.0
    result = SfmResult(["0001.bmp"], np.array([True]), np.zeros((1, 3, 4)), np.zeros((1, 3)), np.array([0.8]),
                       {"0001.bmp": (np.array([[512.0, 384.0]]), np.array([0]))}, 1, 0.8)
    back = with_full_size(result, ["0001.png"], 0.8, 0.8)
    assert back.image_names == ["0001.png"] and list(back.observations) == ["0001.png"]
    assert back.observations["0001.png"][0] == pytest.approx(np.array([[640.0, 480.0]]))
    assert back.mean_reprojection_error == pytest.approx(1.0) and back.point_error == pytest.approx([1.0])


def test_too_few_features_stop_before_matching(tmp_path):
    (tmp_path / "images").mkdir()
    names = [f"{k}.bmp" for k in range(3)]
    for name in names:  # flat grey: SIFT finds nothing
        cv2.imwrite(str(tmp_path / "images" / name), np.full((120, 160, 3), 128, np.uint8))
    camera = CameraIntrinsics.guess(160, 120)
    result = reconstruct(tmp_path / "images", camera, tmp_path / "work", image_names=names, min_features=50)
    assert result.models == 0 and result.features_per_image < 50 and set(result.stage_seconds) == {"features"}


@pytest.mark.slow
def test_a_model_made_on_shrunk_images_projects_onto_the_full_size_frames(rendered_orchard, counted_orchard, tmp_path):
    sequence = open_dataset(rendered_orchard).sequence("tree_01")
    detections = SequenceDetections.from_arrays(load_npz(counted_orchard / "trees" / "tree_01" / "detections.npz"))
    config = dataclasses.replace(SfmConfig(), max_image_side=300, fruit_focused=False)  # 400x300 frames -> 300x225

    def frames():
        return ((frame.name, frame.image) for frame in sequence.open())

    result = reconstruct_sequence(frames, detections, sequence.camera, config, tmp_path, threads=1)
    assert result.mode == "full" and result.registered.mean() >= 0.8, result.message
    assert result.image_names[0].endswith(".png") and not any(tmp_path.glob("images_*"))  # scratch removed
    errors, widest = [], 0.0
    for i, name in enumerate(result.image_names):
        if not result.registered[i] or name not in result.observations:
            continue
        xy, rows = result.observations[name]
        camera_points = result.points[rows] @ result.cam_from_world[i][:, :3].T + result.cam_from_world[i][:, 3]
        projected = camera_points[:, :2] / camera_points[:, 2:] * [sequence.camera.fx, sequence.camera.fy] + \
            [sequence.camera.cx, sequence.camera.cy]
        errors.append(np.linalg.norm(projected - xy, axis=1))
        widest = max(widest, float(xy[:, 0].max()))
    errors = np.concatenate(errors)
    assert widest > 300  # observations in the frames' 400 px, not the 300 px SIFT saw
    assert np.median(errors) < 1.5 and result.mean_reprojection_error < 2.0
