"""The whole-image retry of a fruit-focused model's unregistered ends: which frames are tried
again, how the ends' models merge into the pass's frame, and on a rendered tree whose first and
last frames show no fruit near enough to register."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from cameras import camera_walk
from scipy.spatial.transform import Rotation

from fruitapp.core.atomic import load_npz
from fruitapp.core.config import SfmConfig
from fruitapp.core.types import CameraIntrinsics, Detections, SequenceDetections
from fruitapp.inputs.datasets import open_dataset
from fruitapp.sfm.colmap import SfmResult
from fruitapp.sfm.merge import Similarity, centres, extended, unregistered_ends
from fruitapp.sfm.sequence import reconstruct_sequence


def test_the_unregistered_ends_come_with_registered_frames_beside_them():
    registered = np.array([0, 0, 1, 1, 1, 0, 1, 1, 1, 1, 0, 0, 0], bool)
    head, tail = unregistered_ends(registered, 3)
    assert head.tolist() == [0, 1, 2, 3, 4]
    assert tail.tolist() == [7, 8, 9, 10, 11, 12]  # the gap at 5 is the middle's: interpolated, not retried
    assert unregistered_ends(np.ones(8, bool), 3) == []
    assert [e.tolist() for e in unregistered_ends(np.array([1, 1, 1, 1, 0], bool), 3)] == [[1, 2, 3, 4]]
    assert unregistered_ends(np.array([0, 1, 1, 0], bool), 3) == []  # too few registered to merge onto


def _walk(frames: int) -> np.ndarray:
    return camera_walk(frames, np.random.default_rng(3), step=0.1)


def _model(names, poses, registered, points, transform: Similarity | None = None) -> SfmResult:
    if transform is not None:  # the same cameras and points seen in another frame
        inverse = Similarity(1 / transform.scale, transform.rotation.T,
                             -transform.rotation.T @ transform.translation / transform.scale)
        poses, points = inverse.poses(poses), inverse.points(points)
    poses = np.where(registered[:, None, None], poses, np.nan)
    observations = {n: (np.zeros((1, 2)), np.array([0])) for n, r in zip(names, registered) if r}
    return SfmResult(list(names), registered, poses, points, np.full(len(points), 0.5), observations, 1, 0.5, "fruit",
                     stage_seconds={"features": 1.0, "matching": 0.5, "mapping": 1.0})


def test_an_ends_model_in_its_own_frame_fills_the_ends_with_the_true_cameras():
    truth = _walk(20)
    names = [f"f{k:03d}.png" for k in range(20)]
    points = np.random.default_rng(4).uniform(-1, 1, (30, 3)) + [1, 0, 4]
    registered = np.zeros(20, bool)
    registered[3:17] = True
    model = _model(names, truth, registered, points[:20])
    turn = Similarity(0.4, Rotation.from_euler("xyz", [1.2, 0.1, -0.5]).as_matrix(), np.array([3.0, 1.0, -2.0]))
    pieces = []
    for end in unregistered_ends(registered, 6):
        piece_registered = np.ones(len(end), bool)
        pieces.append(_model([names[k] for k in end], truth[end], piece_registered, points[20:], turn))
    pieces.append(SfmResult.failed(names[:4], "nothing"))  # a failed end adds nothing
    merged = extended(model, pieces)
    assert merged.registered.all() and merged.mode == "fruit"
    assert np.allclose(centres(merged.cam_from_world), centres(truth), atol=1e-6)
    assert np.allclose(merged.cam_from_world[:, :, :3], truth[:, :, :3], atol=1e-6)
    assert np.allclose(merged.points[20:30], points[20:], atol=1e-6) and len(merged.points) == 40
    assert merged.observations[names[0]][1][0] >= 20  # an end frame points at its own model's points
    assert merged.stage_seconds["features"] == pytest.approx(3.0)
    # an end sharing fewer than 3 registered frames with the model cannot be placed
    lonely = _model(names[:5], truth[:5], np.array([1, 1, 1, 1, 0], bool), points[20:], turn)
    assert extended(model, [lonely]).registered.sum() == registered.sum()


@pytest.mark.slow
def test_a_tree_whose_ends_show_no_fruit_gets_them_from_whole_images(rendered_orchard, counted_orchard, tmp_path):
    sequence = open_dataset(rendered_orchard).sequence("tree_01")
    counted = SequenceDetections.from_arrays(load_npz(counted_orchard / "trees" / "tree_01" / "detections.npz"))
    # no fruit in the first and last 3 frames: their fruit-focused images are the background alone
    frames = tuple(Detections.empty() if k < 3 or k >= len(counted) - 3 else d for k, d in enumerate(counted.frames))
    detections = dataclasses.replace(counted, frames=frames)
    config = dataclasses.replace(SfmConfig(), max_image_side=300, min_fruit_features=0)

    def source():
        return ((frame.name, frame.image) for frame in sequence.open())

    result = reconstruct_sequence(source, detections, sequence.camera, config, tmp_path, threads=1)
    assert "whole images tried at its unregistered ends" in result.message, result.message
    assert "tried whole images too" not in result.message
    assert result.mode == "fruit" and result.registered_fraction >= config.min_registered_fraction
    assert result.registered[0] and result.registered[-1]
    assert not any(tmp_path.glob("images_*"))  # scratch removed
    # the ends' cameras see their own points where their features are: the merge put them in the pass's frame
    camera = sequence.camera
    for i in (0, len(result.image_names) - 1):
        xy, rows = result.observations[result.image_names[i]]
        seen = result.points[rows] @ result.cam_from_world[i][:, :3].T + result.cam_from_world[i][:, 3]
        projected = seen[:, :2] / seen[:, 2:] * [camera.fx, camera.fy] + [camera.cx, camera.cy]
        assert np.median(np.linalg.norm(projected - xy, axis=1)) < 2.0


class _FakeColmap:
    """``sfm.reconstruct`` stood in for: which frames each try registers, by the try's image folder
    (``images_fruit``, ``images_full_end0``, ``images_full``), with the true cameras."""

    def __init__(self, truth: np.ndarray, fruit: np.ndarray, ends_register: bool, full_registers: int):
        self.truth, self.fruit, self.ends_register, self.full_registers = truth, fruit, ends_register, full_registers
        self.tries: list[str] = []

    def __call__(self, folder, camera, work_dir, *, image_names, **options) -> SfmResult:
        kind = folder.name.removeprefix("images_")
        self.tries.append(kind)
        frames = np.array([int(name[1:4]) for name in image_names])
        if kind == "fruit":
            registered = self.fruit[frames]
        elif kind.startswith("full_end"):
            registered = np.full(len(frames), self.ends_register)
        else:
            registered = np.arange(len(frames)) < self.full_registers
        poses = np.where(registered[:, None, None], self.truth[frames], np.nan)
        observations = {n: (np.zeros((0, 2)), np.zeros(0, np.int64)) for n, r in zip(image_names, registered) if r}
        return SfmResult(list(image_names), registered, poses, np.zeros((1, 3)), np.zeros(1), observations, 1, 0.5,
                         features_per_image=500.0)


@pytest.mark.parametrize("ends_register, full_registers, kept, tries", [
    (True, 16, "whole images tried at its unregistered ends, now 100%", ["fruit", "full_end0", "full_end1"]),
    (False, 16, "kept the full model (16/16 frames)", ["fruit", "full_end0", "full_end1", "full"]),
    (False, 9, "kept the fruit-focused model with its ends (10/16 frames)", ["fruit", "full_end0", "full_end1", "full"]),
])
def test_the_whole_pass_is_tried_again_only_when_the_ends_fall_short(monkeypatch, tmp_path, ends_register,
                                                                     full_registers, kept, tries):
    import fruitapp.sfm.sequence as sfm  # reconstruct_sequence calls reconstruct from here

    names = [f"f{k:03d}.png" for k in range(16)]
    fruit = np.zeros(16, bool)
    fruit[3:13] = True  # 62%: the first and last 3 frames missing
    fake = _FakeColmap(_walk(16), fruit, ends_register, full_registers)
    monkeypatch.setattr(sfm, "reconstruct", fake)
    box = Detections(boxes=[[4, 4, 12, 12]], centers=[[8, 8]], areas=[64.0], scores=[0.9])
    detections = SequenceDetections(frame_names=tuple(names), image_size=(40, 30), frames=(box,) * 16)
    images = [(n, np.full((30, 40, 3), 10 * k, np.uint8)) for k, n in enumerate(names)]
    camera = CameraIntrinsics.guess(40, 30)
    result = sfm.reconstruct_sequence(lambda: iter(images), detections, camera, SfmConfig(), tmp_path)
    assert fake.tries == tries
    assert "fruit-focused SfM registered 62% of the frames" in result.message and kept in result.message, result.message
    assert not any(tmp_path.glob("images_*"))
